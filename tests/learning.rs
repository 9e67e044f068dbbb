//! The learning tests: the tiny preset and SAC, each trained briefly on the
//! pendulum swing-up, beat the random policy by a clear margin. They train
//! for real (a few minutes on 2 cores), so they are the check that the
//! whole loop learns, not only that it runs.

mod common;

use std::sync::atomic::AtomicBool;

use common::ScenarioText;

use delaylab::episode::{mean_std, random_returns};
use delaylab::scenario;
use delaylab::train::{Quiet, TrainOptions, Trainer};

/// Evaluation episodes of each policy.
const EPISODES: usize = 10;
/// The margin, in return, by which the trained policy must beat the random
/// one. Random actions score about -1230 +- 290 per episode here; a policy
/// that has learnt to swing up and hold scores -150 to -400, and one that
/// only damps the swing about -700 to -900.
const MARGIN: f64 = 300.0;

/// The tiny preset with the learning rates of scenarios/checkpoint-cartpole.ron
/// (the actor's 3e-4, the critic's 1e-3), 3000 agent steps (1000 updates).
/// With the preset's 1e-4 for both and 4000 steps the agent had usually only
/// learnt to damp the swing (-536 to -885 over seeds 1 to 3, one thread,
/// the binaries of 094235a and f7eaac9 alike; a run of this test at
/// 3e73c2a scored -909.6, 6 short of the margin); with these rates it swings
/// up and holds: -264, -345 and -460 after 3000 steps, -154 to -212 after
/// 4000 (docs/performance.md, "Learning").
#[test]
fn the_tiny_agent_learns_the_pendulum() {
    let tmp = tempfile::tempdir().unwrap();
    let text = ScenarioText::train("learn")
        .set("strategy", "Agnostic")
        .set("seed", "1")
        .set("model", "(preset: \"tiny\", actor_critic_lr: 3e-4, critic_lr: 1e-3)")
        .set(
            "train",
            "(env_steps: 3000, prefill: 1000, envs: 1, batch: 16, seq_len: 32, train_ratio: 256, checkpoint_every: 0)",
        )
        .set("eval", &format!("(episodes: {EPISODES}, every: 0, mode: Mean)"))
        .out_dir(tmp.path())
        .text();
    let scenario = scenario::parse(&text, &tmp.path().join("learn.ron")).unwrap();
    let options = TrainOptions {
        save_replay: false,
        ..TrainOptions::default()
    };
    let mut trainer = Trainer::new(&scenario.runs[0], None, "learn", options).unwrap();
    let summary = trainer.run(&mut Quiet, &AtomicBool::new(false)).unwrap();
    let trained = summary.last_eval.expect("an evaluation at the end");

    let random = random_returns("toy/pendulum", 1, EPISODES, 7).unwrap();
    let (random_mean, random_std) = mean_std(&random);
    eprintln!(
        "trained: {:.1} +- {:.1}; random: {random_mean:.1} +- {random_std:.1} ({} updates, {:.0} s)",
        trained.mean_return, trained.std_return, summary.updates, summary.wall_seconds
    );
    assert!(
        trained.mean_return > random_mean + MARGIN,
        "the trained policy's return {:.1} does not beat the random policy's {random_mean:.1} by {MARGIN}",
        trained.mean_return
    );
}

/// SAC's learning test: plain SAC (small networks, for a debug build)
/// trained briefly on the undelayed pendulum beats the random policy by
/// the same margin. Stable-Baselines3's SAC swings the pendulum up within
/// a few thousand steps; so does this one. 6000 agent steps (5500
/// updates): at 4000, seed 1 on an AVX-512 machine (whose kernels round
/// differently from the AVX2 ones the test was written on) ended half
/// learnt, swinging up from some starts and not others (-912.8 +- 529.5,
/// 9 short of the margin), as seed 3 did less badly (-410.7 +- 436.9); at
/// 6000 seeds 1 to 5 there ended at -124 to -178 (docs/performance.md,
/// "Learning").
#[test]
fn sac_learns_the_pendulum() {
    let tmp = tempfile::tempdir().unwrap();
    let text = ScenarioText::train("sac")
        .set("strategy", "Sac")
        .set("seed", "1")
        .set(
            "baseline",
            "(units: 64, actor_lr: 1e-3, critic_lr: 1e-3, alpha_lr: 1e-3)",
        )
        .set(
            "train",
            "(env_steps: 6000, prefill: 500, envs: 1, batch: 128, seq_len: 2, train_ratio: 128, checkpoint_every: 0)",
        )
        .set("eval", &format!("(episodes: {EPISODES}, every: 0, mode: Mean)"))
        .out_dir(tmp.path())
        .text();
    let scenario = scenario::parse(&text, &tmp.path().join("sac.ron")).unwrap();
    let options = TrainOptions {
        save_replay: false,
        ..TrainOptions::default()
    };
    let mut trainer = Trainer::new(&scenario.runs[0], None, "sac", options).unwrap();
    let summary = trainer.run(&mut Quiet, &AtomicBool::new(false)).unwrap();
    let trained = summary.last_eval.expect("an evaluation at the end");

    let random = random_returns("toy/pendulum", 1, EPISODES, 7).unwrap();
    let (random_mean, random_std) = mean_std(&random);
    eprintln!(
        "SAC trained: {:.1} +- {:.1}; random: {random_mean:.1} +- {random_std:.1} ({} updates, {:.0} s)",
        trained.mean_return, trained.std_return, summary.updates, summary.wall_seconds
    );
    assert!(
        trained.mean_return > random_mean + MARGIN,
        "SAC's return {:.1} does not beat the random policy's {random_mean:.1} by {MARGIN}",
        trained.mean_return
    );
}
