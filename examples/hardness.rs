//! The paper's "hardness of delayed control" example: a three-state MDP in
//! which one step of observation delay can make the optimal value
//! arbitrarily worse.
//!
//!     cargo run --release --example hardness [-- --gamma G --delta D --delay N]
//!
//! Prints gamma, delta, the optimal value V*(s1) without delay and the
//! delayed optimal value (value iteration over the d-step extended state
//! space), their ratio and the paper's closed form for d = 1, for a grid of
//! gamma and delta or the values the flags select; then a Monte Carlo check
//! of the undelayed value on the environment itself.

use clap::Parser;
use delaylab::env::toy::HardnessValues;
use delaylab::env::{Env, TaskParams, make_with};

/// Each flag picks one value; without it a grid is shown.
#[derive(Parser)]
struct Args {
    /// Discount factor, in [0, 1).
    #[arg(long)]
    gamma: Option<f64>,
    /// Stochasticity of the MDP, in [0, 1/2].
    #[arg(long)]
    delta: Option<f64>,
    /// Observation delay of the delayed value, in steps (default 1, the
    /// paper's case).
    #[arg(long, default_value_t = 1)]
    delay: usize,
}

fn main() {
    let args = Args::parse();
    if args.gamma.is_some_and(|g| !(0.0..1.0).contains(&g)) {
        eprintln!("--gamma must lie in [0, 1)");
        std::process::exit(2);
    }
    if args.delta.is_some_and(|d| !(0.0..=0.5).contains(&d)) {
        eprintln!("--delta must lie in [0, 0.5]");
        std::process::exit(2);
    }
    if args.delay > 8 {
        eprintln!("--delay: the extended state space has 3 x 2^d states; keep d <= 8");
        std::process::exit(2);
    }
    let gammas = args.gamma.map_or(vec![0.9, 0.95, 0.99], |g| vec![g]);
    let deltas = args.delta.map_or(vec![0.0, 0.1, 0.25, 0.4, 0.5], |d| vec![d]);
    let d = args.delay;
    println!("Three-state MDP: reward 1 for a1 in s1; a wrong action leads to absorbing s3.");
    println!("V*: optimal value from s1 without delay; V~*: with observations {d} step(s) late,");
    println!("both by value iteration over the (observed state, pending actions) extended state.\n");
    println!(
        "{:>6} {:>6} {:>10} {:>10} {:>8} {:>14} {:>14}",
        "gamma", "delta", "V*(s1)", "V~*(s1)", "ratio", "ratio d=1 paper", "V~* d=1 paper"
    );
    for &gamma in &gammas {
        for &delta in &deltas {
            let v = HardnessValues::solve(gamma, delta, 0);
            let vd = HardnessValues::solve(gamma, delta, d);
            println!(
                "{gamma:>6.3} {delta:>6.2} {v:>10.3} {vd:>10.3} {:>8.4} {:>14.4} {:>14.3}",
                vd / v,
                HardnessValues::closed_form_ratio(gamma, delta),
                HardnessValues::closed_form_delayed(gamma, delta),
            );
        }
    }
    println!("\nThe paper: ratio = (1 - gamma) / ((1 - gamma delta)(1 - gamma (1 - delta))), smallest at");
    println!("delta = 1/2, where it goes to 0 as gamma goes to 1. For any delay >= 1 the delayed value is");
    println!("the same here: once the agent cannot see the current state it can only keep playing a1.\n");
    let gamma = gammas[gammas.len() - 1];

    // Monte Carlo: the undelayed optimal policy (a1 in s1, a2 in s2) on the
    // environment, discounted returns averaged over episodes.
    let delta = 0.3;
    let mut env = make_with("toy/hardness-mdp", TaskParams(vec![("delta".into(), delta)])).expect("a known task");
    env.reset(Some(1));
    let episodes = 4000;
    let mut total = 0.0;
    for _ in 0..episodes {
        env.reset(None);
        let mut discount = 1.0;
        loop {
            let in_s1 = env.observation()[0] == 1.0;
            let action = if in_s1 { [1.0, 0.0] } else { [0.0, 1.0] };
            let step = env.step(&action).expect("valid action");
            total += discount * step.reward;
            discount *= gamma;
            if step.is_last() {
                break;
            }
        }
    }
    println!(
        "Monte Carlo, delta = {delta}: the undelayed optimal policy earns {:.3} over {episodes} episodes of {} steps",
        total / episodes as f64,
        env.spec().episode_limit
    );
    let limit = env.spec().episode_limit as i32;
    println!(
        "(V* = {:.3} for an endless episode; about V* (1 - gamma^{limit}) = {:.3} within the limit).",
        HardnessValues::closed_form_undelayed(gamma, delta),
        HardnessValues::closed_form_undelayed(gamma, delta) * (1.0 - gamma.powi(limit)),
    );
}
