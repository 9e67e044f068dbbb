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
/// it does not parse).
#[derive(Clone, Debug)]
pub struct ScenarioEntry {
    pub path: PathBuf,
    pub summary: Result<(ScenarioKind, usize), String>,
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
                let summary = crate::scenario::load(&path)
                    .map(|s| (s.kind, s.runs.len()))
                    .map_err(|e| e.to_string());
                ScenarioEntry { path, summary }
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
