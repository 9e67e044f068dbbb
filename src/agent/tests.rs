use super::*;
use crate::delay::Transition;
use crate::model::optim::flat;
use crate::replay::{Replay, ReplayConfig};

pub(super) fn shape(strategy: Strategy, max_delay: usize) -> Shape {
    Shape {
        obs_dim: 3,
        frame: None,
        action_dim: 2,
        strategy,
        max_delay,
    }
}

/// One episode of `steps` steps with the actions executed after each
/// step as its `action_next` (delay `max_delay` for every step).
pub(super) fn replay_with_episode(obs_dim: usize, action_dim: usize, steps: usize, max_delay: usize) -> Replay {
    let mut replay = Replay::new(
        ReplayConfig {
            capacity: 1000,
            obs_dim,
            action_dim,
            max_delay,
            streams: 1,
            frame_len: 0,
        },
        0,
    )
    .unwrap();
    let action_at = |k: usize| -> Vec<f64> { (0..action_dim).map(|i| ((k * 7 + i) as f64).cos()).collect() };
    for k in 0..steps {
        let obs: Vec<f64> = (0..obs_dim).map(|i| ((k + i) as f64 * 0.3).sin()).collect();
        let next: Vec<f64> = (k..k + max_delay).flat_map(action_at).collect();
        replay
            .insert(
                0,
                &Transition {
                    time: k,
                    obs: &obs,
                    frame: &[],
                    action: &action_at(k),
                    reward: (k as f64 * 0.1).sin(),
                    is_first: k == 0,
                    is_last: k + 1 == steps,
                    is_terminal: k + 1 == steps,
                    action_next: &next,
                    delay: max_delay,
                },
            )
            .unwrap();
    }
    replay
}

#[test]
fn updates_are_finite_counted_and_move_every_network_for_every_strategy() {
    let device = Device::flex().autodiff();
    let config = ModelConfig {
        horizon: 4,
        imagination_starts: Some(10),
        ..ModelConfig::for_tests()
    };
    for strategy in Strategy::WORLD_MODEL {
        let mut agent = Agent::new(config.clone(), shape(strategy, 2), 2, 1, &device);
        let mut replay = replay_with_episode(3, 2, 40, 2);
        let before = agent.nets.clone();
        for _ in 0..3 {
            let batch = replay.sample(4, 8).unwrap();
            let metrics = agent.update(&batch).unwrap();
            for (name, value) in metrics.fields() {
                assert!(value.is_finite(), "{strategy:?}: {name} = {value}");
            }
            assert!(metrics.world_model_grad_norm > 0.0 && metrics.actor_grad_norm > 0.0);
        }
        assert_eq!(agent.updates, 3);
        let bytes = |n: &AgentNets| {
            [
                n.world_model.clone().into_record().into_bytes().unwrap().to_vec(),
                n.actor.clone().into_record().into_bytes().unwrap().to_vec(),
                n.critic.clone().into_record().into_bytes().unwrap().to_vec(),
                n.slow_critic.clone().into_record().into_bytes().unwrap().to_vec(),
            ]
        };
        let (old, new) = (bytes(&before), bytes(&agent.nets));
        for (name, (old, new)) in ["world model", "actor", "critic", "slow critic"]
            .iter()
            .zip(old.iter().zip(&new))
        {
            assert_ne!(old, new, "{strategy:?}: the {name} did not change");
        }
    }
}

/// Every parameter of the trained networks moves in the first two
/// updates of a fresh agent: none is left out of its loss's gradient (the
/// critic's norms were, by burn's lazily initialised parameters:
/// `model::nets::layer_norm`).
#[test]
fn one_update_trains_every_parameter() {
    let device = Device::flex().autodiff();
    let config = ModelConfig {
        horizon: 4,
        ..ModelConfig::for_tests()
    };
    let mut agent = Agent::new(config, shape(Strategy::Agnostic, 0), 0, 1, &device);
    let mut replay = replay_with_episode(3, 2, 40, 0);
    let before = agent.nets.clone();
    // Two updates: in the first the zero-initialised output layers of
    // the reward head and the critic pass no gradient to their hidden
    // layers (as in the reference).
    for _ in 0..2 {
        agent.update(&replay.sample(4, 8).unwrap()).unwrap();
    }
    for (name, old, new) in [
        (
            "world model",
            flat::parameters(&before.world_model),
            flat::parameters(&agent.nets.world_model),
        ),
        (
            "actor",
            flat::parameters(&before.actor),
            flat::parameters(&agent.nets.actor),
        ),
        (
            "critic",
            flat::parameters(&before.critic),
            flat::parameters(&agent.nets.critic),
        ),
    ] {
        assert_eq!(old.len(), new.len());
        let still: Vec<usize> = (0..old.len()).filter(|&i| old[i] == new[i]).collect();
        let dims: Vec<usize> = still.iter().map(|&i| old[i].len()).collect();
        assert!(
            still.is_empty(),
            "the {name}'s parameters {still:?} (sizes {dims:?}, of {}) did not move",
            old.len()
        );
    }
}

#[test]
fn a_non_finite_loss_is_named_and_changes_nothing() {
    let device = Device::flex().autodiff();
    let mut agent = Agent::new(ModelConfig::for_tests(), shape(Strategy::Agnostic, 0), 0, 1, &device);
    let mut replay = replay_with_episode(3, 2, 20, 0);
    let mut batch = replay.sample(2, 6).unwrap();
    batch.obs[3] = f32::NAN;
    let before = agent.nets.world_model.clone().into_record().into_bytes().unwrap();
    let err = agent.update(&batch).unwrap_err();
    assert_eq!(err.quantity, "world-model loss");
    assert_eq!(err.update, 1);
    assert!(err.to_string().contains("world-model loss is NaN at update 1"), "{err}");
    assert_eq!(agent.updates, 0);
    let after = agent.nets.world_model.clone().into_record().into_bytes().unwrap();
    assert_eq!(&before[..], &after[..]);
}
