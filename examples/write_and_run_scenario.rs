//! Writes a scenario file, checks it, trains it briefly and evaluates the
//! result at several delays: the whole loop of delaylab in one program.
//!
//!     cargo run --release --example write_and_run_scenario
//!
//! The scenario trains the Latent strategy on the pendulum with
//! observations 2 steps late, with a budget small enough for a minute or
//! two on a laptop (so the agent learns little; raise `env_steps` to see
//! it learn). Everything goes to a folder that is kept for the class to
//! look at: the one given (`cargo run --release --example
//! write_and_run_scenario -- DIR`), else `write-and-run-scenario/` in the
//! current folder (`-2`, `-3`, ... when that one is taken). The same file
//! runs from the command line:
//!
//!     delaylab scenario check FILE && delaylab train FILE && delaylab eval --checkpoint RUN_DIR --delay 0,2,5,10

use std::sync::atomic::AtomicBool;

use delaylab::acting::ActMode;
use delaylab::delay::DelaySpec;
use delaylab::eval::{EvalRequest, evaluate_checkpoint};
use delaylab::model::device::DeviceKind;
use delaylab::train::{TrainEvent, TrainObserver, TrainOptions, Trainer};

/// Prints evaluations as they come.
struct Print;

impl TrainObserver for Print {
    fn event(&mut self, event: TrainEvent<'_>) {
        match event {
            TrainEvent::Evaluated(e) => {
                println!("  step {:>5}: evaluation return {:.1}", e.env_steps, e.mean_return);
            }
            TrainEvent::Checkpointed(dir) => println!("  checkpoint saved in {}", dir.display()),
            TrainEvent::Note(note) => println!("  note: {note}"),
            TrainEvent::Progress(_) => {}
        }
    }
}

fn main() -> anyhow::Result<()> {
    let dir = match std::env::args_os().nth(1) {
        Some(dir) => std::path::PathBuf::from(dir),
        None => free_folder("write-and-run-scenario"),
    };
    std::fs::create_dir_all(&dir)?;
    let dir = dir.canonicalize()?;
    let path = dir.join("latent-pendulum.ron");
    let text = format!(
        r#"// Written by examples/write_and_run_scenario.rs.
Train(
    name: "latent-pendulum",
    task: "toy/pendulum",
    strategy: Latent,
    delay: Constant(2),
    seed: 3,
    out_dir: "{}",
    model: (preset: "tiny"),
    train: (env_steps: 1_500, prefill: 500, envs: 1, batch: 8, seq_len: 32, train_ratio: 64),
    eval: (episodes: 3, every: 500, mode: Mean),
)
"#,
        dir.join("runs").display()
    );
    std::fs::write(&path, &text)?;
    println!("wrote {}:\n{text}", path.display());

    // Loading checks every field and says where a bad one is (file:line:column).
    let scenario = delaylab::scenario::load(&path)?;
    println!("{} run(s):", scenario.runs.len());
    for run in &scenario.runs {
        println!("  {} -> {}", run.index, run.dir.display());
    }

    let run = &scenario.runs[0];
    let options = TrainOptions {
        device: DeviceKind::Flex,
        save_replay: false,
        ..TrainOptions::default()
    };
    println!("\ntraining (Ctrl-C is not wired here; `delaylab train` stops cleanly on it)");
    let mut trainer = Trainer::new(run, Some(&path), &scenario.name, options)?;
    let summary = trainer.run(&mut Print, &AtomicBool::new(false))?;
    println!(
        "{} env steps, {} updates in {:.0} s",
        summary.env_steps, summary.updates, summary.wall_seconds
    );

    println!("\nthe trained agent at other delays (5 episodes each, mean actions):");
    for d in [0, 2, 5, 10] {
        let request = EvalRequest {
            delay: DelaySpec::Constant(d),
            strategy: None,
            observability: None,
            episodes: 5,
            mode: ActMode::Mean,
            seed: 0,
            device: DeviceKind::Flex,
        };
        let r = evaluate_checkpoint(&summary.checkpoint, &request)?;
        let note = if r.outside_training {
            "  (not the delay it trained for)"
        } else {
            ""
        };
        println!("  delay {d:>2}: {:>8.1} +- {:.1}{note}", r.mean_return, r.std_return);
    }
    println!(
        "\neverything is kept in {}: the scenario, the run's metrics.csv and its checkpoint/ \
         (`delaylab --checkpoint {}` opens it in the TUI)",
        dir.display(),
        run.dir.display()
    );
    Ok(())
}

/// `name`, or `name-2`, `name-3`, ...: the first that does not exist or is
/// empty, so that a second run of the example keeps the first one's files.
fn free_folder(name: &str) -> std::path::PathBuf {
    let taken = |p: &std::path::Path| std::fs::read_dir(p).is_ok_and(|mut d| d.next().is_some());
    let mut candidate = std::path::PathBuf::from(name);
    let mut n = 1;
    while taken(&candidate) {
        n += 1;
        candidate = std::path::PathBuf::from(format!("{name}-{n}"));
    }
    candidate
}
