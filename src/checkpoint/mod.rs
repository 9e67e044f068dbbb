//! Checkpoints: a directory holding `meta.ron`, which says what the
//! checkpoint is (the kind of agent, task, spaces, model sizes, strategy,
//! delay, progress), and the files the kind of agent keeps (DreamerV3's:
//! `learner/dreamer.rs`).
//!
//! `meta.ron` also lists every other file of the checkpoint with its size
//! and CRC-32. How a checkpoint is written so that crashes never lose it,
//! and how it is found again, is [`store`]'s header.

pub mod store;

use std::io;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::agent::Shape;
use crate::delay::{DelaySpec, Observability};
use crate::model::ModelConfig;
use crate::model::dist::ReturnScale;
use crate::replay::ReplayError;
use crate::scenario::{EvalConfig, TrainConfig};
use crate::strategy::Strategy;

pub use store::{FileSum, Slimmed, keep_only, recover, resolve, save, verify};

pub const META_FILE: &str = "meta.ron";
/// The largest `meta.ron` read: its evaluations and file list for the
/// longest runs are far below this.
pub const MAX_META_BYTES: u64 = 16 << 20;
/// The checkpoint's folder inside a run directory.
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The version of the layout above; a checkpoint with another is refused.
pub const FORMAT: u32 = 1;

/// What a checkpoint is: everything needed to rebuild its agent, check
/// that it fits an environment, and continue its training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub format: u32,
    pub delaylab_version: String,
    /// The kind of agent (`crate::learner`); checkpoints from before the
    /// field are DreamerV3's.
    #[serde(default = "dreamer")]
    pub learner: String,
    /// The scenario file the run came from, and its name and run index.
    pub scenario: Option<PathBuf>,
    pub name: String,
    pub run_index: usize,
    pub task: String,
    pub obs_dim: usize,
    /// The picture's size, for pixel observations (then `obs_dim` is 0).
    #[serde(default)]
    pub frame: Option<crate::env::FrameShape>,
    pub action_dim: usize,
    /// The environment's action bounds (the agent acts in [-1, 1]).
    pub action_low: Vec<f64>,
    pub action_high: Vec<f64>,
    pub action_repeat: usize,
    pub observability: Observability,
    pub preset: String,
    /// The full model configuration: the preset with the overrides applied.
    pub model: ModelConfig,
    /// The model-free baselines' configuration (their learner reads it;
    /// checkpoints from before the field have the `sac` preset's).
    #[serde(default)]
    pub baseline: crate::model::BaselineConfig,
    pub strategy: Strategy,
    /// The delay the agent trained under, and the one it is evaluated at.
    pub train_delay: DelaySpec,
    pub eval_delay: DelaySpec,
    pub train: TrainConfig,
    pub eval: EvalConfig,
    pub seed: u64,
    /// Agent steps taken (all environments together).
    pub env_steps: u64,
    pub updates: u64,
    pub episodes: u64,
    pub return_scale: ReturnScale,
    /// The evaluations so far, oldest first.
    pub evaluations: Vec<EvalRecord>,
    pub has_replay: bool,
    /// Training time so far, over all sessions of the run.
    pub wall_seconds: f64,
    /// The checkpoint's other files with their sizes and checksums
    /// (written by [`save`]; empty in checkpoints from before the field,
    /// which are then not checked).
    #[serde(default)]
    pub files: Vec<FileSum>,
    /// The builds that trained the run, in order, each once per stretch
    /// ([`build_id`]: version and commit); `not recorded` first for a run
    /// whose training began before the field existed.
    #[serde(default)]
    pub trained_by: Vec<String>,
}

/// This build: the crate's version and the commit it was built from
/// (`-dirty` with uncommitted changes, `unknown` outside a git checkout).
pub fn build_id() -> String {
    format!("{} ({})", env!("CARGO_PKG_VERSION"), env!("DELAYLAB_COMMIT"))
}

/// What [`CheckpointMeta::trained_by`] says for training before the field.
pub const NOT_RECORDED: &str = "not recorded";

impl CheckpointMeta {
    /// Notes that this build trains the run from here on: appends
    /// [`build_id`] unless it is the last build named already, after
    /// [`NOT_RECORDED`] where training had happened unrecorded.
    pub fn record_build(&mut self) {
        if self.trained_by.is_empty() && (self.env_steps > 0 || self.updates > 0) {
            self.trained_by.push(NOT_RECORDED.to_string());
        }
        let this = build_id();
        if self.trained_by.last() != Some(&this) {
            self.trained_by.push(this);
        }
    }

    /// What the networks are built for.
    pub fn shape(&self) -> Shape {
        Shape {
            obs_dim: self.obs_dim,
            frame: self.frame,
            action_dim: self.action_dim,
            strategy: self.strategy,
            max_delay: self.train.max_delay,
        }
    }

    /// The delay a strategy that imagines ahead imagines ahead by: the
    /// training delay's largest value.
    pub fn imagination_delay(&self) -> usize {
        self.train_delay.max_delay()
    }
}

/// One evaluation's summary.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub env_steps: u64,
    pub episodes: usize,
    pub mean_return: f64,
    pub std_return: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}: no checkpoint here (no {META_FILE})", path.display())]
    Missing { path: PathBuf },
    #[error("{}: {message}", path.display())]
    Meta { path: PathBuf, message: String },
    #[error("{}: {message}", path.display())]
    Record { path: PathBuf, message: String },
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error("{}: the checkpoint does not fit:\n  {}", path.display(), mismatches.join("\n  "))]
    Mismatch { path: PathBuf, mismatches: Vec<String> },
    #[error("{}: {message}", path.display())]
    Corrupt { path: PathBuf, message: String },
    /// A save stopped at a crash point by the crash-injection tests.
    #[error("the save was stopped at its crash point {point} (a test)")]
    Interrupted { point: usize },
}

fn io_error(path: &Path) -> impl FnOnce(io::Error) -> CheckpointError + '_ {
    move |source| CheckpointError::Io {
        path: path.to_path_buf(),
        source,
    }
}

pub(crate) fn record_error(path: &Path, e: impl std::fmt::Display) -> CheckpointError {
    CheckpointError::Record {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Refuses networks loaded from `path` that hold NaN or infinite weights
/// (saved after a failed update, or damaged in a checkpoint from before
/// checksums).
pub fn check_finite<M: burn::module::Module>(path: &Path, module: &M) -> Result<(), CheckpointError> {
    let (bad, all) = crate::model::optim::non_finite_weights(module);
    if bad == 0 {
        return Ok(());
    }
    Err(CheckpointError::Corrupt {
        path: path.to_path_buf(),
        message: format!(
            "{bad} of its {all} weights are NaN or infinite: the networks cannot act or train from it \
             (an older checkpoint of the run, or training it again, can)"
        ),
    })
}

/// A run directory's checkpoint, or the checkpoint itself.
pub fn checkpoint_dir(dir: &Path) -> PathBuf {
    let inner = dir.join(CHECKPOINT_DIR);
    // A `checkpoint/` that is there but damaged is the one meant: its
    // errors name it (a truncated model.bpk once read as "no meta.ron" in
    // the run folder).
    if inner.symlink_metadata().is_ok() || resolve(&inner).is_ok() {
        inner
    } else {
        dir.to_path_buf()
    }
}

/// Reads `meta.ron` of the checkpoint at `dir` (see [`resolve`]).
pub fn read_meta(dir: &Path) -> Result<CheckpointMeta, CheckpointError> {
    let dir = resolve(dir)?;
    let path = dir.join(META_FILE);
    let text = crate::input::read_regular(&path, MAX_META_BYTES).map_err(io_error(&path))?;
    let meta: CheckpointMeta = ron::from_str(&text).map_err(|e| CheckpointError::Meta {
        path: path.clone(),
        message: format!("{}:{}: {}", e.span.start.line, e.span.start.col, e.code),
    })?;
    if meta.format != FORMAT {
        return Err(CheckpointError::Meta {
            path,
            message: format!(
                "checkpoint format {} (written by delaylab {}); this delaylab reads format {FORMAT}",
                meta.format, meta.delaylab_version
            ),
        });
    }
    validate(&meta).map_err(|message| CheckpointError::Meta {
        path: path.clone(),
        message,
    })?;
    // The list of files with their sizes and checksums is what catches a
    // damaged network or replay; a meta.ron without one is accepted only
    // from the builds before it (the shipped checkpoints), which recorded
    // no builds either. Every build that records itself writes the list.
    if !meta.trained_by.is_empty() && !text.contains("\n    files:") {
        return Err(CheckpointError::Meta {
            path,
            message: format!(
                "it lists no files, though the builds that trained it ({}) always list them with their sizes and \
                 checksums: the list was removed, so the files cannot be checked",
                meta.trained_by.join(", ")
            ),
        });
    }
    Ok(meta)
}

/// Checks the settings of a `meta.ron` (which may have been edited) lie in
/// the ranges a scenario file allows, so that nothing downstream meets a
/// size it cannot build.
fn validate(meta: &CheckpointMeta) -> Result<(), String> {
    let (t, e) = (&meta.train, &meta.eval);
    let ranges: [(&str, u64, u64, u64); 7] = [
        ("train.env_steps", t.env_steps, 1, 1_000_000_000),
        ("train.envs", t.envs as u64, 1, 1024),
        ("train.batch", t.batch as u64, 1, 4096),
        ("train.seq_len", t.seq_len as u64, 2, 4096),
        ("train.action_repeat", t.action_repeat as u64, 1, 1000),
        ("train.max_delay", t.max_delay as u64, 0, crate::delay::MAX_DELAY as u64),
        (
            "eval.episodes",
            e.episodes as u64,
            1,
            crate::scenario::MAX_EVAL_EPISODES as u64,
        ),
    ];
    for (field, value, min, max) in ranges {
        if value < min || value > max {
            return Err(format!("{field} is {value}: it must be from {min} to {max}"));
        }
    }
    let ratio = t.train_ratio;
    if !(ratio.is_finite() && ratio > 0.0 && ratio <= crate::scenario::MAX_TRAIN_RATIO) {
        return Err(format!(
            "train.train_ratio is {ratio:?}: it must be a positive number of at most {}",
            crate::scenario::MAX_TRAIN_RATIO
        ));
    }
    if meta.action_dim == 0 || meta.action_low.len() != meta.action_dim || meta.action_high.len() != meta.action_dim {
        return Err(format!(
            "action_dim is {} with {} lower and {} upper bounds: they must agree, and be at least 1",
            meta.action_dim,
            meta.action_low.len(),
            meta.action_high.len()
        ));
    }
    if (meta.obs_dim == 0) == meta.frame.is_none() {
        return Err(format!(
            "obs_dim is {} and frame is {:?}: a checkpoint reads either a vector (obs_dim at least 1) or a picture",
            meta.obs_dim, meta.frame
        ));
    }
    // Sizes that would be allocated from: bounded before anything is
    // (obs_dim 4294967295 once made `eval` reserve a terabyte).
    if meta.obs_dim > MAX_OBS_DIM || meta.action_dim > MAX_ACTION_DIM {
        return Err(format!(
            "obs_dim is {} and action_dim {}: at most {MAX_OBS_DIM} and {MAX_ACTION_DIM}",
            meta.obs_dim, meta.action_dim
        ));
    }
    if let Some(f) = meta.frame
        && !((1..=MAX_FRAME_SIDE).contains(&f.height) && (1..=MAX_FRAME_SIDE).contains(&f.width))
    {
        return Err(format!(
            "frame is {} x {}: each side must be from 1 to {MAX_FRAME_SIDE}",
            f.height, f.width
        ));
    }
    for (i, (low, high)) in meta.action_low.iter().zip(&meta.action_high).enumerate() {
        if !(low.is_finite() && high.is_finite() && low < high) {
            return Err(format!(
                "action bound {i} is {low} to {high}: bounds must be finite numbers, the lower below the upper"
            ));
        }
    }
    for field in crate::model::MODEL_FIELDS {
        if let Some(text) = meta.model.field_text(field.name) {
            let value: f64 = text.parse().map_err(|_| format!("model.{} is {text}", field.name))?;
            field.range.check(&format!("model.{}", field.name), value, &text)?;
        }
    }
    for field in crate::model::baseline::BASELINE_FIELDS {
        if let Some(text) = meta.baseline.field_text(field.name) {
            let value: f64 = text.parse().map_err(|_| format!("baseline.{} is {text}", field.name))?;
            field.range.check(&format!("baseline.{}", field.name), value, &text)?;
        }
    }
    if meta.env_steps > meta.train.env_steps {
        return Err(format!(
            "env_steps is {}, past the run's budget train.env_steps {}",
            meta.env_steps, meta.train.env_steps
        ));
    }
    if !(meta.wall_seconds.is_finite() && meta.wall_seconds >= 0.0) {
        return Err(format!(
            "wall_seconds is {}: it must be a time, 0 or more",
            meta.wall_seconds
        ));
    }
    for (i, e) in meta.evaluations.iter().enumerate() {
        if !(e.mean_return.is_finite() && e.std_return.is_finite() && e.std_return >= 0.0) || e.episodes == 0 {
            return Err(format!(
                "evaluations[{i}] is {} +- {} at step {} over {} episodes: returns must be finite, the spread 0 or \
                 more, over 1 episode or more",
                e.mean_return, e.std_return, e.env_steps, e.episodes
            ));
        }
    }
    Ok(())
}

/// The largest observation vector a checkpoint may read (MuJoCo's largest
/// task reads 376 values).
pub const MAX_OBS_DIM: usize = 100_000;
/// The most action components.
pub const MAX_ACTION_DIM: usize = 1_000;
/// The largest side of a picture a checkpoint may read.
pub const MAX_FRAME_SIDE: usize = 1_024;

/// What an agent must match to act in an environment.
#[derive(Clone, Debug, PartialEq)]
pub struct Expected<'a> {
    pub task: Option<&'a str>,
    pub obs_dim: Option<usize>,
    pub action_dim: Option<usize>,
    pub preset: Option<&'a str>,
}

/// Every way `meta` differs from `expected`, one line each.
pub fn mismatches(meta: &CheckpointMeta, expected: &Expected<'_>) -> Vec<String> {
    let mut out = Vec::new();
    if let Some(task) = expected.task.filter(|t| *t != meta.task) {
        out.push(format!("task: the checkpoint is for `{}`, not `{task}`", meta.task));
    }
    if let Some(dim) = expected.obs_dim.filter(|d| *d != meta.obs_dim) {
        out.push(format!(
            "observation size: the checkpoint's agent reads {} values, the environment gives {dim}",
            meta.obs_dim
        ));
    }
    if let Some(dim) = expected.action_dim.filter(|d| *d != meta.action_dim) {
        out.push(format!(
            "action size: the checkpoint's agent gives {} values, the environment takes {dim}",
            meta.action_dim
        ));
    }
    if let Some(preset) = expected.preset.filter(|p| *p != meta.preset) {
        out.push(format!(
            "preset: the checkpoint's model is `{}`, not `{preset}`",
            meta.preset
        ));
    }
    out
}

/// Fails with every mismatch between the checkpoint at `dir` and
/// `expected`.
pub fn check(dir: &Path, meta: &CheckpointMeta, expected: &Expected<'_>) -> Result<(), CheckpointError> {
    let mismatches = mismatches(meta, expected);
    if mismatches.is_empty() {
        Ok(())
    } else {
        Err(CheckpointError::Mismatch {
            path: dir.to_path_buf(),
            mismatches,
        })
    }
}

fn dreamer() -> String {
    "dreamer".into()
}

#[cfg(test)]
mod crash_tests;

#[cfg(test)]
mod build_tests {
    use super::*;

    /// The shipped pendulum checkpoint: trained before builds were recorded.
    fn shipped() -> CheckpointMeta {
        read_meta(&Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/pendulum/checkpoint")).unwrap()
    }

    #[test]
    fn each_build_that_trains_a_run_is_named_once_in_order() {
        let mut meta = shipped();
        assert!(meta.trained_by.is_empty(), "the shipped checkpoint predates the field");
        meta.record_build();
        assert_eq!(meta.trained_by, [NOT_RECORDED.to_string(), build_id()]);
        // Resumed again by the same build: nothing new.
        meta.record_build();
        assert_eq!(meta.trained_by.len(), 2);
        // By another build, then this one again.
        meta.trained_by.push("0.0.1 (0123456789ab)".into());
        meta.record_build();
        assert_eq!(meta.trained_by[2..], ["0.0.1 (0123456789ab)".to_string(), build_id()]);

        // A run that has not trained yet names only this build.
        let mut fresh = CheckpointMeta {
            env_steps: 0,
            updates: 0,
            trained_by: Vec::new(),
            ..shipped()
        };
        fresh.record_build();
        assert_eq!(fresh.trained_by, [build_id()]);
        assert!(build_id().starts_with(env!("CARGO_PKG_VERSION")), "{}", build_id());
    }
}
