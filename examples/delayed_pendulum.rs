//! A walk through a delayed pendulum: what the agent sees against the
//! truth, step by step.
//!
//!     cargo run --release --example delayed_pendulum [-- --delay 3 --steps 12]
//!
//! It loads the shipped checkpoint `checkpoints/pendulum` (an Extended
//! agent trained with observations 2 steps late) and plays one episode at
//! the delay you choose. For each step it prints the time t, the time of
//! the newest observation the agent has (t - d), the angle that
//! observation shows, the true angle now, the actions still on their way
//! (executed but not yet seen), and the world model's guess of the present
//! angle: its imagination from the delivered observation through those
//! actions, which is what the Latent strategy acts on.

use std::path::PathBuf;

use clap::Parser;
use delaylab::command::ImagineMode;
use delaylab::model::device::DeviceKind;
use delaylab::session::Live;

#[derive(Parser)]
struct Args {
    /// Observation delay, in steps.
    #[arg(long, default_value_t = 3)]
    delay: usize,
    /// Steps to show.
    #[arg(long, default_value_t = 12)]
    steps: usize,
    /// The checkpoint to act with.
    #[arg(long, default_value = "checkpoints/pendulum")]
    checkpoint: PathBuf,
}

/// The pendulum's angle from its observation (cos theta, sin theta, ...),
/// in degrees from upright.
fn angle(obs: &[f64]) -> f64 {
    obs[1].atan2(obs[0]).to_degrees()
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let mut live = Live::new(DeviceKind::Flex)?;
    let meta = live.load(&args.checkpoint)?;
    println!(
        "{}: {} agent trained at delay {}, {} env steps\n",
        meta.task,
        meta.strategy.name(),
        delaylab::scenario::delay_label(&meta.train_delay),
        meta.env_steps
    );
    live.set_delay(args.delay)?;
    live.reset(Some(7))?;
    live.set_imagine(ImagineMode::Follow);
    println!("   t  sees   angle seen  true angle  model's guess  pending torques");
    for _ in 0..args.steps {
        let s = live.step(1)?;
        // The imagination's step that reaches the present, decoded.
        let guess = s
            .latent
            .as_ref()
            .and_then(|trace| trace.imagined.get(trace.executed.checked_sub(1)?))
            .map(|o| angle(&o.iter().map(|&v| f64::from(v)).collect::<Vec<_>>()));
        let pending: Vec<String> = s.pending.iter().map(|a| format!("{a:+.2}")).collect();
        println!(
            "{:>4}  o_{:<3} {:>9.1}°  {:>9.1}°  {:>12}  [{}]",
            s.t,
            s.obs_time,
            angle(&s.seen),
            angle(&s.truth),
            guess.map_or_else(|| "(no delay)".to_string(), |g| format!("{g:.1}°")),
            pending.join(" ")
        );
    }
    println!(
        "\nThe agent only ever has the `angle seen` column, {} steps old; the \
         world model's guess closes part of the gap to the truth.",
        args.delay
    );
    Ok(())
}
