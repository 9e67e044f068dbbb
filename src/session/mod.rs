//! Sessions: the live rollout a person steers (load a checkpoint, change
//! the delay and the strategy while it runs, step), and background jobs
//! (training, evaluation) on worker threads that report their state. The
//! REPL and the TUI drive the same [`Workspace`] with the same commands
//! ([`crate::command`]); neither computes anything itself.
//!
//! The parts: `live.rs` (the live rollout and its snapshot), `jobs.rs`
//! (background sessions and their status), `workspace.rs` (the commands
//! carried out over both) and `describe.rs` (their text for the REPL).

pub mod catalog;
mod describe;
mod jobs;
mod live;
pub mod worker;
mod workspace;

pub use describe::{describe_meta, describe_snapshot, describe_trace};
use jobs::JobProgress;
pub use jobs::{BackgroundJob, JobState, JobStatus, JobView, Stopper};
pub use live::{IMAGINE_BEYOND, LIVE_MAX_DELAY, Live, Loaded, Snapshot, channel_names};
pub use workspace::{Reply, Workspace};

use crate::checkpoint;
pub use crate::checkpoint::checkpoint_dir;

/// Why a command could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Stack(#[from] crate::delay::StackError),
    #[error(transparent)]
    Delay(#[from] crate::delay::DelayError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    #[error(transparent)]
    Train(#[from] crate::train::TrainError),
    #[error(transparent)]
    Device(#[from] crate::model::device::DeviceError),
    #[error(transparent)]
    Learner(#[from] crate::learner::LearnerError),
}

fn usage(message: impl Into<String>) -> SessionError {
    SessionError::Usage(message.into())
}

fn no_checkpoint() -> SessionError {
    usage("no checkpoint loaded: `load DIR` first (e.g. a run directory under runs/)")
}
