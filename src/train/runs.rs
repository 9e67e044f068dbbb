//! What a run's folder says about it (new, interrupted, finished, trained
//! with other settings), and opening it to train on: created, resumed, or
//! skipped with the reason. `delaylab study` and the TUI's and REPL's
//! training sessions go through it alike, so a finished run is never
//! started again and an interrupted one resumes wherever it is launched.

use std::path::Path;

use super::lock::LockError;
use super::{TrainError, TrainOptions, Trainer, config_changes};
use crate::checkpoint::CHECKPOINT_DIR;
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
    let dir = run.dir.join(CHECKPOINT_DIR);
    match crate::checkpoint::read_meta(&dir) {
        Ok(meta) => {
            let changes = config_changes(run, &meta);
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
        Err(_) => RunState::New,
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
