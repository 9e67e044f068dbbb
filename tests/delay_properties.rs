//! The delayed environment's semantics, on a clock task whose observation
//! is its own time, over random delay models, delay changes and actions.

use delaylab::delay::{DelaySampler, DelaySpec, DelayedEnv};
use delaylab::env::{ActionSpace, Env, EnvError, EnvSpec, FieldKind, ObsField, Step};
use proptest::prelude::*;

/// Observation [k]; the reward of step k is 10 k + the action; the
/// episode ends at `limit` (terminal when `terminal`). Records what it
/// executed.
struct Clock {
    spec: EnvSpec,
    k: usize,
    obs: [f64; 1],
    terminal: bool,
    executed: Vec<f64>,
}

impl Clock {
    fn new(limit: usize, terminal: bool) -> Self {
        Self {
            spec: EnvSpec {
                name: "test/clock".into(),
                obs_fields: vec![ObsField::new("k", 1, FieldKind::Other)],
                action: ActionSpace::Continuous {
                    low: vec![-1.0],
                    high: vec![1.0],
                },
                dt: 1.0,
                episode_limit: limit,
                frame: None,
            },
            k: 0,
            obs: [0.0],
            terminal,
            executed: Vec::new(),
        }
    }
}

impl Env for Clock {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }
    fn reset(&mut self, _seed: Option<u64>) {
        self.k = 0;
        self.obs = [0.0];
        self.executed.clear();
    }
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        assert!(self.k < self.spec.episode_limit, "stepped after the end");
        self.executed.push(action[0]);
        self.k += 1;
        self.obs = [self.k as f64];
        let end = self.k >= self.spec.episode_limit;
        Ok(Step {
            reward: 10.0 * self.k as f64 + action[0],
            terminated: end && self.terminal,
            truncated: end && !self.terminal,
        })
    }
    fn observation(&self) -> &[f64] {
        &self.obs
    }
    fn elapsed_steps(&self) -> usize {
        self.k
    }
}

fn delay_spec() -> impl Strategy<Value = DelaySpec> {
    prop_oneof![
        (0usize..8).prop_map(DelaySpec::Constant),
        (0usize..5, 0usize..5).prop_map(|(a, b)| DelaySpec::Uniform {
            min: a.min(b),
            max: a.max(b)
        }),
        prop::collection::vec((0usize..9, 0.0f64..1.0), 1..4).prop_map(|mut w| {
            w[0].1 += 0.1;
            DelaySpec::Weighted(w)
        }),
    ]
}

/// What a transition said: time, observation, action_next, delay, is_last.
type SeenTransition = (usize, Vec<f64>, Vec<f64>, usize, bool);

#[derive(Debug, Default)]
struct Seen {
    transitions: Vec<SeenTransition>,
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn the_agent_sees_what_the_delays_allow(
        spec in delay_spec(),
        changes in prop::collection::vec((0usize..40, delay_spec()), 0..3),
        actions in prop::collection::vec(-1.0f64..1.0, 60),
        limit in 1usize..30,
        terminal in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let max_delay = 8;
        let mut env = DelayedEnv::new(Clock::new(limit, terminal), DelaySampler::new(&spec).unwrap(), max_delay).unwrap();
        env.reset(Some(seed));
        prop_assert_eq!(env.observation(), &[0.0]);
        prop_assert_eq!(env.obs_time(), 0);
        let mut seen = Seen::default();
        let mut total_delivered = 0.0;
        let mut last_k = 0;
        let mut arrival_time = vec![0usize; limit + 1];
        let mut taken: Vec<f64> = Vec::new();
        let changed = changes.iter().any(|(at, _)| *at < 60);
        let mut t = 0;
        while !env.is_over() {
            for (at, new_spec) in &changes {
                if *at == t {
                    env.set_delay(DelaySampler::new(new_spec).unwrap()).unwrap();
                }
            }
            let may_act = env.may_act();
            let step = env.step(&[actions[t % actions.len()]]).unwrap();
            prop_assert_eq!(step.random_action, !may_act);
            t += 1;
            let k = env.obs_time();
            // The delivered observation is o_k, in order, never ahead of time,
            // never later than the maximum delay allows.
            prop_assert_eq!(env.observation(), &[k as f64]);
            prop_assert!(k >= last_k && k <= t && t - k <= max_delay);
            prop_assert_eq!(step.is_new, k > last_k, "new exactly when a newer observation arrived");
            if let (false, DelaySpec::Constant(d)) = (changed, &spec) {
                prop_assert_eq!(k, t.saturating_sub(*d).min(limit));
            }
            arrival_time[last_k + 1..=k].fill(t);
            last_k = k;
            total_delivered += step.reward;
            // The history is what was executed: the action before o_k, then the pending ones.
            let executed = &env.inner().executed;
            let history = env.history();
            let n_executed = executed.len();
            taken.resize(t, f64::NAN);
            for (i, a) in history.pending.iter().enumerate() {
                if k + i < n_executed {
                    prop_assert_eq!(*a, executed[k + i]);
                }
                taken[k + i] = *a;
            }
            prop_assert_eq!(history.pending.len(), t - k);
            if k > 0 {
                prop_assert_eq!(history.previous, &executed[k - 1..k]);
            } else {
                prop_assert_eq!(history.previous, &[0.0]);
            }
            prop_assert_eq!(step.is_last, k == limit);
            prop_assert_eq!(step.is_terminal, k == limit && terminal);
            env.drain_transitions(|tr| {
                seen.transitions.push((tr.time, tr.obs.to_vec(), tr.action_next.to_vec(), tr.delay, tr.is_last));
            });
            prop_assert!(t < 200, "the episode must end");
        }
        // Over the whole episode the agent was paid the undelayed return.
        let executed = env.inner().executed.clone();
        let true_return: f64 = executed.iter().enumerate().map(|(i, a)| 10.0 * (i + 1) as f64 + a).sum();
        prop_assert!((total_delivered - true_return).abs() < 1e-9);
        prop_assert_eq!(executed.len(), limit, "never stepped after the end");
        // Every observation became one transition, in order, with the
        // actions executed from it until it arrived.
        prop_assert_eq!(seen.transitions.len(), limit + 1);
        for (index, (time, obs, action_next, delay, is_last)) in seen.transitions.iter().enumerate() {
            prop_assert_eq!(*time, index);
            prop_assert_eq!(obs, &vec![index as f64]);
            prop_assert_eq!(*is_last, index == limit);
            if index > 0 {
                prop_assert_eq!(*delay, arrival_time[index] - index);
            }
            prop_assert_eq!(action_next.len(), max_delay);
            for (j, a) in action_next.iter().enumerate() {
                let want = if j < *delay && index + j < limit { executed[index + j] } else { 0.0 };
                prop_assert_eq!(*a, want, "action_next[{}] of o_{}", j, index);
            }
        }
        prop_assert!(matches!(env.step(&[0.0]), Err(delaylab::delay::DelayError::EpisodeOver)));
    }
}

#[test]
fn constant_delay_follows_the_reference_table() {
    let d = 3;
    let mut env = DelayedEnv::constant(Clock::new(100, false), d).unwrap();
    env.reset(Some(0));
    let mut rows = Vec::new();
    for t in 1..=6 {
        let step = env.step(&[0.5]).unwrap();
        rows.push((
            t,
            env.obs_time(),
            step.is_new,
            step.random_action,
            env.history().pending.len(),
        ));
    }
    // t: obs time, new, random action taken at t-1, pending actions.
    assert_eq!(
        rows,
        vec![
            (1, 0, false, true, 1),
            (2, 0, false, true, 2),
            (3, 0, false, true, 3),
            (4, 1, true, false, 3),
            (5, 2, true, false, 3),
            (6, 3, true, false, 3),
        ]
    );
    // The random actions lie in the bounds and the policy's went through.
    let executed = &env.inner().executed;
    assert!(executed[..3].iter().all(|a| (-1.0..=1.0).contains(a) && *a != 0.5));
    assert_eq!(&executed[3..], &[0.5; 3]);
}

#[test]
fn zero_delay_is_the_undelayed_task() {
    let mut env = DelayedEnv::constant(Clock::new(5, true), 0).unwrap();
    env.reset(Some(0));
    assert!(env.may_act());
    for t in 1..=5 {
        let step = env.step(&[0.25]).unwrap();
        assert_eq!(env.obs_time(), t);
        assert!(step.is_new && !step.random_action);
        assert_eq!(step.reward, 10.0 * t as f64 + 0.25);
        assert_eq!(env.history().pending.len(), 0);
        assert_eq!(step.is_terminal, t == 5);
    }
    assert!(env.is_over());
}

#[test]
fn a_longer_delay_holds_back_and_a_shorter_one_releases_the_backlog() {
    let mut env = DelayedEnv::new(Clock::new(100, false), DelaySampler::constant(2), 10).unwrap();
    env.reset(Some(0));
    for _ in 0..10 {
        env.step(&[0.0]).unwrap();
    }
    assert_eq!(env.obs_time(), 8);
    env.set_delay(DelaySampler::constant(6)).unwrap();
    let mut times = Vec::new();
    for _ in 0..6 {
        env.step(&[0.0]).unwrap();
        times.push(env.obs_time());
    }
    // Held back until the new delay is reached, then one per step again.
    assert_eq!(times, vec![8, 8, 8, 8, 9, 10]);
    env.set_delay(DelaySampler::constant(1)).unwrap();
    let step = env.step(&[0.0]).unwrap();
    // Released: the newest allowed arrives at once, with all the rewards.
    assert_eq!((env.time(), env.obs_time()), (17, 16));
    assert_eq!(step.reward, (11..=16).map(|k| 10.0 * k as f64).sum::<f64>());
    assert!(env.set_delay(DelaySampler::constant(11)).is_err());
}

#[test]
fn the_truth_is_there_for_analysis() {
    let mut env = DelayedEnv::constant(Clock::new(100, false), 4).unwrap();
    env.reset(Some(0));
    for _ in 0..7 {
        env.step(&[0.0]).unwrap();
    }
    assert_eq!(env.true_observation(), &[7.0]);
    assert_eq!(env.observation(), &[3.0]);
    assert_eq!(env.current_delay(), 4);
}
