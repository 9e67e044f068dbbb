//! The replay buffer fed by delayed environments: a sampled sequence is
//! exactly the undelayed transitions one environment handed over, in order.

use delaylab::delay::{DelaySampler, DelaySpec, DelayedEnv, Transition};
use delaylab::env::{TaskRng, make};
use delaylab::replay::{Batch, Replay, ReplayConfig};
use rand::SeedableRng;

/// A transition as the replay stores it.
#[derive(Clone, Debug, PartialEq)]
struct Stored {
    time: u64,
    obs: Vec<f32>,
    action: Vec<f32>,
    reward: f32,
    is_first: bool,
    is_last: bool,
    is_terminal: bool,
    action_next: Vec<f32>,
    delay: u32,
}

fn narrow(values: &[f64]) -> Vec<f32> {
    values.iter().map(|&v| v as f32).collect()
}

impl Stored {
    fn of(t: &Transition<'_>) -> Self {
        Self {
            time: t.time as u64,
            obs: narrow(t.obs),
            action: narrow(t.action),
            reward: t.reward as f32,
            is_first: t.is_first,
            is_last: t.is_last,
            is_terminal: t.is_terminal,
            action_next: narrow(t.action_next),
            delay: t.delay as u32,
        }
    }

    fn sampled(batch: &Batch, b: usize, t: usize) -> Self {
        let i = batch.index(b, t);
        Self {
            time: batch.time[i],
            obs: batch.obs_at(b, t).to_vec(),
            action: batch.action_at(b, t).to_vec(),
            reward: batch.reward[i],
            is_first: batch.is_first[i] == 1.0,
            is_last: batch.is_last[i] == 1.0,
            is_terminal: batch.is_terminal[i] == 1.0,
            action_next: batch.action_next_at(b, t).to_vec(),
            delay: batch.delay[i],
        }
    }
}

#[test]
fn sampled_sequences_are_what_the_delayed_environments_handed_over() {
    let (streams, max_delay, per_stream) = (3, 4, 150);
    let mut envs: Vec<_> = (0..streams)
        .map(|i| {
            let sampler = DelaySampler::new(&DelaySpec::Uniform { min: 0, max: max_delay }).unwrap();
            let mut env = DelayedEnv::new(make("toy/pendulum").unwrap(), sampler, max_delay).unwrap();
            env.reset(Some(i as u64));
            env
        })
        .collect();
    let spec = envs[0].spec().clone();
    let config = ReplayConfig {
        capacity: streams * per_stream,
        obs_dim: spec.obs_dim(),
        action_dim: spec.action_dim(),
        max_delay,
        streams,
        frame_len: 0,
    };
    let mut replay = Replay::new(config, 7).unwrap();
    let mut handed: Vec<Vec<Stored>> = vec![Vec::new(); streams];
    let mut rng = TaskRng::seed_from_u64(3);
    // Environments step in turn, so their transitions arrive interleaved;
    // 500 steps each over 200-step episodes wrap every stream around.
    for _ in 0..500 {
        for (i, env) in envs.iter_mut().enumerate() {
            if env.is_over() {
                env.reset(None);
            }
            env.step(&spec.action.sample(&mut rng)).unwrap();
            env.drain_transitions(|t| {
                replay.insert(i, t).unwrap();
                handed[i].push(Stored::of(t));
            });
        }
    }
    assert_eq!(replay.len(), streams * per_stream);
    assert!(handed.iter().all(|h| h.iter().filter(|s| s.is_first).count() >= 2));
    assert_eq!(
        replay.steps_inserted(),
        handed.iter().map(|h| h.len() as u64).sum::<u64>()
    );

    let batch = replay.sample(64, 32).unwrap();
    for b in 0..batch.batch {
        let (stream, start) = (batch.stream[b], batch.start[b] as usize);
        assert!(start >= handed[stream].len() - per_stream);
        for t in 0..batch.seq_len {
            let mut expected = handed[stream][start + t].clone();
            expected.is_first |= t == 0;
            assert_eq!(Stored::sampled(&batch, b, t), expected, "row {b} step {t}");
        }
    }
}

#[test]
fn the_papers_sizes_work() {
    // Capacity 1e6 steps over 4 environments, sequences 64 x batch 16.
    let config = ReplayConfig {
        capacity: 1_000_000,
        obs_dim: 17,
        action_dim: 6,
        max_delay: 8,
        streams: 4,
        frame_len: 0,
    };
    let mut replay = Replay::new(config, 0).unwrap();
    assert!(replay.sample(16, 64).is_none());
    let (obs, action, action_next) = (vec![0.5; 17], vec![0.25; 6], vec![0.125; 48]);
    for stream in 0..4 {
        for time in 0..100 {
            let t = Transition {
                time,
                obs: &obs,
                frame: &[],
                action: &action,
                reward: 1.0,
                is_first: time == 0,
                is_last: false,
                is_terminal: false,
                action_next: &action_next,
                delay: 3,
            };
            replay.insert(stream, &t).unwrap();
        }
    }
    // 4 streams of 100 steps: 37 starts each.
    assert_eq!(replay.valid_starts(64), 4 * 37);
    let batch = replay.sample(16, 64).unwrap();
    assert_eq!(batch.obs.len(), 16 * 64 * 17);
    assert_eq!(batch.action_next.len(), 16 * 64 * 48);
    assert_eq!(batch.is_first.iter().filter(|&&f| f == 1.0).count(), 16);
    assert_eq!(replay.stats().capacity, 1_000_000);
}
