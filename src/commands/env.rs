use std::io::Write;
use std::time::Instant;

use anyhow::Context;
use delaylab::delay::{DelaySampler, DelaySpec, DelayedEnv};
use delaylab::env::VelocityMask;
use delaylab::env::{self, ActionRepeat, ActionSpace, Env, EnvSpec, FrameShape, PixelObs, TaskParams, TaskRng, pixels};
use delaylab::input;
use rand::SeedableRng;
use serde::Serialize;
use serde_json::json;

use crate::cli::{EnvCommand, ListFormat, ObsKind, RolloutArgs, RolloutFormat};

pub fn run(command: EnvCommand, out: &mut impl Write) -> anyhow::Result<()> {
    match command {
        EnvCommand::List { format } => list(format, out),
        EnvCommand::Rollout(args) => rollout(&args, out),
        EnvCommand::Demo => demo(out),
        EnvCommand::Hardness { gamma, delta, delay } => {
            let text = delaylab::env::toy::hardness_report(gamma, delta, delay).map_err(anyhow::Error::msg)?;
            Ok(write!(out, "{text}")?)
        }
    }
}

fn specs() -> anyhow::Result<Vec<EnvSpec>> {
    env::task_names()
        .into_iter()
        .map(|name| Ok(env::make(name)?.spec().clone()))
        .collect()
}

/// Bounds as one interval when all components share it.
fn describe_action(action: &ActionSpace) -> String {
    match action {
        ActionSpace::Discrete { n } => format!("discrete ({n})"),
        ActionSpace::Continuous { low, high } => {
            if low.iter().all(|l| *l == low[0]) && high.iter().all(|h| *h == high[0]) {
                format!("[{}, {}]", low[0], high[0])
            } else {
                let min = low.iter().copied().fold(f64::INFINITY, f64::min);
                let max = high.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                format!("per component, within [{min}, {max}]")
            }
        }
    }
}

fn list(format: ListFormat, out: &mut impl Write) -> anyhow::Result<()> {
    let specs = specs()?;
    if format == ListFormat::Json {
        let rows: Vec<_> = specs
            .iter()
            .map(|s| {
                json!({
                    "task": s.name, "obs_dim": s.obs_dim(), "action_dim": s.action_dim(),
                    "action": s.action, "dt": s.dt, "episode_limit": s.episode_limit,
                    "obs_fields": s.obs_fields,
                })
            })
            .collect();
        writeln!(out, "{}", serde_json::to_string_pretty(&rows)?)?;
        return Ok(());
    }
    writeln!(
        out,
        "{:<24} {:>4} {:>4}  {:<16} {:>7} {:>6}",
        "task", "obs", "act", "action bounds", "dt (s)", "limit"
    )?;
    for s in &specs {
        writeln!(
            out,
            "{:<24} {:>4} {:>4}  {:<16} {:>7} {:>6}",
            s.name,
            s.obs_dim(),
            s.action_dim(),
            describe_action(&s.action),
            format!("{:.4}", s.dt).trim_end_matches('0').trim_end_matches('.'),
            s.episode_limit
        )?;
    }
    writeln!(
        out,
        "\nlimit: control steps per episode. Observations and bounds as the reference implementations define them."
    )?;
    Ok(())
}

/// The generator of a rollout's random actions: seeded from the rollout's
/// seed, apart from the task's own stream.
fn action_rng(seed: u64) -> TaskRng {
    TaskRng::seed_from_u64(seed ^ 0x5eed_ac71_0000_0000)
}

/// Where a rollout's actions come from: a file, or uniform random draws.
enum ActionSource {
    File(Vec<Vec<f64>>),
    Random(Box<TaskRng>),
}

impl ActionSource {
    fn new(file_actions: Option<Vec<Vec<f64>>>, seed: u64) -> Self {
        match file_actions {
            Some(actions) => ActionSource::File(actions),
            None => ActionSource::Random(Box::new(action_rng(seed))),
        }
    }

    /// Steps to take: the file's length, `--random N`, or `default`.
    fn steps(&self, random: Option<usize>, default: usize) -> usize {
        match self {
            ActionSource::File(actions) => actions.len(),
            ActionSource::Random(_) => random.unwrap_or(default),
        }
    }

    fn action(&mut self, t: usize, spec: &EnvSpec) -> Vec<f64> {
        match self {
            ActionSource::File(actions) => actions[t].clone(),
            ActionSource::Random(rng) => spec.action.sample(rng.as_mut()),
        }
    }
}

fn make_env(args: &RolloutArgs) -> anyhow::Result<Box<dyn Env>> {
    let env = env::make_with(&args.task, TaskParams(args.params.clone()))?;
    let env: Box<dyn Env> = match args.action_repeat {
        None => env,
        Some(k) => Box::new(ActionRepeat::new(env, k).context("--action-repeat")?),
    };
    let env: Box<dyn Env> = match args.mask_velocities {
        None => env,
        Some(rho) => {
            Box::new(VelocityMask::new(env, rho, args.mask_mode, args.mask_seed).context("--mask-velocities")?)
        }
    };
    Ok(match args.obs {
        ObsKind::Proprio => {
            anyhow::ensure!(args.save_frames.is_none(), "--save-frames needs --obs pixels");
            env
        }
        ObsKind::Pixels => {
            anyhow::ensure!(args.size > 0, "--size must be at least 1");
            let shape = FrameShape::square(args.size).with_quality(args.quality);
            Box::new(PixelObs::new(env, 0, shape).context("--obs pixels")?)
        }
    })
}

/// Writes the picture of step `t` into the --save-frames folder, if any.
fn save_frame(args: &RolloutArgs, t: usize, frame: &[u8]) -> anyhow::Result<()> {
    let Some(dir) = &args.save_frames else {
        return Ok(());
    };
    if t == 0 {
        std::fs::create_dir_all(dir).with_context(|| format!("--save-frames: cannot create {}", dir.display()))?;
    }
    let path = dir.join(format!("t{t:05}.png"));
    pixels::write_png(&path, frame, FrameShape::square(args.size))
        .with_context(|| format!("--save-frames: cannot write {}", path.display()))
}

/// The delay the flags ask for, if any.
fn delay_sampler(args: &RolloutArgs) -> anyhow::Result<Option<DelaySampler>> {
    let spec = match (&args.delay, &args.delay_dist) {
        (Some(text), _) => DelaySpec::parse_one(text).context("--delay")?,
        (None, Some(text)) => DelaySpec::parse_one(text).context("--delay-dist")?,
        (None, None) => return Ok(None),
    };
    let spec = spec.load(std::path::Path::new(".")).context("--delay")?;
    Ok(Some(DelaySampler::new(&spec)?))
}

fn rollout(args: &RolloutArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let mut env = make_env(args)?;
    let spec = env.spec().clone();
    let file_actions = match &args.actions {
        Some(path) => Some(input::read_actions(path, spec.action_dim())?),
        None => None,
    };
    if let Some(sampler) = delay_sampler(args)? {
        return delayed_rollout(args, env, sampler, file_actions, out);
    }
    env.reset(Some(args.seed));
    if let Some(path) = &args.init_state {
        let state = input::read_physics_state(path)?;
        env.set_physics_state(&state)
            .with_context(|| format!("{}: cannot use this initial state", path.display()))?;
    }
    let mut actions = ActionSource::new(file_actions, args.seed);
    let steps = actions.steps(args.random, spec.episode_limit);
    let mut printer = Printer::new(args.format, &spec, out)?;
    printer.reset(env.observation())?;
    save_frame(args, 0, env.frame())?;
    let mut total = 0.0;
    for t in 0..steps {
        let action = actions.action(t, &spec);
        let step = env.step(&action).with_context(|| format!("step {}", t + 1))?;
        total += step.reward;
        printer.step(t + 1, env.observation(), &step, total)?;
        save_frame(args, t + 1, env.frame())?;
        if step.is_last() && !args.past_end {
            if t + 1 < steps {
                eprintln!(
                    "episode ended at step {} ({}); {} remaining steps not taken (--past-end takes them)",
                    t + 1,
                    if step.terminated { "terminated" } else { "truncated" },
                    steps - t - 1
                );
            }
            break;
        }
    }
    Ok(())
}

/// One line of a rollout's JSON Lines output; the field order is the
/// documented one.
#[derive(Serialize)]
struct RolloutLine<'a> {
    t: usize,
    obs: &'a [f64],
    #[serde(skip_serializing_if = "Option::is_none")]
    reward: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    terminated: Option<bool>,
    #[serde(skip_serializing_if = "Option::is_none")]
    truncated: Option<bool>,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    delayed: Option<DelayedFields<'a>>,
}

/// What a delayed rollout adds to each line.
#[derive(Serialize)]
struct DelayedFields<'a> {
    /// The env time of the delivered observation.
    obs_time: usize,
    is_new: bool,
    pending: Vec<&'a [f64]>,
    true_obs: &'a [f64],
}

impl<'a> RolloutLine<'a> {
    fn reset(obs: &'a [f64]) -> Self {
        Self {
            t: 0,
            obs,
            reward: None,
            terminated: None,
            truncated: None,
            delayed: None,
        }
    }

    fn step(t: usize, obs: &'a [f64], step: &env::Step) -> Self {
        Self {
            t,
            obs,
            reward: Some(step.reward),
            terminated: Some(step.terminated),
            truncated: Some(step.truncated),
            delayed: None,
        }
    }
}

/// A rollout seen through observation delay.
fn delayed_rollout(
    args: &RolloutArgs,
    env: Box<dyn Env>,
    sampler: DelaySampler,
    file_actions: Option<Vec<Vec<f64>>>,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    let max_delay = sampler.max();
    let mut env = DelayedEnv::new(env, sampler, max_delay)?;
    let spec = env.spec().clone();
    let init_state = args.init_state.as_deref().map(input::read_physics_state).transpose()?;
    env.reset_with(Some(args.seed), |inner| match &init_state {
        None => Ok(()),
        Some(state) => inner.set_physics_state(state),
    })
    .with_context(|| {
        let path = args
            .init_state
            .as_deref()
            .unwrap_or(std::path::Path::new("--init-state"));
        format!("{}: cannot use this initial state", path.display())
    })?;
    let mut actions = ActionSource::new(file_actions, args.seed);
    let steps = actions.steps(args.random, spec.episode_limit + max_delay);
    let dim = spec.action_dim();
    let line = |t: usize, env: &DelayedEnv<Box<dyn Env>>, step: Option<(&delaylab::delay::DelayedStep, bool)>| {
        let delayed = Some(DelayedFields {
            obs_time: env.obs_time(),
            is_new: step.is_none_or(|(s, _)| s.is_new),
            pending: env.history().pending.chunks(dim).collect(),
            true_obs: env.true_observation(),
        });
        let (reward, terminated, truncated) = match step {
            None => (None, None, None),
            Some((s, _)) => (Some(s.reward), Some(s.is_terminal), Some(s.is_last && !s.is_terminal)),
        };
        serde_json::to_string(&RolloutLine {
            t,
            obs: env.observation(),
            reward,
            terminated,
            truncated,
            delayed,
        })
    };
    if args.format == RolloutFormat::Table {
        writeln!(
            out,
            "{}: obs {}, action {}, delay up to {max_delay}; the agent sees o[obs t] while the truth is o[t]",
            spec.name,
            spec.obs_dim(),
            spec.action_dim()
        )?;
        writeln!(
            out,
            "{:>5} {:>6} {:<3} {:>10} {:>11} {:<5} {:<40} truth",
            "t", "obs t", "new", "reward", "return", "end", "agent sees"
        )?;
        writeln!(
            out,
            "{:>5} {:>6} {:<3} {:>10} {:>11} {:<5} {:<40} {}",
            0,
            0,
            "yes",
            "",
            "",
            "",
            format_obs_short(env.observation()),
            format_obs_short(env.true_observation())
        )?;
    } else {
        writeln!(out, "{}", line(0, &env, None)?)?;
    }
    save_frame(args, 0, env.frame())?;
    let mut total = 0.0;
    for t in 0..steps {
        let proposed = actions.action(t, &spec);
        let step = env.step(&proposed).with_context(|| format!("step {}", t + 1))?;
        total += step.reward;
        save_frame(args, t + 1, env.frame())?;
        match args.format {
            RolloutFormat::Jsonl => writeln!(out, "{}", line(t + 1, &env, Some((&step, false)))?)?,
            RolloutFormat::Table => writeln!(
                out,
                "{:>5} {:>6} {:<3} {:>10.4} {:>11.4} {:<5} {:<40} {}",
                t + 1,
                env.obs_time(),
                if step.is_new { "yes" } else { "" },
                step.reward,
                total,
                match (step.is_terminal, step.is_last) {
                    (true, _) => "term",
                    (false, true) => "trunc",
                    _ =>
                        if step.random_action {
                            "rand"
                        } else {
                            ""
                        },
                },
                format_obs_short(env.observation()),
                format_obs_short(env.true_observation())
            )?,
        }
        if env.is_over() {
            break;
        }
    }
    Ok(())
}

/// The first few components, for side-by-side tables.
fn format_obs_short(obs: &[f64]) -> String {
    let shown: Vec<String> = obs.iter().take(4).map(|v| format!("{v:>8.3}")).collect();
    if obs.len() > 4 {
        format!("{} ..", shown.join(" "))
    } else {
        shown.join(" ")
    }
}

/// Prints a rollout as a table or as JSON Lines.
struct Printer<'a, W: Write> {
    format: RolloutFormat,
    out: &'a mut W,
}

/// Observation components the table shows.
const TABLE_OBS: usize = 6;

fn format_obs(obs: &[f64]) -> String {
    let shown: Vec<String> = obs.iter().take(TABLE_OBS).map(|v| format!("{v:>8.4}")).collect();
    let more = obs.len().saturating_sub(TABLE_OBS);
    if more > 0 {
        format!("{} (+{more})", shown.join(" "))
    } else {
        shown.join(" ")
    }
}

impl<'a, W: Write> Printer<'a, W> {
    fn new(format: RolloutFormat, spec: &EnvSpec, out: &'a mut W) -> anyhow::Result<Self> {
        if format == RolloutFormat::Table {
            writeln!(
                out,
                "{}: obs {}, action {} ({}), dt {} s, limit {}",
                spec.name,
                spec.obs_dim(),
                spec.action_dim(),
                describe_action(&spec.action),
                spec.dt,
                spec.episode_limit
            )?;
            writeln!(
                out,
                "{:>5} {:>10} {:>11} {:<4} observation",
                "t", "reward", "return", "end"
            )?;
        }
        Ok(Self { format, out })
    }

    fn reset(&mut self, obs: &[f64]) -> anyhow::Result<()> {
        match self.format {
            RolloutFormat::Jsonl => writeln!(self.out, "{}", serde_json::to_string(&RolloutLine::reset(obs))?)?,
            RolloutFormat::Table => writeln!(self.out, "{:>5} {:>10} {:>11} {:<4} {}", 0, "", "", "", format_obs(obs))?,
        }
        Ok(())
    }

    fn step(&mut self, t: usize, obs: &[f64], step: &env::Step, total: f64) -> anyhow::Result<()> {
        match self.format {
            RolloutFormat::Jsonl => writeln!(self.out, "{}", serde_json::to_string(&RolloutLine::step(t, obs, step))?)?,
            RolloutFormat::Table => {
                let end = match (step.terminated, step.truncated) {
                    (true, _) => "term",
                    (false, true) => "trunc",
                    _ => "",
                };
                writeln!(
                    self.out,
                    "{:>5} {:>10.4} {:>11.4} {:<4} {}",
                    t,
                    step.reward,
                    total,
                    end,
                    format_obs(obs)
                )?
            }
        }
        Ok(())
    }
}

fn demo(out: &mut impl Write) -> anyhow::Result<()> {
    writeln!(
        out,
        "delaylab environments: one episode of uniformly random actions per task (seed 0).\n"
    )?;
    writeln!(
        out,
        "{:<24} {:>4} {:>4} {:>6} {:>12} {:>10}",
        "task", "obs", "act", "steps", "return", "us/step"
    )?;
    for name in env::task_names() {
        let mut env = env::make(name)?;
        let spec = env.spec().clone();
        let mut rng = action_rng(0);
        env.reset(Some(0));
        let (mut steps, mut total) = (0, 0.0);
        let start = Instant::now();
        loop {
            let step = env.step(&spec.action.sample(&mut rng))?;
            steps += 1;
            total += step.reward;
            if step.is_last() {
                break;
            }
        }
        let us = start.elapsed().as_secs_f64() * 1e6 / steps as f64;
        writeln!(
            out,
            "{:<24} {:>4} {:>4} {:>6} {:>12.2} {:>10.1}",
            name,
            spec.obs_dim(),
            spec.action_dim(),
            steps,
            total,
            us
        )?;
    }
    writeln!(
        out,
        "\nNext: `delaylab env list`, `delaylab env rollout --task dmc/cartpole-balance --random 20`, `delaylab --help`."
    )?;
    Ok(())
}
