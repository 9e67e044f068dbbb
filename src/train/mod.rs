//! The training loop: several environments stepped in parallel, random
//! prefill, updates at a fixed train ratio, periodic evaluation on separate
//! environments, metrics, checkpoints, a clean stop and resumption.
//!
//! Cadence, all in agent steps summed over the environments: the first
//! `prefill` steps take random actions and train nothing; after them each
//! step earns `train_ratio / (batch x seq_len)` updates (DreamerV3's train
//! ratio is replayed steps per env step), paid as soon as a whole update is
//! owed. Evaluations run every `eval.every` steps and at the end, on their
//! own environments with fixed seeds (the same episodes each time, so the
//! curve compares like with like). Checkpoints are written every
//! `checkpoint_every` steps, at the end, and when stopped.
//!
//! Reproducibility: one seed determines the networks' initialisation, the
//! environments' resets, the random prefill actions, replay sampling and
//! burn's own random draws (policy and latent samples). The same seed, on
//! the same machine with the same thread count, gives the same run. A
//! resumed run continues with the saved networks, optimisers, return scale
//! and (when saved) replay buffer; its environments start new episodes and
//! burn's generator is reseeded from the seed and the update count, so it
//! follows a different but equally reproducible path from the checkpoint.

pub mod metrics;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::SeedableRng;

use crate::agent::nets::to_agent_action;
use crate::agent::policy::ActMode;
use crate::agent::policy::Policy;
use crate::agent::{Agent, NonFinite, UpdateMetrics};
use crate::checkpoint::{self, CheckpointError, CheckpointMeta, EvalRecord};
use crate::delay::{DelayError, DelaySpec, StackError, Transition, agent_env};
use crate::env::{TaskParams, TaskRng, stream_seed};
use crate::episode::{AgentEnv, Chooser, Inputs, action_bounds, mean_std, run_episodes, step_all};
use crate::model::device::{DeviceError, DeviceKind};
use crate::replay::{Replay, ReplayConfig, ReplayError};
use crate::scenario::{Job, Run};
use metrics::{MetricsLog, Row};

/// The checkpoint's folder inside a run directory.
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The replay keeps at most this many steps (the paper's capacity).
pub const MAX_REPLAY_STEPS: u64 = 1_000_000;

// Sub-streams of the run's seed.
const ENV_STREAM: u64 = 1 << 20;
const EVAL_STREAM: u64 = 2 << 20;
const REPLAY_STREAM: u64 = 3;
const PREFILL_STREAM: u64 = 4;
const BURN_STREAM: u64 = 5;

#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    #[error("{0}")]
    Unsupported(String),
    #[error(
        "{}: already holds a checkpoint; continue it with `delaylab train --resume {}` or remove it",
        dir.display(),
        dir.display()
    )]
    Exists { dir: PathBuf },
    #[error(transparent)]
    Stack(#[from] StackError),
    #[error(transparent)]
    Delay(#[from] DelayError),
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "training stopped: {source} (env step {env_steps}); {}",
        match kept {
            Some(dir) => format!("the last good checkpoint is kept in {}", dir.display()),
            None => "no checkpoint had been written yet".to_string(),
        }
    )]
    NonFinite {
        source: NonFinite,
        env_steps: u64,
        kept: Option<PathBuf>,
    },
}

/// Settings of a training session that are not part of the run itself.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub device: DeviceKind,
    /// Save the replay buffer with each checkpoint, so that a resumed run
    /// continues with the same data (otherwise it prefills again).
    pub save_replay: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            device: DeviceKind::Flex,
            save_replay: true,
        }
    }
}

/// What the loop reports while it runs.
#[derive(Clone, Debug, Default)]
pub struct TrainProgress {
    pub env_steps: u64,
    pub total_steps: u64,
    pub updates: u64,
    pub episodes: u64,
    pub prefilling: bool,
    pub wall_seconds: f64,
    /// Mean return of the training episodes in the last logging interval.
    pub train_return: Option<f64>,
    pub last_eval: Option<EvalRecord>,
    pub metrics: Option<UpdateMetrics>,
}

/// Events a caller can watch (a progress bar, a TUI session).
pub enum TrainEvent<'a> {
    Progress(&'a TrainProgress),
    Evaluated(&'a EvalRecord),
    Checkpointed(&'a Path),
    /// Something the user should know that does not stop the run.
    Note(&'a str),
}

pub trait TrainObserver {
    fn event(&mut self, event: TrainEvent<'_>);
}

/// Watches nothing.
pub struct Quiet;

impl TrainObserver for Quiet {
    fn event(&mut self, _: TrainEvent<'_>) {}
}

/// How a session ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    /// The budget was reached.
    Finished,
    /// Stopped on request, after a checkpoint.
    Stopped,
}

#[derive(Clone, Debug)]
pub struct TrainSummary {
    pub outcome: Outcome,
    pub env_steps: u64,
    pub updates: u64,
    pub wall_seconds: f64,
    pub last_eval: Option<EvalRecord>,
    pub checkpoint: PathBuf,
}

/// Sums of update metrics over a logging interval.
#[derive(Default)]
struct MetricSums {
    sums: Vec<f64>,
    count: usize,
    last: Option<UpdateMetrics>,
}

impl MetricSums {
    fn add(&mut self, m: &UpdateMetrics) {
        let fields = m.fields();
        if self.sums.is_empty() {
            self.sums = vec![0.0; fields.len()];
        }
        for (sum, (_, v)) in self.sums.iter_mut().zip(fields) {
            *sum += f64::from(v);
        }
        self.count += 1;
        self.last = Some(*m);
    }

    fn take_means(&mut self) -> Vec<(&'static str, Option<f64>)> {
        let names = UpdateMetrics::default().fields();
        let out = names
            .iter()
            .enumerate()
            .map(|(i, (name, _))| (*name, (self.count > 0).then(|| self.sums[i] / self.count as f64)))
            .collect();
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.count = 0;
        out
    }
}

/// A training run in progress.
pub struct Trainer {
    meta: CheckpointMeta,
    run_dir: PathBuf,
    agent: Agent,
    replay: Replay,
    envs: Vec<AgentEnv>,
    eval_envs: Vec<AgentEnv>,
    inputs: Inputs,
    prefill_rng: TaskRng,
    policy: Option<Policy>,
    /// Steps before which actions are random (the prefill; again after a
    /// resume without a saved replay).
    prefill_until: u64,
    /// Updates owed but not yet made (fractional).
    update_credit: f64,
    episode_returns: Vec<f64>,
    finished_returns: Vec<f64>,
    sums: MetricSums,
    log: MetricsLog,
    options: TrainOptions,
    started: Instant,
    wall_before: f64,
    last_checkpoint: Option<PathBuf>,
    last_log: (u64, u64, f64),
    /// A note for the observer, given when the run starts.
    pending_note: Option<&'static str>,
}

fn log_interval(total: u64) -> u64 {
    (total / 100).clamp(100, 5_000)
}

impl Trainer {
    /// Starts run `run` (of the scenario at `scenario`, named `name`) in
    /// its directory.
    pub fn new(run: &Run, scenario: Option<&Path>, name: &str, options: TrainOptions) -> Result<Self, TrainError> {
        let Job::Train(job) = &run.job else {
            return Err(TrainError::Unsupported(
                "this is an evaluation, not a training run: use `delaylab eval`".into(),
            ));
        };
        let checkpoint_dir = run.dir.join(CHECKPOINT_DIR);
        if checkpoint::resolve(&checkpoint_dir).is_ok() {
            return Err(TrainError::Exists { dir: run.dir.clone() });
        }
        let train = &job.train;
        let make = |delay: &DelaySpec| {
            agent_env(
                &job.task,
                TaskParams::default(),
                train.action_repeat,
                &run.observability,
                job.obs.frame(),
                delay,
                train.max_delay,
            )
        };
        let probe = make(&job.train_delay)?;
        let spec = probe.spec().clone();
        let Some((low, high)) = action_bounds(&spec) else {
            return Err(TrainError::Unsupported(format!(
                "task `{}` has discrete actions; the agent handles continuous actions only",
                job.task
            )));
        };
        let meta = CheckpointMeta {
            format: checkpoint::FORMAT,
            delaylab_version: env!("CARGO_PKG_VERSION").to_string(),
            scenario: scenario.map(Path::to_path_buf),
            name: name.to_string(),
            run_index: run.index,
            task: job.task.clone(),
            obs_dim: spec.obs_dim(),
            frame: spec.frame,
            action_dim: spec.action_dim(),
            action_low: low.to_vec(),
            action_high: high.to_vec(),
            action_repeat: train.action_repeat,
            observability: run.observability.clone(),
            preset: job.model.preset.clone(),
            model: job.model.resolve(),
            strategy: job.strategy,
            train_delay: job.train_delay.clone(),
            eval_delay: run.delay.clone(),
            train: train.clone(),
            eval: run.eval.clone(),
            seed: run.seed,
            env_steps: 0,
            updates: 0,
            episodes: 0,
            return_scale: Default::default(),
            evaluations: Vec::new(),
            has_replay: false,
            wall_seconds: 0.0,
        };
        let device = options.device.training_device()?;
        device.seed(stream_seed(run.seed, BURN_STREAM));
        let agent = Agent::new(
            meta.model.clone(),
            meta.shape(),
            meta.imagination_delay(),
            meta.seed,
            &device,
        );
        let replay = Replay::new(replay_config(&meta), stream_seed(meta.seed, REPLAY_STREAM))?;
        std::fs::create_dir_all(&run.dir).map_err(|source| TrainError::Io {
            path: run.dir.clone(),
            source,
        })?;
        let log = MetricsLog::create(&run.dir).map_err(|source| TrainError::Io {
            path: run.dir.clone(),
            source,
        })?;
        let prefill_until = train.prefill;
        Self::assemble(meta, run.dir.clone(), agent, replay, log, options, prefill_until, None)
    }

    /// Continues the run whose directory is `run_dir` from its checkpoint.
    pub fn resume(run_dir: &Path, options: TrainOptions) -> Result<Self, TrainError> {
        let checkpoint_dir = run_dir.join(CHECKPOINT_DIR);
        let meta = checkpoint::read_meta(&checkpoint_dir)?;
        let device = options.device.training_device()?;
        device.seed(stream_seed(stream_seed(meta.seed, BURN_STREAM), meta.updates));
        let agent = checkpoint::load_agent(&checkpoint_dir, &meta, &device)?;
        let (replay, prefill_until, note) = if meta.has_replay {
            (
                checkpoint::load_replay(&checkpoint_dir, &replay_config(&meta))?,
                0,
                None,
            )
        } else {
            let fresh = Replay::new(
                replay_config(&meta),
                stream_seed(stream_seed(meta.seed, REPLAY_STREAM), meta.env_steps),
            )?;
            let until = meta.env_steps + meta.train.prefill;
            let note = "the checkpoint holds no replay buffer: collecting random experience again before training";
            (fresh, until, Some(note))
        };
        let log = MetricsLog::resume(run_dir, meta.env_steps).map_err(|source| TrainError::Io {
            path: run_dir.to_path_buf(),
            source,
        })?;
        let mut trainer = Self::assemble(
            meta,
            run_dir.to_path_buf(),
            agent,
            replay,
            log,
            options,
            prefill_until,
            Some(checkpoint_dir),
        )?;
        trainer.pending_note = note;
        Ok(trainer)
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble(
        meta: CheckpointMeta,
        run_dir: PathBuf,
        agent: Agent,
        replay: Replay,
        log: MetricsLog,
        options: TrainOptions,
        prefill_until: u64,
        last_checkpoint: Option<PathBuf>,
    ) -> Result<Self, TrainError> {
        let make = |delay: &DelaySpec| {
            agent_env(
                &meta.task,
                TaskParams::default(),
                meta.action_repeat,
                &meta.observability,
                meta.frame,
                delay,
                meta.train.max_delay,
            )
        };
        // Each (re)start begins new episodes with seeds of its own.
        let session = meta.episodes;
        let mut envs = Vec::with_capacity(meta.train.envs);
        for i in 0..meta.train.envs {
            let mut env = make(&meta.train_delay)?;
            env.reset(Some(stream_seed(meta.seed, ENV_STREAM + i as u64 + (session << 8))));
            envs.push(env);
        }
        // Evaluation is at the run's delay (Agnostic trains undelayed).
        let eval_envs = (0..meta.eval.episodes)
            .map(|_| make(&meta.eval_delay))
            .collect::<Result<Vec<_>, _>>()?;
        let inputs = Inputs::new(envs.len(), meta.shape().input_dim(), meta.action_dim);
        let prefill_rng = TaskRng::seed_from_u64(stream_seed(stream_seed(meta.seed, PREFILL_STREAM), meta.env_steps));
        let wall_before = meta.wall_seconds;
        let last_log = (meta.env_steps, meta.updates, wall_before);
        Ok(Self {
            episode_returns: vec![0.0; envs.len()],
            finished_returns: Vec::new(),
            envs,
            eval_envs,
            inputs,
            prefill_rng,
            policy: None,
            prefill_until,
            update_credit: 0.0,
            sums: MetricSums::default(),
            log,
            options,
            started: Instant::now(),
            wall_before,
            last_checkpoint,
            last_log,
            pending_note: None,
            meta,
            run_dir,
            agent,
            replay,
        })
    }

    pub fn meta(&self) -> &CheckpointMeta {
        &self.meta
    }

    pub fn run_dir(&self) -> &Path {
        &self.run_dir
    }

    pub fn checkpoint_dir(&self) -> PathBuf {
        self.run_dir.join(CHECKPOINT_DIR)
    }

    fn wall_seconds(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Trains until the budget is spent or `stop` is set (then it saves a
    /// checkpoint and returns [`Outcome::Stopped`]).
    pub fn run(&mut self, observer: &mut dyn TrainObserver, stop: &AtomicBool) -> Result<TrainSummary, TrainError> {
        if let Some(note) = self.pending_note.take() {
            observer.event(TrainEvent::Note(note));
        }
        let total = self.meta.train.env_steps;
        let every_log = log_interval(total);
        let mut next_log = next_multiple(self.meta.env_steps, every_log);
        let mut next_eval = next_multiple(self.meta.env_steps, self.meta.eval.every);
        let mut next_checkpoint = next_multiple(self.meta.env_steps, self.meta.train.checkpoint_every);
        let batch_steps = (self.meta.train.batch * self.meta.train.seq_len) as f64;
        let updates_per_step = self.meta.train.train_ratio / batch_steps;
        let mut progress = self.progress();
        observer.event(TrainEvent::Progress(&progress));
        while self.meta.env_steps < total {
            if stop.load(Ordering::Relaxed) {
                self.save_checkpoint(observer)?;
                return Ok(self.summary(Outcome::Stopped));
            }
            let prefilling = self.meta.env_steps < self.prefill_until.max(self.meta.train.prefill);
            self.collect(prefilling)?;
            if !prefilling {
                self.update_credit += updates_per_step * self.envs.len() as f64;
                let mut updated = false;
                while self.update_credit >= 1.0 && self.replay.can_sample(self.meta.train.seq_len) {
                    self.update_once()?;
                    self.update_credit -= 1.0;
                    updated = true;
                }
                if updated && let Some(policy) = &mut self.policy {
                    policy.refresh(&self.agent.nets);
                }
            }
            let steps = self.meta.env_steps;
            let last = steps >= total;
            let mut evaluated = None;
            let due = self.meta.eval.every > 0 && steps >= next_eval;
            if (due || last) && self.meta.eval.episodes > 0 {
                next_eval = next_multiple(steps, self.meta.eval.every);
                evaluated = Some(self.evaluate(observer)?);
            }
            if steps >= next_log || evaluated.is_some() || last {
                next_log = next_multiple(steps, every_log);
                self.write_row(evaluated.as_ref())?;
            }
            if self.meta.train.checkpoint_every > 0 && steps >= next_checkpoint && steps < total {
                next_checkpoint = next_multiple(steps, self.meta.train.checkpoint_every);
                self.save_checkpoint(observer)?;
            }
            progress = self.progress();
            progress.prefilling = prefilling;
            observer.event(TrainEvent::Progress(&progress));
        }
        self.save_checkpoint(observer)?;
        observer.event(TrainEvent::Progress(&self.progress()));
        Ok(self.summary(Outcome::Finished))
    }

    fn summary(&self, outcome: Outcome) -> TrainSummary {
        TrainSummary {
            outcome,
            env_steps: self.meta.env_steps,
            updates: self.agent.updates,
            wall_seconds: self.wall_seconds(),
            last_eval: self.meta.evaluations.last().cloned(),
            checkpoint: self.checkpoint_dir(),
        }
    }

    fn progress(&self) -> TrainProgress {
        TrainProgress {
            env_steps: self.meta.env_steps,
            total_steps: self.meta.train.env_steps,
            updates: self.agent.updates,
            episodes: self.meta.episodes,
            prefilling: self.meta.env_steps < self.prefill_until.max(self.meta.train.prefill),
            wall_seconds: self.wall_seconds(),
            train_return: (!self.finished_returns.is_empty()).then(|| mean_std(&self.finished_returns).0),
            last_eval: self.meta.evaluations.last().cloned(),
            metrics: self.sums.last,
        }
    }

    /// One step of every training environment, its experience stored.
    fn collect(&mut self, random: bool) -> Result<(), TrainError> {
        let active = vec![true; self.envs.len()];
        let steps = if random {
            step_all(
                &mut self.envs,
                &active,
                &mut Chooser::Random {
                    rng: &mut self.prefill_rng,
                },
                &mut self.inputs,
            )?
        } else {
            let n = self.envs.len();
            let (shape, strategy) = (self.meta.shape(), self.meta.strategy);
            let policy = self
                .policy
                .get_or_insert_with(|| Policy::new(&self.agent.nets, shape, strategy, self.agent.device(), n));
            step_all(
                &mut self.envs,
                &active,
                &mut Chooser::Policy {
                    policy,
                    mode: ActMode::Sample,
                },
                &mut self.inputs,
            )?
        };
        let (low, high) = (&self.meta.action_low, &self.meta.action_high);
        for (i, (env, step)) in self.envs.iter_mut().zip(steps).enumerate() {
            let step = step.expect("every environment is active");
            self.episode_returns[i] += step.reward;
            store_transitions(env, &mut self.replay, i, low, high)?;
            if env.is_over() {
                self.finished_returns.push(self.episode_returns[i]);
                self.episode_returns[i] = 0.0;
                self.meta.episodes += 1;
                env.reset(None);
            }
        }
        self.meta.env_steps += self.envs.len() as u64;
        Ok(())
    }

    fn update_once(&mut self) -> Result<(), TrainError> {
        let (batch, seq_len) = (self.meta.train.batch, self.meta.train.seq_len);
        let data = self
            .replay
            .sample(batch, seq_len)
            .expect("checked that the replay can sample");
        match self.agent.update(&data) {
            Ok(metrics) => {
                self.sums.add(&metrics);
                self.meta.updates = self.agent.updates;
                Ok(())
            }
            Err(source) => Err(TrainError::NonFinite {
                source,
                env_steps: self.meta.env_steps,
                kept: self.last_checkpoint.clone(),
            }),
        }
    }

    /// Plays the evaluation episodes with the current policy.
    fn evaluate(&mut self, observer: &mut dyn TrainObserver) -> Result<EvalRecord, TrainError> {
        let episodes = self.eval_envs.len();
        let seeds: Vec<u64> = (0..episodes as u64)
            .map(|j| stream_seed(self.meta.seed, EVAL_STREAM + j))
            .collect();
        let mut policy = Policy::new(
            &self.agent.nets,
            self.meta.shape(),
            self.meta.strategy,
            self.agent.device(),
            episodes,
        );
        let chooser = Chooser::Policy {
            policy: &mut policy,
            mode: self.meta.eval.mode,
        };
        let results = run_episodes(&mut self.eval_envs, &seeds, chooser)?;
        let returns: Vec<f64> = results.iter().map(|e| e.total_reward).collect();
        let (mean, std) = mean_std(&returns);
        let record = EvalRecord {
            env_steps: self.meta.env_steps,
            episodes,
            mean_return: mean,
            std_return: std,
        };
        self.meta.evaluations.push(record.clone());
        observer.event(TrainEvent::Evaluated(&record));
        Ok(record)
    }

    fn write_row(&mut self, eval: Option<&EvalRecord>) -> Result<(), TrainError> {
        let wall = self.wall_seconds();
        let (steps0, updates0, wall0) = self.last_log;
        let dt = (wall - wall0).max(1e-9);
        let train_return = (!self.finished_returns.is_empty()).then(|| mean_std(&self.finished_returns).0);
        self.finished_returns.clear();
        let mut row: Row = vec![
            ("env_steps", Some(self.meta.env_steps as f64)),
            ("updates", Some(self.agent.updates as f64)),
            ("episodes", Some(self.meta.episodes as f64)),
            ("wall_seconds", Some(wall)),
            ("env_steps_per_second", Some((self.meta.env_steps - steps0) as f64 / dt)),
            ("updates_per_second", Some((self.agent.updates - updates0) as f64 / dt)),
            ("train_return", train_return),
            ("eval_return", eval.map(|e| e.mean_return)),
            ("eval_return_std", eval.map(|e| e.std_return)),
            ("replay_steps", Some(self.replay.len() as f64)),
        ];
        row.extend(self.sums.take_means());
        self.last_log = (self.meta.env_steps, self.agent.updates, wall);
        self.log.write(&row).map_err(|source| TrainError::Io {
            path: self.log.dir().to_path_buf(),
            source,
        })
    }

    fn save_checkpoint(&mut self, observer: &mut dyn TrainObserver) -> Result<(), TrainError> {
        self.meta.wall_seconds = self.wall_seconds();
        self.meta.updates = self.agent.updates;
        self.meta.return_scale = self.agent.return_scale;
        let dir = self.checkpoint_dir();
        let replay = self.options.save_replay.then_some(&self.replay);
        checkpoint::save(&dir, &self.meta, &self.agent, replay)?;
        self.last_checkpoint = Some(dir.clone());
        observer.event(TrainEvent::Checkpointed(&dir));
        Ok(())
    }
}

/// Stores the transitions `env` has completed in stream `stream` of
/// `replay`, with their actions (the one taken at each observation and the
/// executed ones after it, `action_next`) in the agent's [-1, 1] space.
pub fn store_transitions(
    env: &mut AgentEnv,
    replay: &mut Replay,
    stream: usize,
    low: &[f64],
    high: &[f64],
) -> Result<(), ReplayError> {
    let action_dim = low.len();
    let mut action = vec![0.0f64; action_dim];
    let mut next = Vec::new();
    let mut scratch = vec![0.0f32; action_dim];
    let mut failure = None;
    env.drain_transitions(|t: &Transition<'_>| {
        to_agent_action(t.action, low, high, &mut scratch);
        action.iter_mut().zip(&scratch).for_each(|(a, s)| *a = f64::from(*s));
        if t.is_last {
            // Nothing is executed after the end.
            action.fill(0.0);
        }
        next.clear();
        for executed in t.action_next.chunks(action_dim.max(1)) {
            to_agent_action(executed, low, high, &mut scratch);
            next.extend(scratch.iter().map(|&s| f64::from(s)));
        }
        // The padding after the executed actions stays zero.
        let executed = (t.delay * action_dim).min(next.len());
        next[executed..].iter_mut().for_each(|v| *v = 0.0);
        let stored = Transition {
            action: &action,
            action_next: &next,
            ..*t
        };
        if let Err(e) = replay.insert(stream, &stored)
            && failure.is_none()
        {
            failure = Some(e);
        }
    });
    failure.map_or(Ok(()), Err)
}

/// The replay's sizes for a run.
fn replay_config(meta: &CheckpointMeta) -> ReplayConfig {
    let needed = meta.train.env_steps.max((meta.train.batch * meta.train.seq_len) as u64);
    ReplayConfig {
        capacity: needed.min(MAX_REPLAY_STEPS) as usize,
        obs_dim: meta.obs_dim,
        action_dim: meta.action_dim,
        max_delay: meta.train.max_delay,
        streams: meta.train.envs,
        frame_len: meta.frame.map_or(0, |f| f.len()),
    }
}

/// The first multiple of `every` above `now` (`u64::MAX` when `every` is 0).
fn next_multiple(now: u64, every: u64) -> u64 {
    now.checked_div(every).map_or(u64::MAX, |k| (k + 1) * every)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delay::Observability;

    #[test]
    fn stored_action_next_is_what_was_executed_under_delay() {
        let d = 3;
        let mut env = agent_env(
            "toy/pendulum",
            TaskParams::default(),
            1,
            &Observability::Full,
            None,
            &DelaySpec::Constant(d),
            5,
        )
        .unwrap();
        let mut replay = Replay::new(
            ReplayConfig {
                capacity: 100,
                obs_dim: 3,
                action_dim: 1,
                max_delay: 5,
                streams: 1,
                frame_len: 0,
            },
            0,
        )
        .unwrap();
        env.reset(Some(4));
        let (low, high) = ([-2.0], [2.0]);
        let mut executed = Vec::new();
        for t in 0..30 {
            // Torques in [-2, 2]; the agent's view is torque / 2.
            let torque = ((t as f64) * 0.7).sin() * 2.0;
            let step = env.step(&[torque]).unwrap();
            // Before o_0 arrives the wrapper acts at random: read back what ran.
            let ran = env.history().pending.last().copied().unwrap_or(torque);
            assert!(step.random_action || (ran - torque).abs() < 1e-12);
            executed.push(ran / 2.0);
            store_transitions(&mut env, &mut replay, 0, &low, &high).unwrap();
        }
        // Every stored step k has a_k and a_k .. a_{k+d-1} in action_next.
        let batch = replay.sample(1, 20).unwrap();
        for step in 0..20 {
            let k = batch.time[step] as usize;
            assert!((f64::from(batch.action[step]) - executed[k]).abs() < 1e-6);
            let next = batch.action_next_at(0, step);
            for (j, a) in next.iter().enumerate() {
                let want = if j < d { executed[k + j] } else { 0.0 };
                assert!((f64::from(*a) - want).abs() < 1e-6, "k={k} j={j}: {a} vs {want}");
            }
            assert_eq!(batch.delay[step], d as u32);
        }
    }

    #[test]
    fn cadences_fall_on_multiples() {
        assert_eq!(next_multiple(0, 100), 100);
        assert_eq!(next_multiple(100, 100), 200);
        assert_eq!(next_multiple(150, 100), 200);
        assert_eq!(next_multiple(5, 0), u64::MAX);
        assert_eq!(log_interval(5_000), 100);
        assert_eq!(log_interval(10_000_000), 5_000);
    }
}
