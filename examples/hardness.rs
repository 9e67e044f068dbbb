//! The paper's "hardness of delayed control" example: a three-state MDP in
//! which one step of observation delay can make the optimal value
//! arbitrarily worse.
//!
//!     cargo run --release --example hardness [-- --gamma G --delta D --delay N]
//!
//! (the same as `delaylab env hardness`, for a class without cargo).
//! Prints gamma, delta, the optimal value V*(s1) without delay and the
//! delayed optimal value (value iteration over the d-step extended state
//! space), their ratio and the paper's closed form for d = 1, for a grid of
//! gamma and delta or the values the flags select; then a Monte Carlo check
//! of the undelayed value on the environment itself. The code is
//! `delaylab::env::toy::hardness_report` and `HardnessValues`.

use clap::Parser;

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

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match delaylab::env::toy::hardness_report(args.gamma, args.delta, args.delay) {
        Ok(text) => {
            print!("{text}");
            std::process::ExitCode::SUCCESS
        }
        Err(message) => {
            eprintln!("{message}");
            std::process::ExitCode::FAILURE
        }
    }
}
