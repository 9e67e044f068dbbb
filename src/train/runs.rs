//! What a run's folder says about it (new, interrupted, finished, trained
//! with other settings), and opening it to train on: created, resumed, or
//! skipped with the reason. `delaylab study` and the TUI's and REPL's
//! training sessions go through it alike, so a finished run is never
//! started again and an interrupted one resumes wherever it is launched.

use std::path::Path;

use super::lock::LockError;
use super::{TrainError, TrainOptions, Trainer, config_changes};
use crate::checkpoint::{CHECKPOINT_DIR, CheckpointMeta};
use crate::scenario::Run;

/// What a run's directory says about it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum RunState {
    New,
    /// A checkpoint short of the budget: resumed.
    Interrupted {
        env_steps: u64,
    },
    Finished,
    /// A checkpoint trained with other settings than the scenario's now
    /// (each `field: old -> new`): neither finished nor trained on unless
    /// accepted.
    Changed {
        changes: Vec<String>,
    },
}

/// The run's state; with `accept_changed`, a checkpoint trained with other
/// settings counts as it stands.
pub fn run_state(run: &Run, accept_changed: bool) -> RunState {
    let meta = crate::checkpoint::read_meta(&run.dir.join(CHECKPOINT_DIR)).ok();
    run_state_of(run, meta.as_ref(), accept_changed)
}

/// [`run_state`] from the run's checkpoint meta, already read (`None`: no
/// readable checkpoint).
pub fn run_state_of(run: &Run, meta: Option<&CheckpointMeta>, accept_changed: bool) -> RunState {
    match meta {
        Some(meta) => {
            let changes = config_changes(run, meta);
            if !changes.is_empty() && !accept_changed {
                RunState::Changed { changes }
            } else if meta.env_steps >= meta.train.env_steps {
                RunState::Finished
            } else {
                RunState::Interrupted {
                    env_steps: meta.env_steps,
                }
            }
        }
        None => RunState::New,
    }
}

/// A run opened for training, or why it is not trained here.
pub enum Opened {
    Trainer(Box<Trainer>),
    /// Another process holds it, or it is finished: why, in a few words.
    Skipped(String),
}

/// Creates or resumes the run's trainer, as its directory says (a run
/// trained with other settings is taken as it stands: callers that refuse
/// those check [`run_state`] first).
pub fn open_run(run: &Run, scenario: &Path, name: &str, options: &TrainOptions) -> Result<Opened, TrainError> {
    let made = match run_state(run, true) {
        RunState::Finished => return Ok(Opened::Skipped("finished".to_string())),
        RunState::New => match Trainer::new(run, Some(scenario), name, options.clone()) {
            // Another process started it since we looked.
            Err(TrainError::Exists { .. }) => Trainer::resume(&run.dir, options.clone()),
            other => other,
        },
        _ => Trainer::resume(&run.dir, options.clone()),
    };
    match made {
        Ok(trainer) if trainer.is_finished() => Ok(Opened::Skipped("finished by another process".to_string())),
        Ok(trainer) => Ok(Opened::Trainer(Box::new(trainer))),
        Err(TrainError::Locked(LockError::Held { holder, .. })) => Ok(Opened::Skipped(format!("in use by {holder}"))),
        Err(e) => Err(e),
    }
}

/// `--resume RUN/checkpoint` means the run: not a `checkpoint/` inside the
/// checkpoint, nor a lock there.
pub(super) fn run_folder_of(path: &Path) -> &Path {
    match path.file_name() {
        Some(name)
            if name == CHECKPOINT_DIR
                && !path.join(CHECKPOINT_DIR).exists()
                && path.join(crate::checkpoint::META_FILE).exists() =>
        {
            path.parent().unwrap_or(path)
        }
        _ => path,
    }
}

/// The file that marks a folder as a run delaylab made (written when a
/// run starts); with a checkpoint or delaylab's metrics it is what lets a
/// run start in a folder that already exists.
pub const RUN_MARKER: &str = ".delaylab-run";

/// A new run starts only in a folder that is new, empty, or delaylab's
/// own: one that holds files delaylab did not write is refused, not
/// overwritten (a user's `metrics.csv` once was, and their
/// `checkpoint.tmp/` deleted). Marks the folder as a run.
pub(super) fn ensure_ours(dir: &Path) -> Result<(), TrainError> {
    let refused = |why: String| TrainError::NotOurs {
        dir: dir.to_path_buf(),
        why,
    };
    match std::fs::symlink_metadata(dir) {
        Err(_) => {}
        Ok(m) if !m.is_dir() => {
            return Err(refused(
                "is there and is not a folder; a run needs it for its files".into(),
            ));
        }
        Ok(_) => {
            let names: Vec<String> = std::fs::read_dir(dir)
                .map_err(|e| refused(format!("cannot be read: {e}")))?
                .flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n != super::lock::LOCK_FILE && n != super::FAILED_FILE)
                .collect();
            let ours = names.is_empty()
                || names.iter().any(|n| n == RUN_MARKER)
                || dir.join(super::metrics::CSV_FILE).is_file()
                    && metrics_are_ours(&dir.join(super::metrics::CSV_FILE));
            if !ours {
                let mut shown: Vec<&str> = names.iter().map(String::as_str).take(5).collect();
                shown.sort_unstable();
                return Err(refused(format!(
                    "holds files delaylab did not write ({}{}): a run starts only in a new or empty folder, or one of \
                     its own; move them, or set another out_dir",
                    shown.join(", "),
                    if names.len() > 5 { ", ..." } else { "" }
                )));
            }
        }
    }
    std::fs::create_dir_all(dir).map_err(|e| refused(format!("cannot be made: {e}")))?;
    let marker = dir.join(RUN_MARKER);
    if std::fs::symlink_metadata(&marker).is_err() {
        std::fs::write(
            &marker,
            "a delaylab run folder (delaylab writes and replaces what is in it)\n",
        )
        .map_err(|e| refused(format!("cannot be marked as a run: {e}")))?;
    }
    Ok(())
}

/// A metrics.csv delaylab wrote (before the marker existed): its header's
/// first column.
fn metrics_are_ours(path: &Path) -> bool {
    crate::input::starts_with(path, "env_steps,")
}
