//! The seam every kind of agent plugs into. Training, evaluation, studies,
//! checkpoints, the TUI and the REPL reach an agent only through these
//! traits:
//!
//! - [`LearnerKind`]: a kind of agent, registered by name in [`KINDS`]; it
//!   makes a fresh [`Learner`] for a run, resumes one from a checkpoint, and
//!   loads a checkpoint's networks for acting ([`Trained`]).
//! - [`Learner`]: an agent being trained: it stores the experience of its
//!   environments, updates itself, acts for its environments and for
//!   evaluation, and writes its part of a checkpoint.
//! - [`Trained`]: a checkpoint's networks, acting with any strategy they
//!   allow ([`crate::acting::Act`]), and, where the kind has a world model,
//!   the latent probe of the TUI.
//!
//! A checkpoint's `meta.ron` names its kind (`learner`; checkpoints from
//! before the field are DreamerV3's). To add a kind: implement the three
//! traits in a file of this folder and add it to [`KINDS`].

pub mod dcac;
pub mod dreamer;
pub mod memory;
pub mod model_free;
pub mod sac;

use std::path::{Path, PathBuf};

use burn::tensor::Device;

use crate::acting::{Act, PolicyInput};
use crate::agent::NonFinite;
use crate::agent::probe::LatentProbe;
use crate::checkpoint::{CheckpointError, CheckpointMeta};
use crate::delay::{AgentEnv, DelayedStep};
use crate::replay::ReplayError;
use crate::strategy::Strategy;

/// Every kind of agent delaylab has, by name.
pub const KINDS: &[&dyn LearnerKind] = &[&dreamer::Dreamer, &sac::Sac, &dcac::Dcac];

/// The kind a checkpoint without a `learner` field was written by.
pub const DEFAULT_KIND: &str = "dreamer";

/// Named values an update measured, in a fixed order per kind.
pub type Metrics = Vec<(&'static str, f32)>;

/// The value named `name` among `metrics`.
pub fn metric(metrics: &Metrics, name: &str) -> Option<f32> {
    metrics.iter().find(|(n, _)| *n == name).map(|&(_, v)| v)
}

/// Why a learner could not be made, resumed or loaded.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Replay(#[from] ReplayError),
    #[error("unknown learner `{name}`{}; the learners: {}", suggestion(name), names().join(", "))]
    Unknown { name: String },
    #[error(
        "{}: the run has trained {steps} of its {total} agent steps: slimming it would drop the replay and the \
         optimisers' state that resuming it needs (finish it first)",
        path.display()
    )]
    Unfinished { path: PathBuf, steps: u64, total: u64 },
    #[error("the checkpoint names the learner `{learner}`, but its strategy {strategy} is learnt by `{wanted}`")]
    Mismatch {
        learner: String,
        strategy: &'static str,
        wanted: &'static str,
    },
}

/// "; did you mean `x`?" for a misspelt kind's name, or nothing.
fn suggestion(name: &str) -> String {
    match crate::scenario::closest(name, names()).first() {
        Some(close) => format!("; did you mean `{close}`?"),
        None => String::new(),
    }
}

/// The names of the registered kinds.
pub fn names() -> Vec<&'static str> {
    KINDS.iter().map(|k| k.name()).collect()
}

/// The kind registered as `name`.
pub fn kind(name: &str) -> Result<&'static dyn LearnerKind, LearnerError> {
    KINDS
        .iter()
        .copied()
        .find(|k| k.name() == name)
        .ok_or_else(|| LearnerError::Unknown { name: name.to_string() })
}

/// The kind that wrote the checkpoint `meta` describes (which must be the
/// kind of its strategy).
pub fn kind_of(meta: &CheckpointMeta) -> Result<&'static dyn LearnerKind, LearnerError> {
    let found = kind(&meta.learner)?;
    if meta.strategy.learner() != found.name() {
        return Err(LearnerError::Mismatch {
            learner: meta.learner.clone(),
            strategy: meta.strategy.title(),
            wanted: meta.strategy.learner(),
        });
    }
    Ok(found)
}

/// A kind of agent.
pub trait LearnerKind: Sync {
    /// The name in checkpoints (and, later, scenario files).
    fn name(&self) -> &'static str;

    /// A fresh learner for the run `meta` describes (nothing trained yet),
    /// on `device` (a training device). Seed burn's generator first.
    fn create(&self, meta: &CheckpointMeta, device: &Device) -> Result<Box<dyn Learner>, LearnerError>;

    /// The learner saved in the checkpoint at `dir` (whose meta is `meta`),
    /// and whether its experience came back with it (a checkpoint may
    /// leave out the replay).
    fn resume(&self, dir: &Path, meta: &CheckpointMeta, device: &Device) -> Result<Resumed, LearnerError>;

    /// The checkpoint's networks at `dir` for acting, on `device`.
    fn load(&self, dir: &Path, meta: &CheckpointMeta, device: &Device) -> Result<Box<dyn Trained>, LearnerError>;

    /// The files of its checkpoints that [`LearnerKind::load`] reads (the
    /// networks; not the optimisers or the replay).
    fn acting_files(&self) -> &'static [&'static str];

    /// The least memory training the run `meta` describes needs: its
    /// replay, exactly, and a lower bound for an update
    /// ([`crate::learner::memory`]).
    fn memory(&self, meta: &CheckpointMeta) -> crate::learner::memory::MemoryEstimate;
}

/// The learner of the checkpoint at `dir` (whose meta is `meta`), its
/// files checked against their checksums first.
pub fn resume(dir: &Path, meta: &CheckpointMeta, device: &Device) -> Result<Resumed, LearnerError> {
    let kind = kind_of(meta)?;
    let found = crate::checkpoint::resolve(dir)?;
    require_networks(&found, kind, "trained further")?;
    crate::checkpoint::verify(&found, meta, None)?;
    kind.resume(dir, meta, device)
}

/// The kind's networks are in the checkpoint at `found`; else what a
/// slimmed checkpoint cannot be (`what`: "loaded or evaluated", ...).
fn require_networks(found: &Path, kind: &dyn LearnerKind, what: &str) -> Result<(), LearnerError> {
    match kind.acting_files().iter().find(|name| !found.join(name).is_file()) {
        Some(missing) => Err(CheckpointError::Corrupt {
            path: found.to_path_buf(),
            message: format!(
                "{missing} is not here: the checkpoint holds no networks (a run slimmed with \
                 `delaylab study --slim --drop-weights` keeps only meta.ron), so it can be reported, not {what}"
            ),
        }
        .into()),
        None => Ok(()),
    }
}

/// The networks of the checkpoint at `dir` for acting, the files they
/// are read from checked against their checksums first.
pub fn load(dir: &Path, meta: &CheckpointMeta, device: &Device) -> Result<Box<dyn Trained>, LearnerError> {
    let kind = kind_of(meta)?;
    let found = crate::checkpoint::resolve(dir)?;
    require_networks(&found, kind, "loaded or evaluated")?;
    crate::checkpoint::verify(&found, meta, Some(kind.acting_files()))?;
    kind.load(dir, meta, device)
}

/// Makes the checkpoint at `dir` of a finished run small enough to keep
/// in version control or share: `meta.ron` (the settings and every
/// evaluation) and, with `keep_weights`, the networks stay; the replay and
/// the optimisers' state, which only further training reads, go. Refuses an
/// unfinished run.
pub fn slim(dir: &Path, keep_weights: bool) -> Result<crate::checkpoint::Slimmed, LearnerError> {
    let meta = crate::checkpoint::read_meta(dir)?;
    if meta.env_steps < meta.train.env_steps {
        return Err(LearnerError::Unfinished {
            path: dir.to_path_buf(),
            steps: meta.env_steps,
            total: meta.train.env_steps,
        });
    }
    let keep: &[&str] = if keep_weights {
        kind_of(&meta)?.acting_files()
    } else {
        &[]
    };
    Ok(crate::checkpoint::keep_only(dir, keep)?)
}

/// A learner back from a checkpoint.
pub struct Resumed {
    pub learner: Box<dyn Learner>,
    /// Its experience was saved and restored; otherwise it starts empty.
    pub experience: bool,
}

/// An agent being trained.
pub trait Learner: Send {
    /// Takes the experience of the step environment `stream` has just
    /// taken: `seen` is what it showed the agent before the step and
    /// `step` what the step delivered; the environment holds the rest (the
    /// undelayed transitions it has completed, `AgentEnv::drain_transitions`,
    /// which the learner must drain, and what it shows now).
    fn store(
        &mut self,
        env: &mut AgentEnv,
        stream: usize,
        seen: &PolicyInput,
        step: &DelayedStep,
    ) -> Result<(), ReplayError>;

    /// Replayed steps in one update (the train ratio counts these).
    fn replayed_per_update(&self) -> usize;

    /// It holds enough experience for an update.
    fn can_update(&self) -> bool;

    /// One update; nothing changes when it fails.
    fn update(&mut self) -> Result<Metrics, NonFinite>;

    /// The names of what [`Learner::update`] measures, in its order.
    fn metric_names(&self) -> Vec<&'static str>;

    /// Updates applied so far.
    fn updates(&self) -> u64;

    /// Steps of experience held.
    fn experience(&self) -> usize;

    /// The policy of the training environments (acting with the run's
    /// strategy and the newest networks).
    fn acting(&mut self) -> &mut dyn Act;

    /// A policy of the newest networks for `envs` evaluation episodes.
    fn evaluation_policy(&self, envs: usize) -> Box<dyn Act>;

    /// Writes what the kind keeps in a checkpoint into the folder `dir`
    /// (being written; `meta.ron` is not its business), the experience
    /// too when `with_experience`; returns whether it wrote it.
    fn write_checkpoint(&self, dir: &Path, with_experience: bool) -> Result<bool, CheckpointError>;

    /// Records its progress in the checkpoint's meta before a save.
    fn record(&self, meta: &mut CheckpointMeta);
}

/// A checkpoint's networks, loaded for acting.
pub trait Trained: Send {
    /// A policy for `envs` environments acting with `strategy` (which
    /// `Strategy::can_act_as` allows for the checkpoint).
    fn policy(&self, strategy: Strategy, envs: usize) -> Box<dyn Act>;

    /// The TUI's look inside the world model, for kinds that have one.
    fn probe(&self, strategy: Strategy) -> Option<LatentProbe>;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kinds_are_found_by_name_and_unknown_ones_listed() {
        assert_eq!(kind(DEFAULT_KIND).unwrap().name(), "dreamer");
        let err = kind("sack").err().unwrap().to_string();
        assert_eq!(
            err,
            "unknown learner `sack`; did you mean `sac`?; the learners: dreamer, sac, dcac"
        );
        let err = kind("td3").err().unwrap().to_string();
        assert_eq!(err, "unknown learner `td3`; the learners: dreamer, sac, dcac");
        let mut seen = names();
        seen.dedup();
        assert_eq!(seen.len(), KINDS.len(), "each name once");
    }

    /// The shipped pendulum agent's meta, saved at `dir` after `steps` of
    /// its budget, with a model, an optimiser and a replay file.
    fn saved_at(dir: &Path, steps: u64) -> CheckpointMeta {
        let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/pendulum/checkpoint");
        let mut meta = crate::checkpoint::read_meta(&shipped).unwrap();
        meta.env_steps = steps;
        crate::checkpoint::save(dir, &meta, |tmp| {
            for name in ["model.bpk", "optim-actor.bpk", "replay.bin"] {
                std::fs::write(tmp.join(name), name.as_bytes()).unwrap();
            }
            Ok(true)
        })
        .unwrap();
        meta
    }

    #[test]
    fn slimming_keeps_the_networks_of_a_finished_run_and_refuses_an_unfinished_one() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("checkpoint");
        let meta = saved_at(&dir, 10);
        let err = slim(&dir, true).unwrap_err().to_string();
        assert!(
            err.contains(&format!(
                "the run has trained 10 of its {} agent steps",
                meta.train.env_steps
            )) && err.contains("finish it first"),
            "{err}"
        );
        assert!(dir.join("replay.bin").is_file(), "nothing was removed");
        saved_at(&dir, meta.train.env_steps);
        let done = slim(&dir, true).unwrap();
        assert_eq!(done.kept, vec!["model.bpk".to_string()]);
        assert_eq!(
            done.removed,
            vec!["optim-actor.bpk".to_string(), "replay.bin".to_string()]
        );
        let done = slim(&dir, false).unwrap();
        assert_eq!((done.kept.len(), done.removed), (0, vec!["model.bpk".to_string()]));
        assert_eq!(
            crate::checkpoint::read_meta(&dir).unwrap().env_steps,
            meta.train.env_steps
        );
    }
}
