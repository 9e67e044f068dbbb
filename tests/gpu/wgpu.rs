//! burn's wgpu backend against flex, on whatever Vulkan device there is
//! (Mesa's lavapipe on a machine without a GPU: `apt-get install
//! mesa-vulkan-drivers`). Built only with `--features wgpu`; skips, saying
//! why, where no adapter can be opened.
//!
//! The same weights (drawn from the seed by delaylab, not by the backend),
//! the same batch and the same latent draws on both devices: the world
//! model's loss terms and its gradient norm must agree. Tolerance: 1e-3 relative. Both compute in f32, but the GPU
//! sums in another order (tiled reductions) and its transcendental
//! functions differ in the last bits; through a few hundred operations
//! that is well under 1e-4 on this model, so 1e-3 separates rounding from
//! a wrong kernel.

use burn::tensor::{Device, Tensor, TensorData};
use delaylab::agent::{Agent, Shape};
use delaylab::model::device::DeviceKind;
use delaylab::model::optim::global_norm;
use delaylab::model::world_model::ObserveNoise;
use delaylab::replay::Batch;
use delaylab::strategy::Strategy;
use rand::{RngExt, SeedableRng};

fn wgpu_device() -> Option<Device> {
    let opened = std::panic::catch_unwind(|| {
        let device = DeviceKind::Wgpu.training_device().ok()?;
        // Opening the adapter happens at the first operation.
        let probe = Tensor::<1>::from_data(TensorData::new(vec![1.0f32, 2.0], [2]), &device.clone().inner());
        (probe.sum().into_scalar::<f32>() == 3.0).then_some(device)
    });
    opened.ok().flatten()
}

fn close(what: &str, a: f32, b: f32) {
    let scale = a.abs().max(b.abs()).max(1e-3);
    assert!((a - b).abs() <= 1e-3 * scale, "{what}: flex {a}, wgpu {b}");
}

#[test]
fn wgpu_agrees_with_flex_on_the_world_models_loss_and_gradients() {
    let Some(wgpu) = wgpu_device() else {
        eprintln!("skipped: no wgpu adapter could be opened (install mesa-vulkan-drivers for lavapipe)");
        return;
    };
    let flex = DeviceKind::Flex.training_device().unwrap();
    let config = delaylab::model::preset::Preset::Tiny.config();
    let (b, t, obs_dim, action_dim, delay) = (4, 8, 3, 1, 2);
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let steps = b * t;
    let batch = Batch {
        batch: b,
        seq_len: t,
        obs_dim,
        action_dim,
        obs: (0..steps * obs_dim).map(|_| rng.random_range(-1.0..1.0)).collect(),
        action: (0..steps * action_dim).map(|_| rng.random_range(-1.0..1.0)).collect(),
        reward: (0..steps).map(|_| rng.random_range(-1.0..1.0)).collect(),
        is_first: (0..steps).map(|i| f32::from(u8::from(i % t == 0))).collect(),
        is_last: vec![0.0; steps],
        is_terminal: vec![0.0; steps],
        max_delay: delay,
        action_next: (0..steps * delay * action_dim)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect(),
        delay: vec![delay as u32; steps],
        time: (0..steps as u64).collect(),
        ..Batch::default()
    };
    let stoch = config.stoch;
    let draws: Vec<f32> = (0..t * b * 2 * stoch).map(|_| rng.random_range(0.0..1.0)).collect();
    let mut results = Vec::new();
    for device in [&flex, &wgpu] {
        let shape = Shape {
            obs_dim,
            frame: None,
            action_dim,
            strategy: Strategy::Extended,
            max_delay: delay,
        };
        let agent = Agent::new(config.clone(), shape, delay, 3, device);
        let data = agent.sequence_batch(&batch);
        let noise = ObserveNoise::new(Tensor::from_data(
            TensorData::new(draws.clone(), [t, b, 2 * stoch]),
            &device.clone().inner(),
        ));
        let (loss, grads, _) = agent.nets.world_model.loss_and_gradients_with(&data, 1, &noise);
        let scalar = |x: &Tensor<1>| x.clone().into_scalar::<f32>();
        results.push([
            scalar(&loss.total),
            scalar(&loss.decoder),
            scalar(&loss.reward),
            scalar(&loss.dynamics),
            global_norm(&agent.nets.world_model, &grads),
        ]);
    }
    for (i, what) in [
        "total loss",
        "decoder loss",
        "reward loss",
        "dynamics loss",
        "gradient norm",
    ]
    .iter()
    .enumerate()
    {
        close(what, results[0][i], results[1][i]);
    }
    eprintln!("flex {:?}\nwgpu {:?}", results[0], results[1]);
}

/// Acting on wgpu, for every strategy and baseline, each through its
/// learner kind as training builds it: a first step, steps whose
/// observation is d = 3 steps old (pending actions the strategy rolls
/// through or reads), and a jump of two observations at once (as random
/// delays bring). Acting samples from the backend's own random numbers, so
/// the actions cannot be compared with flex's; what is checked is that
/// every strategy's path runs on the device and gives actions of the right
/// shape, finite and in [-1, 1].
#[test]
fn every_strategy_acts_on_wgpu() {
    use delaylab::acting::{ActMode, PolicyInput};
    use delaylab::learner;
    use delaylab::train::{TrainOptions, Trainer};
    let Some(wgpu) = wgpu_device() else {
        eprintln!("skipped: no wgpu adapter could be opened (install mesa-vulkan-drivers for lavapipe)");
        return;
    };
    let (delay, envs) = (3, 2);
    for strategy in Strategy::ALL {
        let tmp = tempfile::tempdir().unwrap();
        let s = super::baseline_scenario(
            tmp.path(),
            &format!("{strategy:?}"),
            &format!("Constant({delay})"),
            "env_steps: 1000, prefill: 10, envs: 1, batch: 4, seq_len: 4, checkpoint_every: 0",
        );
        let trainer = Trainer::new(&s.runs[0], None, "w", TrainOptions::default()).unwrap();
        let meta = trainer.meta().clone();
        drop(trainer);
        let learner = learner::kind_of(&meta).unwrap().create(&meta, &wgpu).unwrap();
        let mut policy = learner.evaluation_policy(envs);
        let (obs_dim, action_dim) = (meta.obs_dim, meta.action_dim);
        let obs_time = |t: usize| if t == 6 { 5 } else { t.saturating_sub(delay) };
        for t in 0..8 {
            let k = obs_time(t);
            let view = PolicyInput {
                obs: (0..obs_dim).map(|i| 0.1 * i as f32 - 0.2 + 0.01 * t as f32).collect(),
                obs_time: k,
                episode_start: t == 0,
                previous: vec![0.1; action_dim],
                pending: vec![-0.3; (t - k) * action_dim],
            };
            let actions = policy.act(&vec![view; envs], ActMode::Sample);
            assert_eq!(actions.len(), envs * action_dim, "{strategy:?} at t = {t}");
            assert!(
                actions.iter().all(|a| a.is_finite() && (-1.0..=1.0).contains(a)),
                "{strategy:?} at t = {t}: {actions:?}"
            );
        }
        eprintln!("{strategy:?} ({}): 8 act steps on wgpu", meta.learner);
    }
}
