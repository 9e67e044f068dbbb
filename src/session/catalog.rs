//! What an interface offers to open: checkpoints (under checkpoints/ and
//! run directories) and scenario files, found on disk and read, by the
//! worker (`Worker::scan`), never by the interface's drawing thread.

use std::path::{Path, PathBuf};

use crate::checkpoint::checkpoint_dir;
use crate::checkpoint::{self, CheckpointMeta};
use crate::scenario::ScenarioKind;

/// A checkpoint found on disk, with its meta (or why it cannot be read).
#[derive(Clone, Debug)]
pub struct CheckpointEntry {
    /// The directory to `load`.
    pub dir: PathBuf,
    /// Its path from the folder searched, that folder's name first
    /// (`checkpoints/cartpole-balance`), for showing.
    pub label: String,
    pub meta: Result<CheckpointMeta, String>,
}

/// How deep below each root the search goes.
const DEPTH: usize = 4;

/// The checkpoints below `roots`, sorted by path. A directory holding a
/// checkpoint is not searched further.
pub fn find_checkpoints(roots: &[PathBuf]) -> Vec<CheckpointEntry> {
    let mut out = Vec::new();
    for root in roots {
        let base = root.parent().unwrap_or(root);
        visit(root, base, DEPTH, &mut out);
    }
    out.sort_by(|a, b| a.dir.cmp(&b.dir));
    out.dedup_by(|a, b| a.dir == b.dir);
    out
}

fn visit(dir: &Path, base: &Path, depth: usize, out: &mut Vec<CheckpointEntry>) {
    let inner = checkpoint_dir(dir);
    if checkpoint::resolve(&inner).is_ok() {
        out.push(CheckpointEntry {
            dir: dir.to_path_buf(),
            label: dir.strip_prefix(base).unwrap_or(dir).display().to_string(),
            meta: checkpoint::read_meta(&inner).map_err(|e| e.to_string()),
        });
        return;
    }
    if depth == 0 {
        return;
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let mut children: Vec<PathBuf> = entries.flatten().map(|e| e.path()).filter(|p| p.is_dir()).collect();
    children.sort();
    for child in children {
        visit(&child, base, depth - 1, out);
    }
}

/// A scenario file found on disk, with its kind and number of runs (or why
/// it does not parse), and for training scenarios what its run folders say.
#[derive(Clone, Debug)]
pub struct ScenarioEntry {
    pub path: PathBuf,
    pub summary: Result<(ScenarioKind, usize), String>,
    /// `None` for an evaluation scenario or one that does not load.
    pub runs: Option<RunsSummary>,
}

/// What the run folders of a training scenario say: how far each is, the
/// work left, and what it would take at the speed its runs trained at.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunsSummary {
    pub total: usize,
    pub finished: usize,
    /// Runs with a checkpoint short of their budget (resumed when started).
    pub interrupted: usize,
    /// Runs whose checkpoint was trained with other settings (left alone).
    pub changed: usize,
    /// The budget of the runs, in environment steps (the smallest and the
    /// largest, for a grid whose runs differ).
    pub steps_each: (u64, u64),
    /// Environment steps still to train over the runs that would train.
    pub remaining_steps: u64,
    /// Seconds per environment step its runs' checkpoints took (the
    /// median), if any has trained.
    pub seconds_per_step: Option<f64>,
    /// Finished runs: index, folder name, last evaluation return.
    pub results: Vec<(usize, String, Option<f64>)>,
}

impl RunsSummary {
    /// What training the rest would take, at its runs' own speed.
    pub fn estimate_seconds(&self) -> Option<f64> {
        self.seconds_per_step.map(|s| s * self.remaining_steps as f64)
    }

    pub fn all_finished(&self) -> bool {
        self.total > 0 && self.finished == self.total
    }
}

/// Reads the run folders of `scenario`'s training runs.
pub fn summarise_runs(scenario: &crate::scenario::Scenario) -> Option<RunsSummary> {
    use crate::train::{RunState, run_state_of};
    if scenario.kind == ScenarioKind::Eval {
        return None;
    }
    let mut out = RunsSummary {
        total: scenario.runs.len(),
        steps_each: (u64::MAX, 0),
        ..RunsSummary::default()
    };
    let mut rates = Vec::new();
    for run in &scenario.runs {
        let crate::scenario::Job::Train(job) = &run.job else {
            continue;
        };
        let budget = job.train.env_steps;
        out.steps_each = (out.steps_each.0.min(budget), out.steps_each.1.max(budget));
        let meta = crate::checkpoint::read_meta(&run.dir.join(crate::checkpoint::CHECKPOINT_DIR)).ok();
        if let Some(m) = &meta
            && m.env_steps > 0
            && m.wall_seconds.is_finite()
            && m.wall_seconds > 0.0
        {
            rates.push(m.wall_seconds / m.env_steps as f64);
        }
        // The meta read once, for the speed and for the state.
        match run_state_of(run, meta.as_ref(), false) {
            RunState::New => out.remaining_steps += budget,
            RunState::Interrupted { env_steps } => {
                out.interrupted += 1;
                out.remaining_steps += budget.saturating_sub(env_steps);
            }
            RunState::Changed { .. } => out.changed += 1,
            RunState::Finished => {
                out.finished += 1;
                let name = run
                    .dir
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
                let last = meta.and_then(|m| m.evaluations.last().map(|e| e.mean_return));
                out.results.push((run.index, name, last));
            }
        }
    }
    if out.steps_each.0 == u64::MAX {
        out.steps_each = (0, 0);
    }
    rates.sort_by(f64::total_cmp);
    out.seconds_per_step = rates.get(rates.len() / 2).copied();
    Some(out)
}

/// Everything found under some places.
#[derive(Clone, Debug, Default)]
pub struct Catalog {
    pub checkpoints: Vec<CheckpointEntry>,
    pub scenarios: Vec<ScenarioEntry>,
}

/// The checkpoints below `checkpoint_roots` and the scenarios in
/// `scenario_dir`, each read.
pub fn scan(checkpoint_roots: &[PathBuf], scenario_dir: &Path) -> Catalog {
    Catalog {
        checkpoints: find_checkpoints(checkpoint_roots),
        scenarios: find_scenarios(scenario_dir)
            .into_iter()
            .map(|path| {
                let loaded = crate::scenario::load(&path);
                let runs = loaded.as_ref().ok().and_then(summarise_runs);
                let summary = loaded.map(|s| (s.kind, s.runs.len())).map_err(|e| e.to_string());
                ScenarioEntry { path, summary, runs }
            })
            .collect(),
    }
}

/// The scenario files (`*.ron`) in `dir`, sorted.
pub fn find_scenarios(dir: &Path) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "ron"))
        .collect();
    out.sort();
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
    }

    #[test]
    fn the_shipped_checkpoints_and_scenarios_are_found() {
        let found = find_checkpoints(&[repo().join("checkpoints")]);
        let cartpole = found
            .iter()
            .find(|c| c.dir.ends_with("cartpole-balance"))
            .expect("the shipped cartpole checkpoint");
        assert_eq!(cartpole.meta.as_ref().unwrap().task, "dmc/cartpole-balance");
        assert_eq!(cartpole.label, "checkpoints/cartpole-balance");
        let scenarios = find_scenarios(&repo().join("scenarios"));
        assert!(scenarios.iter().any(|p| p.ends_with("quickstart.ron")));
        assert!(find_checkpoints(&[repo().join("no-such-dir")]).is_empty());
    }
}
