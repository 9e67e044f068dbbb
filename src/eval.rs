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
    /// The build that evaluated ([`crate::checkpoint::build_id`]: version
    /// and commit); `not recorded` in files from before it was kept.
    #[serde(default = "not_recorded")]
    pub build: String,
}

fn not_recorded() -> String {
    "not recorded".into()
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
        build: checkpoint::build_id(),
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

/// Rows grouped by task, delay, strategy and observability; each cell is
/// the mean over its evaluations (seeds) +- the standard error (over the
/// seeds' means when there are several, else over the episodes).
pub fn format_table(results: &[EvalResult]) -> String {
    /// (task, delay, strategy, observability)
    type Key = (String, String, Strategy, String);
    let mut groups: Vec<(Key, Vec<&EvalResult>)> = Vec::new();
    for r in results {
        let key = (r.task.clone(), r.delay.clone(), r.strategy, r.observability.clone());
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, members)) => members.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    let mut out = format!(
        "{:<24} {:<14} {:<10} {:<14} {:>22} {:>6}  {}\n",
        "task", "delay", "strategy", "observability", "return (mean +- s.e.)", "seeds", "note"
    );
    for ((task, delay, strategy, obs), members) in groups {
        let (mean, se) = mean_se(&members);
        let mut notes = Vec::new();
        if members.iter().any(|m| m.outside_training) {
            notes.push(format!(
                "outside training (trained at delay {})",
                members[0].trained_delay
            ));
        }
        if members.iter().any(|m| m.trained_strategy != strategy) {
            notes.push(format!("trained as {}", members[0].trained_strategy.name()));
        }
        out.push_str(&format!(
            "{:<24} {:<14} {:<10} {:<14} {:>22} {:>6}  {}\n",
            task,
            delay,
            strategy.name(),
            obs,
            format!("{mean:.1} +- {se:.1}"),
            members.len(),
            notes.join("; ")
        ));
    }
    out
}

fn mean_se(members: &[&EvalResult]) -> (f64, f64) {
    if let [one] = members {
        let n = one.returns.len() as f64;
        return (one.mean_return, one.std_return / (n - 1.0).max(1.0).sqrt());
    }
    // Over the seeds' means: the sample standard deviation over sqrt(n).
    let means: Vec<f64> = members.iter().map(|m| m.mean_return).collect();
    let (mean, std) = mean_std(&means);
    let n = means.len() as f64;
    (mean, std * (n / (n - 1.0)).sqrt() / n.sqrt())
}

/// The file evaluations are kept in, beside the runs they evaluate: a JSON
/// list of [`EvalResult`], each evaluation appended to what is there.
pub const RESULTS_FILE: &str = "eval.json";
/// Its table twin, rewritten from the whole list each time.
pub const RESULTS_TABLE: &str = "eval.csv";
/// The largest results file read (hundreds of thousands of evaluations).
pub const MAX_RESULTS_BYTES: u64 = 256 << 20;

/// A results file that could not be read or written.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}", path = path.display())]
pub struct ResultsFileError {
    pub path: std::path::PathBuf,
    pub message: String,
}

/// Reads a results file: a regular file, at most [`MAX_RESULTS_BYTES`]
/// ([`crate::input::read_regular`]).
pub fn read_results(path: &std::path::Path) -> Result<Vec<EvalResult>, ResultsFileError> {
    let fail = |message: String| ResultsFileError {
        path: path.to_path_buf(),
        message,
    };
    let text = crate::input::read_regular(path, MAX_RESULTS_BYTES).map_err(|e| fail(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| fail(format!("not an evaluation list: {e}")))
}

/// Appends `new` to the evaluations kept in `dir` ([`RESULTS_FILE`], and
/// [`RESULTS_TABLE`] rewritten from all of them), each file replaced in one
/// rename, so a crash leaves the old list or the new one. A results file
/// that cannot be read is left as it is and named in the error: nothing
/// recorded before is overwritten.
pub fn append_results(
    dir: &std::path::Path,
    new: &[EvalResult],
) -> Result<(std::path::PathBuf, std::path::PathBuf), ResultsFileError> {
    let fail = |path: &std::path::Path, message: String| ResultsFileError {
        path: path.to_path_buf(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| fail(dir, format!("cannot create: {e}")))?;
    let json = dir.join(RESULTS_FILE);
    let mut all = if json.exists() {
        read_results(&json).map_err(|e| ResultsFileError {
            message: format!(
                "{}; the new evaluations were not recorded (move the file aside and evaluate again)",
                e.message
            ),
            ..e
        })?
    } else {
        Vec::new()
    };
    all.extend_from_slice(new);
    let replace = |path: &std::path::Path, text: &[u8]| {
        let tmp = path.with_extension("tmp");
        std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, path))
            .map_err(|e| fail(path, format!("cannot write: {e}")))
    };
    let text = serde_json::to_string_pretty(&all).map_err(|e| fail(&json, e.to_string()))?;
    replace(&json, text.as_bytes())?;
    let csv = dir.join(RESULTS_TABLE);
    replace(&csv, results_csv(&all).as_bytes())?;
    Ok((csv, json))
}

/// The results as CSV, a row each with everything that makes two
/// comparable (delay, observability, action mode, episodes, environment
/// seed, the build).
pub fn results_csv(results: &[EvalResult]) -> String {
    let mut text = String::from(
        "checkpoint,task,strategy,trained_strategy,trained_delay,delay,observability,mode,seed,env_steps,episodes,mean_return,std_return,outside_training,build\n",
    );
    let quoted = |s: &str| {
        if s.contains([',', '"', '\n']) {
            format!("\"{}\"", s.replace('"', "\"\""))
        } else {
            s.to_string()
        }
    };
    for r in results {
        text.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
            quoted(&r.checkpoint.display().to_string()),
            quoted(&r.task),
            r.strategy.name(),
            r.trained_strategy.name(),
            quoted(&r.trained_delay),
            quoted(&r.delay),
            quoted(&r.observability),
            format!("{:?}", r.mode).to_lowercase(),
            r.seed,
            r.env_steps,
            r.returns.len(),
            r.mean_return,
            r.std_return,
            r.outside_training,
            quoted(&r.build)
        ));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(mean: f64, mode: ActMode) -> EvalResult {
        EvalResult {
            checkpoint: "runs/x/0000-a/checkpoint".into(),
            task: "toy/pendulum".into(),
            strategy: Strategy::Latent,
            trained_strategy: Strategy::Latent,
            trained_delay: "2".into(),
            delay: "uniform 0-4".into(),
            observability: "mask rho=0.5".into(),
            mode,
            seed: 3,
            env_steps: 100,
            returns: vec![mean; 4],
            mean_return: mean,
            std_return: 0.0,
            outside_training: true,
            build: crate::checkpoint::build_id(),
        }
    }

    #[test]
    fn evaluations_are_appended_and_the_table_follows() {
        let tmp = tempfile::tempdir().unwrap();
        let (csv, json) = append_results(tmp.path(), &[result(-10.0, ActMode::Sample)]).unwrap();
        append_results(
            tmp.path(),
            &[result(-20.0, ActMode::Mean), result(-30.0, ActMode::Mean)],
        )
        .unwrap();
        let all = read_results(&json).unwrap();
        assert_eq!(
            all.iter().map(|r| r.mean_return).collect::<Vec<_>>(),
            [-10.0, -20.0, -30.0]
        );
        let table = std::fs::read_to_string(csv).unwrap();
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 4, "{table}");
        assert!(lines[0].ends_with(",episodes,mean_return,std_return,outside_training,build"));
        assert!(
            lines[1].starts_with(
                "runs/x/0000-a/checkpoint,toy/pendulum,latent,latent,2,uniform 0-4,mask rho=0.5,sample,3,100,4,-10,"
            ),
            "{}",
            lines[1]
        );
        assert!(lines[2].contains(",mean,"), "{}", lines[2]);
    }

    #[test]
    fn a_broken_results_file_is_kept_and_named() {
        let tmp = tempfile::tempdir().unwrap();
        let json = tmp.path().join(RESULTS_FILE);
        std::fs::write(&json, "[1, 2").unwrap();
        let e = append_results(tmp.path(), &[result(-10.0, ActMode::Sample)])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("not an evaluation list") && e.contains("not recorded"),
            "{e}"
        );
        assert_eq!(std::fs::read_to_string(&json).unwrap(), "[1, 2");
        // Old files, without the build, read.
        let old = r#"[{"checkpoint":"c","task":"t","strategy":"Latent","trained_strategy":"Latent","trained_delay":"2","delay":"uniform 0..=4","observability":"full","mode":"Mean","seed":0,"env_steps":1,"returns":[1.0],"mean_return":1.0,"std_return":0.0,"outside_training":false}]"#;
        std::fs::write(&json, old).unwrap();
        assert_eq!(read_results(&json).unwrap()[0].build, "not recorded");
        std::fs::remove_file(&json).unwrap();
        std::fs::create_dir(&json).unwrap();
        assert!(
            read_results(&json)
                .unwrap_err()
                .to_string()
                .contains("not a regular file")
        );
    }
}
