//! Benchmarks that print figures (never timed tests): what one environment
//! step costs against the raw physics it runs, what a training update
//! costs against the FLOPs it does ([`flops`]) and the machine's own
//! matrix-product throughput ([`gemm_gflops`]).

pub mod counters;
pub mod flops;
pub mod sac;

use std::time::{Duration, Instant};

use rand::SeedableRng;
use serde::Serialize;

use crate::env::{self, Env, EnvError, PhysicsState, TaskRng};

/// One task's step cost against raw `mj_step` x substeps on the same
/// states and actions.
#[derive(Clone, Debug, Serialize)]
pub struct EnvStepCost {
    pub task: String,
    pub substeps: usize,
    /// Microseconds per control step of raw `mj_step` calls.
    pub raw_us: f64,
    /// Microseconds per control step through the environment.
    pub env_us: f64,
    pub ratio: f64,
    /// The ratio the project aims to stay under.
    pub target: f64,
}

/// A stretch of steps between resets: the state it starts from and the
/// actions taken.
struct Segment {
    start: PhysicsState,
    actions: Vec<Vec<f64>>,
}

/// The ratio target of a task's suite: Gym steps do little besides
/// physics; dm_control's observations and rewards cost a little more.
pub fn target_ratio(task: &str) -> f64 {
    if task.starts_with("dmc/") { 1.25 } else { 1.10 }
}

/// Measures `task` over `steps` control steps of uniform random actions,
/// `rounds` times, keeping the fastest round of each (the least disturbed
/// by the rest of the machine). Resets happen outside the timed spans, and
/// the raw physics replays exactly the states and actions the environment
/// saw, so both do the same physical work.
pub fn env_step_cost(task: &str, steps: usize, rounds: usize) -> Result<Option<EnvStepCost>, EnvError> {
    let mut env = env::make(task)?;
    if env.sim().is_none() {
        return Ok(None);
    }
    let mut rng = TaskRng::seed_from_u64(17);
    env.reset(Some(17));
    let spec = env.spec().clone();
    let actions: Vec<Vec<f64>> = (0..steps).map(|_| spec.action.sample(&mut rng)).collect();
    let sim = env.sim().expect("checked above");
    let substeps = sim.substeps(spec.dt);
    let mut raw = sim.duplicate();

    let (mut best_env, mut best_raw) = (Duration::MAX, Duration::MAX);
    for _ in 0..rounds.max(1) {
        // The environment, recording the segments between resets.
        let mut segments = Vec::new();
        let mut elapsed = Duration::ZERO;
        let mut current = Segment {
            start: env.physics_state().expect("MuJoCo task"),
            actions: Vec::new(),
        };
        for action in &actions {
            let start = Instant::now();
            let step = env.step(action)?;
            elapsed += start.elapsed();
            current.actions.push(action.clone());
            if step.is_last() {
                env.reset(None);
                let next = Segment {
                    start: env.physics_state().expect("MuJoCo task"),
                    actions: Vec::new(),
                };
                segments.push(std::mem::replace(&mut current, next));
            }
        }
        segments.push(current);
        best_env = best_env.min(elapsed);

        // The same work as raw physics.
        let mut elapsed = Duration::ZERO;
        for segment in &segments {
            raw.set_state(task, &segment.start)?;
            let start = Instant::now();
            for action in &segment.actions {
                raw.step_with_ctrl(action, substeps);
            }
            elapsed += start.elapsed();
        }
        best_raw = best_raw.min(elapsed);
    }
    let per_step = |d: Duration| d.as_secs_f64() * 1e6 / steps as f64;
    let (raw_us, env_us) = (per_step(best_raw), per_step(best_env));
    Ok(Some(EnvStepCost {
        task: task.to_string(),
        substeps,
        raw_us,
        env_us,
        ratio: env_us / raw_us,
        target: target_ratio(task),
    }))
}

/// The step cost of every MuJoCo task.
pub fn all_env_step_costs(steps: usize, rounds: usize) -> Result<Vec<EnvStepCost>, EnvError> {
    let mut rows = Vec::new();
    for task in env::task_names() {
        if let Some(row) = env_step_cost(task, steps, rounds)? {
            rows.push(row);
        }
    }
    Ok(rows)
}

/// The rows as a plain-text table.
pub fn format_env_step_costs(rows: &[EnvStepCost]) -> String {
    let mut out = format!(
        "{:<24} {:>8} {:>10} {:>10} {:>7} {:>7}\n",
        "task", "substeps", "raw us", "env us", "ratio", "target"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<24} {:>8} {:>10.2} {:>10.2} {:>7.3} {:>7.2}{}\n",
            r.task,
            r.substeps,
            r.raw_us,
            r.env_us,
            r.ratio,
            r.target,
            if r.ratio > r.target { "  over target" } else { "" }
        ));
    }
    out
}

/// What the delayed-environment wrapper adds to a step.
#[derive(Clone, Debug, Serialize)]
pub struct DelayOverhead {
    pub task: String,
    pub delay: usize,
    /// Nanoseconds per step of the bare environment.
    pub plain_ns: f64,
    /// Nanoseconds per step through the wrapper, handing every transition
    /// to the trainer as it completes.
    pub delayed_ns: f64,
    pub added_ns: f64,
}

/// Measures the wrapper on `task` at each delay: `steps` steps of the same
/// actions through the bare environment and through the wrapper (episodes
/// restarted outside the timed spans), the fastest of `rounds` rounds each.
pub fn delay_overhead(
    task: &str,
    delays: &[usize],
    steps: usize,
    rounds: usize,
) -> Result<Vec<DelayOverhead>, crate::delay::DelayError> {
    use crate::delay::{DelayedEnv, Transition};
    let mut rows = Vec::new();
    let spec = env::make(task)?.spec().clone();
    let mut rng = TaskRng::seed_from_u64(5);
    let actions: Vec<Vec<f64>> = (0..steps).map(|_| spec.action.sample(&mut rng)).collect();
    for &delay in delays {
        let (mut best_plain, mut best_delayed) = (Duration::MAX, Duration::MAX);
        for _ in 0..rounds.max(1) {
            let mut plain = env::make(task)?;
            plain.reset(Some(1));
            let mut elapsed = Duration::ZERO;
            for action in &actions {
                let start = Instant::now();
                let step = plain.step(action)?;
                elapsed += start.elapsed();
                if step.is_last() {
                    plain.reset(None);
                }
            }
            best_plain = best_plain.min(elapsed);

            let inner = env::make(task)?;
            let mut delayed = DelayedEnv::constant(inner, delay)?;
            delayed.reset(Some(1));
            let mut elapsed = Duration::ZERO;
            let mut stored = 0usize;
            for action in &actions {
                let start = Instant::now();
                delayed.step(action)?;
                delayed.drain_transitions(|t: &Transition<'_>| stored += t.delay + 1);
                elapsed += start.elapsed();
                if delayed.is_over() {
                    delayed.reset(None);
                }
            }
            std::hint::black_box(stored);
            best_delayed = best_delayed.min(elapsed);
        }
        let per_step = |d: Duration| d.as_secs_f64() * 1e9 / steps as f64;
        rows.push(DelayOverhead {
            task: task.to_string(),
            delay,
            plain_ns: per_step(best_plain),
            delayed_ns: per_step(best_delayed),
            added_ns: per_step(best_delayed) - per_step(best_plain),
        });
    }
    Ok(rows)
}

pub fn format_delay_overhead(rows: &[DelayOverhead]) -> String {
    let mut out = format!(
        "{:<24} {:>6} {:>10} {:>11} {:>10}\n",
        "task", "delay", "plain ns", "delayed ns", "added ns"
    );
    for r in rows {
        out.push_str(&format!(
            "{:<24} {:>6} {:>10.1} {:>11.1} {:>10.1}\n",
            r.task, r.delay, r.plain_ns, r.delayed_ns, r.added_ns
        ));
    }
    out
}

/// Seconds per training update (world model, then actor and critic on
/// imagination) for one model configuration and device.
#[derive(Clone, Debug, Serialize)]
pub struct UpdateCost {
    pub device: String,
    pub batch: usize,
    pub seq_len: usize,
    pub horizon: usize,
    pub world_model_params: usize,
    /// Median seconds per update after a warm-up update.
    pub seconds: f64,
    /// The world model's loss and backward pass alone, timed apart from the
    /// update (median): the rest of an update is imagination and behaviour.
    pub world_model_seconds: f64,
    /// The first update, warm-up included (burn compiles nothing ahead).
    pub first_seconds: f64,
    /// The parts the update was split into.
    pub parts: usize,
    /// The update's matrix-product FLOPs (the convolutions' included).
    pub flops: flops::UpdateFlops,
    /// Imagination starts.
    pub starts: usize,
    /// burn-autodiff tensors created per update (median): its forward
    /// operations ([`counters`]).
    pub autodiff_nodes: u64,
    /// Heap allocations per update (median), when the binary counts them.
    pub allocations: Option<u64>,
}

/// The f32 matrix-product throughput of `device` (without autodiff, on all
/// of its threads) in GFLOP/s: the median of `reps` products of two
/// `n` x `n` random matrices after one warm-up product, each waited for.
/// The ceiling an update's achieved GFLOP/s is compared with, measured in
/// the same process because these machines' speed varies by the day.
pub fn gemm_gflops(
    device: crate::model::device::DeviceKind,
    n: usize,
    reps: usize,
) -> Result<f64, crate::model::device::DeviceError> {
    use burn::tensor::{Distribution, Tensor};
    let dev = device.training_device()?.inner();
    let a = Tensor::<2>::random([n, n], Distribution::Uniform(-1.0, 1.0), &dev);
    let b = Tensor::<2>::random([n, n], Distribution::Uniform(-1.0, 1.0), &dev);
    let mut times = Vec::with_capacity(reps);
    for rep in 0..reps.max(1) + 1 {
        let start = Instant::now();
        // Reading one number back waits for the product.
        let _ = a.clone().matmul(b.clone()).slice([0..1, 0..1]).into_scalar::<f32>();
        if rep > 0 {
            times.push(start.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    let seconds = times[times.len() / 2];
    Ok(2.0 * (n as f64).powi(3) / seconds / 1e9)
}

/// One case of [`update_cost`]: `strategy` trains at constant delay
/// `delay` (Extended and Memoryless imagine H + d steps; Latent rolls d
/// prior steps first).
pub struct UpdateCase<'a> {
    pub config: &'a crate::model::ModelConfig,
    pub strategy: crate::strategy::Strategy,
    pub delay: usize,
    pub device: crate::model::device::DeviceKind,
    pub batch: usize,
    pub seq_len: usize,
    pub updates: usize,
    /// Pictures of this size instead of HalfCheetah's vector.
    pub frame: Option<crate::env::FrameShape>,
    /// The parts the update is split into (`None`: the device's default).
    pub parts: Option<usize>,
}

/// Times `updates` full updates ([`Agent::update`]) on random data of
/// HalfCheetah's shapes (17 observations, 6 actions) or of pictures.
///
/// [`Agent::update`]: crate::agent::Agent::update
pub fn update_cost(case: &UpdateCase<'_>) -> Result<UpdateCost, crate::model::device::DeviceError> {
    let &UpdateCase {
        config,
        strategy,
        delay,
        device,
        batch,
        seq_len,
        updates,
        frame,
        parts,
    } = case;
    use crate::agent::Agent;
    use crate::replay::Batch;
    use burn::module::Module;
    use rand::RngExt;
    use rand_distr::{Distribution, Normal, Uniform};

    let dev = device.training_device()?;
    let config = config.clone();
    let horizon = config.horizon;
    let (obs_dim, action_dim) = (if frame.is_some() { 0 } else { 17 }, 6);
    let frame_len = frame.map_or(0, |f| f.len());
    let shape = crate::agent::Shape {
        obs_dim,
        frame,
        action_dim,
        strategy,
        max_delay: delay,
    };
    let mut agent = Agent::new(config, shape, delay, 0, &dev);
    if let Some(parts) = parts {
        agent.update_parts = parts;
    }
    let mut rng = TaskRng::seed_from_u64(0);
    let normal = Normal::new(0.0f32, 1.0).expect("valid");
    let uniform = Uniform::new_inclusive(-1.0f32, 1.0).expect("valid");
    let steps = batch * seq_len;
    let mut times = Vec::new();
    let mut wm_times = Vec::new();
    let (mut nodes, mut allocations) = (Vec::new(), Vec::new());
    for _ in 0..updates.max(1) + 1 {
        let data = Batch {
            batch,
            seq_len,
            obs_dim,
            action_dim,
            obs: (0..steps * obs_dim).map(|_| normal.sample(&mut rng)).collect(),
            frame_len,
            frames: (0..steps * frame_len).map(|_| rng.random::<u8>()).collect(),
            action: (0..steps * action_dim).map(|_| uniform.sample(&mut rng)).collect(),
            reward: (0..steps).map(|_| normal.sample(&mut rng)).collect(),
            is_first: (0..steps).map(|i| f32::from(u8::from(i % seq_len == 0))).collect(),
            is_last: vec![0.0; steps],
            is_terminal: vec![0.0; steps],
            max_delay: delay,
            action_next: (0..steps * delay * action_dim)
                .map(|_| uniform.sample(&mut rng))
                .collect(),
            delay: vec![delay as u32; steps],
            time: (0..steps as u64).collect(),
            ..Batch::default()
        };
        // The world model's share: its loss, backward pass and norm.
        let start = Instant::now();
        let (_, grads, _) = agent
            .nets
            .world_model
            .loss_and_gradients(&agent.sequence_batch(&data), agent.update_parts);
        let _ = crate::model::optim::global_norm(&agent.nets.world_model, &grads);
        wm_times.push(start.elapsed().as_secs_f64());

        let (start, counts) = (Instant::now(), counters::Counts::now());
        agent.update(&data).expect("random data gives finite losses");
        // Wait for the work to finish before stopping the clock.
        let _ = agent.nets.critic.clone().into_record();
        times.push(start.elapsed().as_secs_f64());
        let (n, a) = counters::Counts::since(counts);
        nodes.push(n);
        allocations.push(a);
    }
    let first_seconds = times[0];
    let median_after_warmup = |all: &[f64]| {
        let mut rest = all[1..].to_vec();
        rest.sort_by(f64::total_cmp);
        rest[rest.len() / 2]
    };
    let starts = agent.config.imagination_starts.map_or(steps, |k| k.min(steps));
    let flops = flops::update_flops(
        &agent.config,
        &flops::UpdateShape {
            obs_dim,
            action_dim,
            batch,
            seq_len,
            starts,
            strategy,
            delay,
            frame,
        },
    );
    Ok(UpdateCost {
        flops,
        starts,
        device: device.name().to_string(),
        batch,
        seq_len,
        horizon,
        world_model_params: agent.nets.world_model.num_params(),
        seconds: median_after_warmup(&times),
        world_model_seconds: median_after_warmup(&wm_times),
        first_seconds,
        parts: agent.update_parts,
        autodiff_nodes: median_count(&nodes),
        allocations: allocations
            .iter()
            .copied()
            .collect::<Option<Vec<u64>>>()
            .map(|a| median_count(&a)),
    })
}

/// The median of the counts after the first (warm-up) one.
fn median_count(all: &[u64]) -> u64 {
    let mut rest = all.get(1..).unwrap_or(all).to_vec();
    rest.sort_unstable();
    rest.get(rest.len() / 2).copied().unwrap_or(0)
}

/// Median seconds per policy step of `strategy` at constant delay `delay`
/// for `batch` environments (HalfCheetah's shapes; the networks are fresh,
/// which costs the same as trained ones).
pub fn act_latency(
    config: &crate::model::ModelConfig,
    strategy: crate::strategy::Strategy,
    delay: usize,
    batch: usize,
    steps: usize,
    device: crate::model::device::DeviceKind,
) -> Result<f64, crate::model::device::DeviceError> {
    use crate::acting::PolicyInput;
    use crate::agent::policy::Policy;
    use crate::agent::{AgentNets, Shape};
    let dev = device.device()?;
    let (obs_dim, action_dim) = (17, 6);
    let shape = Shape {
        obs_dim,
        frame: None,
        action_dim,
        strategy,
        max_delay: delay,
    };
    let nets = AgentNets::new(config, shape, 0, &dev);
    let mut policy = Policy::new(&nets, shape, strategy, &dev, batch);
    let mut times = Vec::with_capacity(steps);
    for t in 0..steps + 5 {
        let k = t.saturating_sub(delay);
        let view = PolicyInput {
            obs: vec![0.1; obs_dim],
            obs_time: k,
            episode_start: t == 0,
            previous: vec![0.0; action_dim],
            pending: vec![0.2; (t - k) * action_dim],
        };
        let views = vec![view; batch];
        let start = Instant::now();
        std::hint::black_box(policy.act(&views, crate::acting::ActMode::Sample));
        if t >= 5 {
            times.push(start.elapsed().as_secs_f64());
        }
    }
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// What rendering costs for one task.
#[derive(Clone, Debug, Serialize)]
pub struct RenderCost {
    pub task: String,
    pub size: usize,
    pub quality: crate::env::RenderQuality,
    /// Pictures drawn per second (scene update, drawing and read-back).
    pub frames_per_second: f64,
    /// Control steps per second of the task observed through the camera
    /// (physics and a picture per step).
    pub steps_per_second: f64,
}

/// Times `frames` pictures of `task` at `size` x `size` and `quality`:
/// drawing alone (the same state redrawn) and stepping with a picture per
/// step.
pub fn render_cost(
    task: &str,
    size: usize,
    quality: crate::env::RenderQuality,
    frames: usize,
) -> Result<RenderCost, EnvError> {
    use crate::env::{FrameShape, PixelObs, pixels};
    let shape = FrameShape::square(size).with_quality(quality);
    let mut env = env::make(task)?;
    env.reset(Some(0));
    let mut env = PixelObs::new(env, 0, shape)?;
    let action = vec![0.0; env.spec().action_dim()];
    let mut picture = vec![0; shape.len()];
    let name = env.spec().name.clone();
    let mut draw = |env: &mut PixelObs<Box<dyn Env>>| -> Result<(), EnvError> {
        let sim = env.sim_mut().expect("a pixel task has a simulation");
        Ok(pixels::render(&name, sim, 0, shape, &mut picture)?)
    };
    for _ in 0..10 {
        draw(&mut env)?;
    }
    let start = Instant::now();
    for _ in 0..frames {
        draw(&mut env)?;
    }
    let frames_per_second = frames as f64 / start.elapsed().as_secs_f64();
    let start = Instant::now();
    for _ in 0..frames {
        if env.step(&action)?.is_last() {
            env.reset(None);
        }
    }
    let steps_per_second = frames as f64 / start.elapsed().as_secs_f64();
    Ok(RenderCost {
        task: task.to_string(),
        size,
        quality,
        frames_per_second,
        steps_per_second,
    })
}
