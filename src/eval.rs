//! Evaluating a checkpoint: any delay, any strategy its networks allow,
//! episodes in parallel ([`evaluate_checkpoint`]).

use crate::acting::ActMode;
use crate::delay::DelayError;
use crate::episode::{Chooser, mean_std, run_episodes};
use crate::strategy::Strategy;

/// Why a checkpoint could not be evaluated.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Checkpoint(#[from] crate::checkpoint::CheckpointError),
    #[error(transparent)]
    Stack(#[from] crate::delay::StackError),
    #[error(transparent)]
    Delay(#[from] DelayError),
    #[error(transparent)]
    Device(#[from] crate::model::device::DeviceError),
    #[error(transparent)]
    Learner(#[from] crate::learner::LearnerError),
    #[error("{0}")]
    Unavailable(String),
}

/// What to evaluate a checkpoint with.
#[derive(Clone, Debug)]
pub struct EvalRequest {
    pub delay: crate::delay::DelaySpec,
    /// `None`: the checkpoint's own strategy.
    pub strategy: Option<Strategy>,
    /// `None`: the checkpoint's own.
    pub observability: Option<crate::delay::Observability>,
    pub episodes: usize,
    pub mode: ActMode,
    /// Episode j is reset with `stream_seed(seed, j)`.
    pub seed: u64,
    pub device: crate::model::device::DeviceKind,
}

/// One evaluation's result.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EvalResult {
    pub checkpoint: std::path::PathBuf,
    pub task: String,
    pub strategy: Strategy,
    pub trained_strategy: Strategy,
    pub trained_delay: String,
    pub delay: String,
    pub observability: String,
    pub mode: ActMode,
    pub seed: u64,
    pub env_steps: u64,
    pub returns: Vec<f64>,
    pub mean_return: f64,
    pub std_return: f64,
    /// The delay goes beyond what the actor was trained for (Extended:
    /// longer than its maximum; the others: another delay than trained).
    pub outside_training: bool,
}

/// Plays `request.episodes` episodes of the checkpoint at `dir` (in
/// parallel, one policy batch) and summarises them.
pub fn evaluate_checkpoint(dir: &std::path::Path, request: &EvalRequest) -> Result<EvalResult, EvalError> {
    use crate::checkpoint;
    use crate::scenario::{delay_label, observability_label};
    let meta = checkpoint::read_meta(dir)?;
    let strategy = request.strategy.unwrap_or(meta.strategy);
    meta.strategy.can_act_as(strategy).map_err(EvalError::Unavailable)?;
    let observability = request
        .observability
        .clone()
        .unwrap_or_else(|| meta.observability.clone());
    let device = request.device.device()?;
    let trained = crate::learner::load(dir, &meta, &device)?;
    let mut envs = (0..request.episodes)
        .map(|_| {
            crate::delay::agent_env(
                &meta.task,
                crate::env::TaskParams::default(),
                meta.action_repeat,
                &observability,
                meta.frame,
                &request.delay,
                meta.train.max_delay,
            )
        })
        .collect::<Result<Vec<_>, _>>()?;
    if let Some(env) = envs.first() {
        let expected = checkpoint::Expected {
            task: None,
            obs_dim: Some(env.spec().obs_dim()),
            action_dim: Some(env.spec().action_dim()),
            preset: None,
        };
        checkpoint::check(dir, &meta, &expected)?;
    }
    device.seed(crate::env::stream_seed(request.seed, 0x0000_e7a1));
    let mut policy = trained.policy(strategy, request.episodes);
    let seeds: Vec<u64> = (0..request.episodes as u64)
        .map(|j| crate::env::stream_seed(request.seed, j))
        .collect();
    let episodes = run_episodes(
        &mut envs,
        &seeds,
        Chooser::Policy {
            policy: policy.as_mut(),
            mode: request.mode,
        },
    )?;
    let returns: Vec<f64> = episodes.iter().map(|e| e.total_reward).collect();
    let (mean_return, std_return) = mean_std(&returns);
    let outside_training = meta
        .strategy
        .outside_training(&meta.train_delay, meta.train.max_delay, &request.delay);
    Ok(EvalResult {
        checkpoint: dir.to_path_buf(),
        task: meta.task.clone(),
        strategy,
        trained_strategy: meta.strategy,
        trained_delay: delay_label(&meta.train_delay),
        delay: delay_label(&request.delay),
        observability: observability_label(&observability),
        mode: request.mode,
        seed: request.seed,
        env_steps: meta.env_steps,
        returns,
        mean_return,
        std_return,
        outside_training,
    })
}

/// How an evaluation of many runs is going ([`evaluate_runs`]).
pub enum EvalEvent<'a> {
    /// Run `index` (of `total`) starts.
    Starting {
        index: usize,
        total: usize,
        run: &'a crate::scenario::Run,
    },
    /// Run `index` is done.
    Done { index: usize, result: &'a EvalResult },
}

/// Why an evaluation of many runs ended early.
#[derive(Debug, thiserror::Error)]
pub enum EvalRunsError {
    #[error("stopped after {done} of {total} evaluations")]
    Stopped { done: usize, total: usize },
    #[error("run {index} is not an evaluation")]
    NotEvaluation { index: usize },
    #[error("run {index} ({}): {source}", checkpoint.display())]
    Run {
        index: usize,
        checkpoint: std::path::PathBuf,
        #[source]
        source: EvalError,
    },
}

/// Evaluates the runs of an Eval scenario one after the other, each with
/// its own delay, observability, episodes and seed, and the strategy its
/// run names (else `strategy`, else the checkpoint's own). `stop` is read
/// before each run; `observe` hears each run start and end. The one way
/// `delaylab eval` and the TUI's and REPL's sessions evaluate a scenario.
pub fn evaluate_runs(
    runs: &[crate::scenario::Run],
    strategy: Option<Strategy>,
    device: crate::model::device::DeviceKind,
    stop: &std::sync::atomic::AtomicBool,
    mut observe: impl FnMut(EvalEvent<'_>),
) -> Result<Vec<EvalResult>, EvalRunsError> {
    let total = runs.len();
    let mut results = Vec::with_capacity(total);
    for (index, run) in runs.iter().enumerate() {
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            return Err(EvalRunsError::Stopped { done: index, total });
        }
        observe(EvalEvent::Starting { index, total, run });
        let crate::scenario::Job::Eval(job) = &run.job else {
            return Err(EvalRunsError::NotEvaluation { index: run.index });
        };
        let request = EvalRequest {
            delay: run.delay.clone(),
            strategy: job.strategy.or(strategy),
            observability: Some(run.observability.clone()),
            episodes: run.eval.episodes,
            mode: run.eval.mode,
            seed: run.seed,
            device,
        };
        let checkpoint = crate::checkpoint::checkpoint_dir(&job.checkpoint);
        let result = evaluate_checkpoint(&checkpoint, &request).map_err(|source| EvalRunsError::Run {
            index: run.index,
            checkpoint,
            source,
        })?;
        observe(EvalEvent::Done { index, result: &result });
        results.push(result);
    }
    Ok(results)
}
