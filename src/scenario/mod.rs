//! Scenario files (RON): one format for training runs, evaluations and
//! studies. A file is parsed (ron, with serde's checks of names and types),
//! checked (tasks, delays, grids, sizes) and expanded into numbered runs.
//!
//! ```ron
//! Study(name: "masking", tasks: ["gym/HalfCheetah-v4"], strategies: [Extended, Latent],
//!       delays: [Constant(5)], seeds: [1, 2, 3])
//! ```
//!
//! Every problem is reported with its file, line and column: ron's own
//! errors carry positions, and the checks after deserialising find the
//! offending value's place by reading the text once more into a tree of
//! spans ([`locate`]).
//!
//! Expansion order, which `--run-index` and `--shard` rely on: a study's
//! runs are numbered over tasks x strategies x delays x observability x
//! seeds, each list in file order, the last (seeds) varying fastest; an
//! evaluation's over checkpoints x strategies x delays x observability x
//! seeds; a training file is run 0.

mod check;
mod file;
pub mod locate;
mod messages;
mod table;
mod template;

use std::fmt;
use std::path::{Path, PathBuf};

use serde::Serialize;

pub use file::{
    BaselineSection, EvalFile, EvalOnlySection, EvalSection, ModelSection, Obs, ScenarioFile, StudyFile, TrainFile,
    TrainSection,
};
pub use messages::{closest, edit_distance};
pub use table::{delay_label, format_runs, observability_label};
pub use template::template;

use crate::acting::ActMode;
use crate::delay::{DelaySpec, Observability};
use crate::input::InputError;
use crate::strategy::Strategy;
use locate::{Node, line_col};

/// Scenario files larger than this are refused unread.
pub const MAX_FILE_BYTES: u64 = 1 << 20;
/// A grid may expand to at most this many runs.
pub const MAX_RUNS: usize = 100_000;
/// The most evaluation episodes one evaluation plays (each has an
/// environment of its own, all held at once).
pub const MAX_EVAL_EPISODES: usize = 10_000;
/// The largest train ratio (replayed steps per agent step): beyond it a
/// run would spend hours in the updates between two agent steps.
pub const MAX_TRAIN_RATIO: f64 = 100_000.0;
/// Histogram files larger than this are refused unread.
use crate::delay::spec::MAX_HISTOGRAM_BYTES;
/// At most this many problems are reported at once.
const MAX_PROBLEMS: usize = 20;

/// The three kinds of scenario file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ScenarioKind {
    /// One training run.
    Train,
    /// Evaluations of trained checkpoints over delays, observability and seeds.
    Eval,
    /// A grid of training runs: tasks x strategies x delays x observability x seeds.
    Study,
}

impl ScenarioKind {
    pub fn name(self) -> &'static str {
        match self {
            ScenarioKind::Train => "train",
            ScenarioKind::Eval => "eval",
            ScenarioKind::Study => "study",
        }
    }
}

/// A checked scenario with its runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scenario {
    /// The file it was read from.
    pub path: PathBuf,
    pub name: String,
    pub kind: ScenarioKind,
    /// The grid's axes in expansion order (the last varies fastest).
    pub axes: Vec<Axis>,
    pub runs: Vec<Run>,
}

/// One axis of a grid: its field name and length.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct Axis {
    pub name: &'static str,
    pub len: usize,
}

impl Axis {
    /// `1 task`, `4 strategies`.
    fn describe(&self) -> String {
        let one = match self.name {
            "tasks" => "task",
            "strategies" => "strategy",
            "delays" => "delay",
            "seeds" => "seed",
            "checkpoints" => "checkpoint",
            other => other,
        };
        format!("{} {}", self.len, if self.len == 1 { one } else { self.name })
    }
}

/// One point of the grid, with everything resolved.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Run {
    /// Position in the expansion order, from 0.
    pub index: usize,
    /// Where the run writes: `OUT_DIR/NAME/INDEX-SLUG`.
    pub dir: PathBuf,
    /// The grid's delay: the delay the agent acts under and is evaluated
    /// under. A histogram's path is joined to the scenario file's folder
    /// (as the scenario's path was given), so it is read from where it was
    /// checked.
    pub delay: DelaySpec,
    pub observability: Observability,
    pub seed: u64,
    pub eval: EvalConfig,
    pub job: Job,
}

/// What a run does.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Job {
    Train(Box<TrainJob>),
    Eval(EvalJob),
}

/// A training run (Train and Study files).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainJob {
    pub task: String,
    pub strategy: Strategy,
    /// The delay it trains under: the grid's delay, except for Agnostic,
    /// which trains undelayed (`Constant(0)`) and is evaluated at the grid's
    /// delay.
    pub train_delay: DelaySpec,
    pub obs: Obs,
    pub model: ModelChoice,
    /// The model-free baselines' hyperparameters (read by their learner
    /// only).
    pub baseline: BaselineChoice,
    pub train: TrainConfig,
}

/// An evaluation of a checkpoint (Eval files).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalJob {
    /// The checkpoint directory, relative to the current directory (as
    /// training runs' `dir`).
    pub checkpoint: PathBuf,
    /// `None`: the checkpoint's own strategy.
    pub strategy: Option<Strategy>,
}

/// The agent's configuration: a preset with the file's overrides applied.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelChoice {
    pub preset: String,
    /// Every size and hyperparameter (see [`crate::model::ModelConfig`]).
    #[serde(flatten)]
    pub config: crate::model::ModelConfig,
}

/// The baselines' configuration: a preset with the file's overrides
/// applied.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BaselineChoice {
    pub preset: String,
    #[serde(flatten)]
    pub config: crate::model::BaselineConfig,
}

impl BaselineChoice {
    /// A preset of [`crate::model::BaselineConfig::preset`].
    pub fn preset(name: &str) -> Option<BaselineChoice> {
        Some(BaselineChoice {
            preset: name.to_string(),
            config: crate::model::BaselineConfig::preset(name)?,
        })
    }
}

/// The presets' names, smallest first (the presets themselves are
/// [`crate::model::Preset`]).
pub const PRESETS: [&str; 4] = ["tiny", "small", "medium", "large"];

impl ModelChoice {
    /// A preset, from [`crate::model::Preset`]: small, medium and large are
    /// DreamerV3's (2023) sizes; tiny is delaylab's, for CPUs.
    pub fn preset(name: &str) -> Option<ModelChoice> {
        let preset: crate::model::Preset = name.parse().ok()?;
        Some(ModelChoice {
            preset: name.to_string(),
            config: preset.config(),
        })
    }

    /// The full model configuration.
    pub fn resolve(&self) -> crate::model::ModelConfig {
        self.config.clone()
    }
}

/// Training budget and cadence, in agent steps (one agent step is
/// `action_repeat` control steps of the task).
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct TrainConfig {
    pub env_steps: u64,
    /// Replayed steps per agent step.
    pub train_ratio: f64,
    pub envs: usize,
    pub batch: usize,
    pub seq_len: usize,
    /// Random-action steps before the first update.
    pub prefill: u64,
    pub action_repeat: usize,
    /// 0: only at the end.
    pub checkpoint_every: u64,
    /// The action padding of Extended's actor: the largest delay it handles.
    pub max_delay: usize,
}

/// Evaluation settings.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, serde::Deserialize)]
pub struct EvalConfig {
    pub episodes: usize,
    /// Agent steps between evaluations while training; 0: only at the end
    /// (and always 0 for Eval files).
    pub every: u64,
    pub mode: ActMode,
}

impl Run {
    pub fn task(&self) -> Option<&str> {
        match &self.job {
            Job::Train(t) => Some(&t.task),
            Job::Eval(_) => None,
        }
    }

    /// The strategy; `None` for an evaluation that keeps the checkpoint's.
    pub fn strategy(&self) -> Option<Strategy> {
        match &self.job {
            Job::Train(t) => Some(t.strategy),
            Job::Eval(e) => e.strategy,
        }
    }
}

/// Everything wrong with a scenario file, each problem with its place.
#[derive(Debug, thiserror::Error)]
pub struct ScenarioError {
    pub problems: Vec<InputError>,
}

impl fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.problems[..] {
            [one] => write!(f, "{one}"),
            many => {
                write!(f, "{} problems in the scenario:", many.len())?;
                for problem in many {
                    write!(f, "\n{problem}")?;
                }
                Ok(())
            }
        }
    }
}

impl ScenarioError {
    fn one(path: &Path, line: Option<usize>, column: Option<usize>, message: impl Into<String>) -> Self {
        ScenarioError {
            problems: vec![InputError {
                path: path.to_path_buf(),
                line,
                column,
                message: message.into(),
            }],
        }
    }
}

/// Reads, checks and expands the scenario file at `path`. Histogram files
/// are relative to its folder; `out_dir` and checkpoints to the current
/// directory.
pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
    let unreadable = |e: std::io::Error| ScenarioError::one(path, None, None, format!("cannot read: {e}"));
    let meta = std::fs::metadata(path).map_err(unreadable)?;
    if !meta.is_file() {
        return Err(ScenarioError::one(path, None, None, "not a file"));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(ScenarioError::one(
            path,
            None,
            None,
            format!(
                "the file is {} bytes; scenario files may have at most {MAX_FILE_BYTES}",
                meta.len()
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(unreadable)?;
    let text = String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        let prefix = std::str::from_utf8(&e.as_bytes()[..valid]).unwrap_or("");
        let (line, col) = line_col(prefix, prefix.len());
        ScenarioError::one(path, Some(line), Some(col), "the file is not UTF-8 text")
    })?;
    parse(&text, path)
}

/// Parses, checks and expands scenario `text`; `path` names it in messages
/// and its folder is where relative file names (histograms, checkpoints)
/// are looked up.
pub fn parse(text: &str, path: &Path) -> Result<Scenario, ScenarioError> {
    // A byte-order mark (some editors write one) is not the scenario kind.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let options = ron::Options::default().with_default_extension(
        ron::extensions::Extensions::IMPLICIT_SOME | ron::extensions::Extensions::UNWRAP_VARIANT_NEWTYPES,
    );
    let parsed: Result<ScenarioFile, _> = options.from_str(text);
    let tree = Node::parse(text);
    let file = parsed.map_err(|e| {
        let (line, col, message) = messages::ron_problem(text, &tree, &e);
        ScenarioError::one(path, Some(line), Some(col), message)
    })?;
    check::check(&file, text, tree, path).map_err(|problems| ScenarioError { problems })
}

#[cfg(test)]
mod tests;
