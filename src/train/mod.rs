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

mod changes;
pub mod lock;
pub mod metrics;
mod runs;
mod steps;
pub mod tensorboard;
pub mod time;

pub use time::TimeSplit;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::SeedableRng;

use crate::agent::NonFinite;
use crate::checkpoint::{self, CHECKPOINT_DIR, CheckpointError, CheckpointMeta, EvalRecord};
use crate::delay::AgentEnv;
use crate::delay::{DelayError, DelaySpec, StackError, agent_env};
use crate::env::{TaskParams, TaskRng, stream_seed};
use crate::episode::{Inputs, action_bounds, mean_std};
use crate::learner::{self, Learner, LearnerError, Metrics};
use crate::model::device::{DeviceError, DeviceKind};
use crate::replay::ReplayError;
use crate::scenario::{Job, Run};
use metrics::MetricsLog;
use steps::{MetricSums, next_multiple};

pub use changes::{config_changes, settings_differences};
pub use runs::{Opened, RUN_MARKER, RunState, open_run, run_state, run_state_of};

/// Written into the run folder when a training session fails (its error),
/// removed when the next one starts: what `study --status` reports.
pub const FAILED_FILE: &str = "failed.txt";

// Sub-streams of the run's seed.
const ENV_STREAM: u64 = 1 << 20;
const EVAL_STREAM: u64 = 2 << 20;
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
    #[error("{}: {why}", dir.display())]
    NotOurs { dir: PathBuf, why: String },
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
    #[error(transparent)]
    Locked(#[from] lock::LockError),
    #[error(transparent)]
    Memory(#[from] crate::learner::memory::MemoryError),
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error(
        "training stopped: {source} (env step {env_steps}); {}",
        match kept {
            Some(dir) => format!(
                "the last good checkpoint is kept in {}. Resumed as it is, the run repeats the same updates on \
                 the same replay; `delaylab train --resume RUN_DIR --fresh-replay` resumes it collecting new \
                 experience, and lower learning rates (a new run) make the updates smaller",
                dir.display()
            ),
            None => "no checkpoint had been written yet: lower the learning rates, or try another seed".to_string(),
        }
    )]
    NonFinite {
        source: NonFinite,
        env_steps: u64,
        kept: Option<PathBuf>,
    },
}

impl From<LearnerError> for TrainError {
    fn from(e: LearnerError) -> Self {
        match e {
            LearnerError::Checkpoint(e) => TrainError::Checkpoint(e),
            LearnerError::Replay(e) => TrainError::Replay(e),
            other
            @ (LearnerError::Unknown { .. } | LearnerError::Mismatch { .. } | LearnerError::Unfinished { .. }) => {
                TrainError::Unsupported(other.to_string())
            }
        }
    }
}

/// Settings of a training session that are not part of the run itself.
#[derive(Clone, Debug)]
pub struct TrainOptions {
    pub device: DeviceKind,
    /// Save the replay buffer with each checkpoint, so that a resumed run
    /// continues with the same data (otherwise it prefills again).
    pub save_replay: bool,
    /// On resume, leave the checkpoint's replay unread and collect random
    /// experience again (after a non-finite stop, whose updates would
    /// otherwise repeat on the same data).
    pub fresh_replay: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            device: DeviceKind::Flex,
            save_replay: true,
            fresh_replay: false,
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
    /// What the latest update measured.
    pub metrics: Option<Metrics>,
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
    /// Where this session's time went.
    pub time: TimeSplit,
    pub last_eval: Option<EvalRecord>,
    pub checkpoint: PathBuf,
}

/// A training run in progress.
pub struct Trainer {
    /// Held for the trainer's life: no other process trains this run.
    _lock: lock::RunLock,
    meta: CheckpointMeta,
    run_dir: PathBuf,
    learner: Box<dyn Learner>,
    envs: Vec<AgentEnv>,
    eval_envs: Vec<AgentEnv>,
    inputs: Inputs,
    prefill_rng: TaskRng,
    /// Steps before which actions are random (the prefill; again after a
    /// resume without a saved replay).
    prefill_until: u64,
    /// Updates owed but not yet made (fractional).
    update_credit: f64,
    /// Where this session's time went.
    time: TimeSplit,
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
        // Before anything in the folder is created or read.
        runs::ensure_ours(&run.dir)?;
        let lock = lock::RunLock::acquire(&run.dir)?;
        let _ = std::fs::remove_file(run.dir.join(FAILED_FILE));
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
        let mut meta = CheckpointMeta {
            format: checkpoint::FORMAT,
            delaylab_version: env!("CARGO_PKG_VERSION").to_string(),
            learner: job.strategy.learner().to_string(),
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
            // The preset of the configuration the learner reads.
            preset: if job.strategy.has_world_model() {
                job.model.preset.clone()
            } else {
                job.baseline.preset.clone()
            },
            model: job.model.resolve(),
            baseline: job.baseline.config.clone(),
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
            files: Vec::new(),
            trained_by: Vec::new(),
        };
        meta.record_build();
        let kind = learner::kind_of(&meta)?;
        // Before anything large is allocated.
        let available = crate::learner::memory::available_bytes();
        crate::learner::memory::check(kind.memory(&meta), available)?;
        let device = options.device.training_device()?;
        device.seed(stream_seed(run.seed, BURN_STREAM));
        let learner = kind.create(&meta, &device)?;
        std::fs::create_dir_all(&run.dir).map_err(|source| TrainError::Io {
            path: run.dir.clone(),
            source,
        })?;
        let log = MetricsLog::create(&run.dir).map_err(|source| TrainError::Io {
            path: run.dir.clone(),
            source,
        })?;
        let prefill_until = train.prefill;
        Self::assemble(lock, meta, learner, log, options, prefill_until, None)
    }

    /// Continues the run whose directory is `run_dir` from its checkpoint.
    pub fn resume(run_dir: &Path, options: TrainOptions) -> Result<Self, TrainError> {
        let run_dir = runs::run_folder_of(run_dir);
        let lock = lock::RunLock::acquire(run_dir)?;
        let _ = std::fs::remove_file(run_dir.join(FAILED_FILE));
        let checkpoint_dir = run_dir.join(CHECKPOINT_DIR);
        let mut meta = checkpoint::read_meta(&checkpoint_dir)?;
        if options.fresh_replay {
            meta.has_replay = false;
        }
        meta.record_build();
        let available = crate::learner::memory::available_bytes();
        crate::learner::memory::check(learner::kind_of(&meta)?.memory(&meta), available)?;
        let device = options.device.training_device()?;
        device.seed(stream_seed(stream_seed(meta.seed, BURN_STREAM), meta.updates));
        let resumed = learner::resume(&checkpoint_dir, &meta, &device)?;
        let (prefill_until, note) = if resumed.experience {
            (0, None)
        } else {
            let until = meta.env_steps + meta.train.prefill;
            let note = if options.fresh_replay {
                "the replay buffer is left unread (fresh replay): collecting random experience again before training"
            } else {
                "the checkpoint holds no replay buffer: collecting random experience again before training"
            };
            (until, Some(note))
        };
        let log = MetricsLog::resume(run_dir, meta.env_steps).map_err(|source| TrainError::Io {
            path: run_dir.to_path_buf(),
            source,
        })?;
        let mut trainer = Self::assemble(
            lock,
            meta,
            resumed.learner,
            log,
            options,
            prefill_until,
            Some(checkpoint_dir),
        )?;
        trainer.pending_note = note;
        Ok(trainer)
    }

    fn assemble(
        lock: lock::RunLock,
        meta: CheckpointMeta,
        learner: Box<dyn Learner>,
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
        // The environment must be the one the networks were built for (a
        // meta.ron may have been edited, or name a task that changed).
        let spec = make(&meta.train_delay)?.spec().clone();
        let mismatches = checkpoint::mismatches(
            &meta,
            &checkpoint::Expected {
                task: None,
                obs_dim: Some(spec.obs_dim()),
                action_dim: Some(spec.action_dim()),
                preset: None,
            },
        );
        let frame_differs = spec.frame != meta.frame;
        if !mismatches.is_empty() || frame_differs {
            let mut mismatches = mismatches;
            if frame_differs {
                mismatches.push(format!(
                    "picture: the checkpoint's agent reads {:?}, task `{}` gives {:?}",
                    meta.frame, meta.task, spec.frame
                ));
            }
            return Err(TrainError::Checkpoint(CheckpointError::Mismatch {
                path: lock.dir().join(CHECKPOINT_DIR),
                mismatches,
            }));
        }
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
            run_dir: lock.dir().to_path_buf(),
            _lock: lock,
            episode_returns: vec![0.0; envs.len()],
            finished_returns: Vec::new(),
            envs,
            eval_envs,
            inputs,
            prefill_rng,
            prefill_until,
            update_credit: 0.0,
            time: TimeSplit::default(),
            sums: MetricSums::new(learner.metric_names()),
            log,
            options,
            started: Instant::now(),
            wall_before,
            last_checkpoint,
            last_log,
            pending_note: None,
            meta,
            learner,
        })
    }

    /// Whether the run has spent its budget of agent steps.
    pub fn is_finished(&self) -> bool {
        self.meta.env_steps >= self.meta.train.env_steps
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
        let result = self.run_session(observer, stop);
        if let Err(error) = &result {
            // For `study --status`, which reads only the run folders.
            let _ = std::fs::write(self.run_dir.join(FAILED_FILE), format!("{error}\n"));
        }
        result
    }

    fn run_session(&mut self, observer: &mut dyn TrainObserver, stop: &AtomicBool) -> Result<TrainSummary, TrainError> {
        if let Some(note) = self.pending_note.take() {
            observer.event(TrainEvent::Note(note));
        }
        let total = self.meta.train.env_steps;
        let every_log = log_interval(total);
        let mut next_log = next_multiple(self.meta.env_steps, every_log);
        let mut next_eval = next_multiple(self.meta.env_steps, self.meta.eval.every);
        let mut next_checkpoint = next_multiple(self.meta.env_steps, self.meta.train.checkpoint_every);
        let batch_steps = self.learner.replayed_per_update().max(1) as f64;
        let updates_per_step = self.meta.train.train_ratio / batch_steps;
        let mut progress = self.progress();
        observer.event(TrainEvent::Progress(&progress));
        while self.meta.env_steps < total {
            if stop.load(Ordering::Relaxed) {
                self.save_checkpoint(observer)?;
                return Ok(self.summary(Outcome::Stopped));
            }
            let prefilling = self.meta.env_steps < self.prefill_until.max(self.meta.train.prefill);
            let clock = Instant::now();
            self.collect(prefilling)?;
            self.time.acting += clock.elapsed().as_secs_f64();
            if !prefilling {
                let clock = Instant::now();
                self.update_credit += updates_per_step * self.envs.len() as f64;
                // A stop is honoured between updates too: at a high train
                // ratio one agent step's updates can take minutes.
                while self.update_credit >= 1.0 && self.learner.can_update() && !stop.load(Ordering::Relaxed) {
                    self.update_once()?;
                    self.update_credit -= 1.0;
                }
                self.time.updating += clock.elapsed().as_secs_f64();
            }
            let steps = self.meta.env_steps;
            let last = steps >= total;
            let mut evaluated = None;
            let due = self.meta.eval.every > 0 && steps >= next_eval;
            if (due || last) && self.meta.eval.episodes > 0 {
                next_eval = next_multiple(steps, self.meta.eval.every);
                let clock = Instant::now();
                evaluated = Some(self.evaluate(observer)?);
                self.time.evaluating += clock.elapsed().as_secs_f64();
            }
            if steps >= next_log || evaluated.is_some() || last {
                next_log = next_multiple(steps, every_log);
                self.write_row(evaluated.as_ref())?;
            }
            if self.meta.train.checkpoint_every > 0 && steps >= next_checkpoint && steps < total {
                next_checkpoint = next_multiple(steps, self.meta.train.checkpoint_every);
                let clock = Instant::now();
                self.save_checkpoint(observer)?;
                self.time.saving += clock.elapsed().as_secs_f64();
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
            updates: self.learner.updates(),
            wall_seconds: self.wall_seconds(),
            time: self.time,
            last_eval: self.meta.evaluations.last().cloned(),
            checkpoint: self.checkpoint_dir(),
        }
    }

    fn progress(&self) -> TrainProgress {
        TrainProgress {
            env_steps: self.meta.env_steps,
            total_steps: self.meta.train.env_steps,
            updates: self.learner.updates(),
            episodes: self.meta.episodes,
            prefilling: self.meta.env_steps < self.prefill_until.max(self.meta.train.prefill),
            wall_seconds: self.wall_seconds(),
            train_return: (!self.finished_returns.is_empty()).then(|| mean_std(&self.finished_returns).0),
            last_eval: self.meta.evaluations.last().cloned(),
            metrics: self.sums.last.clone(),
        }
    }
}
