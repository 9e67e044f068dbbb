//! Invariants of every environment, checked on random seeds and actions.

use delaylab::env::{self, ActionSpace, Env, EnvError, TaskRng};
use proptest::prelude::*;
use rand::SeedableRng;

/// A sample of tasks from every suite, cheap enough for many cases.
const TASKS: &[&str] = &[
    "gym/HalfCheetah-v4",
    "gym/Hopper-v4",
    "gym/Reacher-v4",
    "dmc/cartpole-balance",
    "dmc/finger-spin",
    "dmc/walker-walk",
    "toy/pendulum",
    "toy/hardness-mdp",
];

fn random_actions(spec: &env::EnvSpec, n: usize, seed: u64, scale: f64) -> Vec<Vec<f64>> {
    let mut rng = TaskRng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let mut a = spec.action.sample(&mut rng);
            if matches!(spec.action, ActionSpace::Continuous { .. }) {
                a.iter_mut().for_each(|x| *x *= scale);
            }
            a
        })
        .collect()
}

fn run(env: &mut dyn Env, actions: &[Vec<f64>]) -> Vec<(Vec<f64>, f64, bool, bool)> {
    actions
        .iter()
        .map(|a| {
            let s = env.step(a).unwrap();
            (env.observation().to_vec(), s.reward, s.terminated, s.truncated)
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    /// The same seed gives the same episode; observations and rewards stay
    /// finite, also for finite actions far outside the bounds.
    #[test]
    fn seeded_episodes_repeat_and_stay_finite(task in prop::sample::select(TASKS), seed in any::<u64>(), scale in 0.0f64..5.0) {
        let mut a = env::make(task).unwrap();
        let mut b = env::make(task).unwrap();
        let actions = random_actions(a.spec(), 40, seed, scale);
        a.reset(Some(seed));
        b.reset(Some(seed));
        prop_assert_eq!(a.observation(), b.observation());
        let (ra, rb) = (run(&mut *a, &actions), run(&mut *b, &actions));
        prop_assert_eq!(&ra, &rb);
        for (obs, reward, _, _) in &ra {
            prop_assert!(obs.iter().all(|v| v.is_finite()));
            prop_assert!(reward.is_finite());
        }
        prop_assert_eq!(a.observation().len(), a.spec().obs_dim());
    }

    /// The physics state determines what follows: after restoring a state
    /// the same actions give the same observations and rewards. (Restoring
    /// a state does not rewind the episode's step counter, so truncation
    /// flags are not compared.)
    #[test]
    fn a_restored_state_replays_the_same_future(task in prop::sample::select(&TASKS[..6]), seed in any::<u64>(), warmup in 0usize..30) {
        let mut env = env::make(task).unwrap();
        env.reset(Some(seed));
        let warmup_actions = random_actions(env.spec(), warmup, seed ^ 1, 1.0);
        run(&mut *env, &warmup_actions);
        let state = env.physics_state().unwrap();
        let actions = random_actions(env.spec(), 30, seed ^ 2, 1.0);
        env.set_physics_state(&state).unwrap();
        let first_obs = env.observation().to_vec();
        let physics = |trajectory: Vec<(Vec<f64>, f64, bool, bool)>| -> Vec<(Vec<f64>, f64)> {
            trajectory.into_iter().map(|(obs, reward, _, _)| (obs, reward)).collect()
        };
        let first = physics(run(&mut *env, &actions));
        env.set_physics_state(&state).unwrap();
        prop_assert_eq!(env.observation(), &first_obs[..]);
        prop_assert_eq!(physics(run(&mut *env, &actions)), first);
        prop_assert_eq!(env.physics_state().unwrap().qpos.len(), state.qpos.len());
    }

    /// Truncation comes exactly at the episode limit, whatever the actions.
    #[test]
    fn truncation_is_at_the_limit(seed in any::<u64>()) {
        let mut env = env::make("gym/Reacher-v4").unwrap();
        env.reset(Some(seed));
        let actions = random_actions(env.spec(), 55, seed, 1.0);
        for (t, a) in actions.iter().enumerate() {
            let step = env.step(a).unwrap();
            prop_assert_eq!(step.truncated, t + 1 >= 50);
            prop_assert_eq!(env.elapsed_steps(), t + 1);
        }
    }
}

#[test]
fn different_seeds_give_different_resets() {
    for task in TASKS.iter().filter(|t| **t != "toy/hardness-mdp") {
        let mut env = env::make(task).unwrap();
        env.reset(Some(1));
        let first = env.observation().to_vec();
        env.reset(Some(2));
        assert_ne!(env.observation(), &first[..], "{task}");
        // Without a seed the stream goes on: the next episode differs too.
        env.reset(None);
        let third = env.observation().to_vec();
        env.reset(Some(2));
        env.reset(None);
        assert_eq!(env.observation(), &third[..], "{task}: the stream must be reproducible");
    }
}

#[test]
fn invalid_actions_are_errors_not_panics() {
    let mut env = env::make("gym/HalfCheetah-v4").unwrap();
    assert!(matches!(env.step(&[0.0; 6]), Err(EnvError::NotReset)));
    env.reset(Some(0));
    let err = env.step(&[0.0; 5]).unwrap_err();
    assert_eq!(
        err.to_string(),
        "action has 5 components, task `gym/HalfCheetah-v4` expects 6"
    );
    let err = env.step(&[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0]).unwrap_err();
    assert_eq!(err.to_string(), "action component 1 is NaN: actions must be finite");
    let err = env.step(&[0.0, 0.0, f64::INFINITY, 0.0, 0.0, 0.0]).unwrap_err();
    assert!(err.to_string().contains("component 2 is inf"), "{err}");
    // The failed steps changed nothing.
    assert_eq!(env.elapsed_steps(), 0);
}

#[test]
fn bad_states_are_errors_not_panics() {
    let mut env = env::make("dmc/cheetah-run").unwrap();
    env.reset(Some(0));
    let mut state = env.physics_state().unwrap();
    state.qvel.pop();
    let err = env.set_physics_state(&state).unwrap_err();
    assert!(
        err.to_string()
            .contains("qvel` has 8 values, task `dmc/cheetah-run` expects 9"),
        "{err}"
    );
    let mut state = env.physics_state().unwrap();
    state.qpos[3] = f64::NAN;
    assert!(matches!(
        env.set_physics_state(&state),
        Err(EnvError::NonFiniteState {
            field: "qpos",
            index: 3,
            ..
        })
    ));
}

#[test]
fn velocity_indices_are_known_for_gym_tasks() {
    let env = env::make("gym/HalfCheetah-v4").unwrap();
    assert_eq!(env.spec().velocity_indices(), (8..17).collect::<Vec<_>>());
    let env = env::make("gym/Reacher-v4").unwrap();
    assert_eq!(env.spec().velocity_indices(), vec![6, 7]);
}
