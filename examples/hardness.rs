//! The paper's "hardness of delayed control" example: a three-state MDP in
//! which one step of observation delay can make the optimal value
//! arbitrarily worse.
//!
//!     cargo run --release --example hardness [GAMMA]
//!
//! Prints the optimal values from s1 without delay and with delay 1 (the
//! paper's closed forms next to value iteration over the delayed extended
//! state), their ratio, what longer delays cost, and a Monte Carlo check of
//! the undelayed value on the environment itself.

use delaylab::env::toy::HardnessValues;
use delaylab::env::{Env, TaskParams, make_with};

fn main() {
    let gamma: f64 = match std::env::args().nth(1) {
        None => 0.99,
        Some(text) => match text.parse() {
            Ok(g) if (0.0..1.0).contains(&g) => g,
            _ => {
                eprintln!("GAMMA must be a number in [0, 1), got `{text}`");
                std::process::exit(2);
            }
        },
    };
    println!("Three-state MDP, gamma = {gamma}: reward 1 for a1 in s1; a wrong action leads to absorbing s3.");
    println!("V*: optimal value from s1 undelayed; V~*: with observations one step late.\n");
    println!(
        "{:>6} {:>10} {:>10} {:>10} {:>10} {:>8} {:>8}",
        "delta", "V* paper", "V* solved", "V~* paper", "V~* solved", "ratio", "d=3"
    );
    for delta in [0.0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5] {
        let v = HardnessValues::solve(gamma, delta, 0);
        let v1 = HardnessValues::solve(gamma, delta, 1);
        let v3 = HardnessValues::solve(gamma, delta, 3);
        println!(
            "{delta:>6.2} {:>10.3} {v:>10.3} {:>10.3} {v1:>10.3} {:>8.4} {:>8.4}",
            HardnessValues::closed_form_undelayed(gamma, delta),
            HardnessValues::closed_form_delayed(gamma, delta),
            v1 / v,
            v3 / v,
        );
    }
    println!(
        "\nratio = V~*/V* = (1 - gamma) / ((1 - gamma delta)(1 - gamma (1 - delta))); at delta = 1/2 it is {:.4},",
        HardnessValues::closed_form_ratio(gamma, 0.5)
    );
    println!("and it goes to 0 as gamma goes to 1. Column d=3: the ratio for a delay of 3 steps. It equals");
    println!("delay 1's: once the agent cannot see the current state it can only keep playing a1 and hope,");
    println!("and more delay takes nothing more away from that.\n");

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
