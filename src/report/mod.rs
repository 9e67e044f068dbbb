//! `delaylab report`: gathers finished runs (their checkpoints' `meta.ron`)
//! into the paper's tables and figures: final returns by task x delay x
//! strategy (raw, and normalised so that the random policy is 0 and the
//! undelayed agent 1) with Welch's tests against Extended ([`tables`],
//! [`stats`]), learning curves, return against delay as grouped bars,
//! return against the masked fraction rho, and the Eval grids' returns by
//! evaluated delay ([`figure`], [`evals`]), drawn as SVG and PNG
//! ([`draw`], every style in [`style`]).

pub mod draw;
pub mod evals;
pub mod figure;
pub mod stats;
pub mod style;
pub mod tables;

pub use stats::mean_se;
pub use tables::{csv, markdown};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::checkpoint::{self, CheckpointMeta};
use crate::delay::{DelaySpec, Observability};
use crate::scenario::{delay_label, observability_label};
use crate::strategy::Strategy;

/// One finished (or stopped) run.
#[derive(Clone, Debug)]
pub struct RunRecord {
    pub dir: PathBuf,
    pub meta: CheckpointMeta,
}

impl RunRecord {
    pub fn final_return(&self) -> Option<f64> {
        self.meta.evaluations.last().map(|e| e.mean_return)
    }
}

/// Every checkpoint under `roots` (searched recursively, `*.old` and
/// `*.tmp` copies skipped).
pub fn find_runs(roots: &[PathBuf]) -> Vec<RunRecord> {
    find_runs_and_refusals(roots).0
}

/// [`find_runs`], with the checkpoints that could not be read (their
/// folder and why): a report says what it left out.
pub fn find_runs_and_refusals(roots: &[PathBuf]) -> (Vec<RunRecord>, Vec<(PathBuf, String)>) {
    let mut refused = Vec::new();
    // Anything named meta.ron (a FIFO, a link to a device) is a checkpoint
    // to read, or to refuse by name: not skipped without a word.
    let holds_checkpoint = |dir: &Path| dir.join(checkpoint::META_FILE).symlink_metadata().is_ok();
    let skipped = |dir: &Path| {
        dir.file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.ends_with(".old") || n.ends_with(".tmp"))
    };
    let mut out = Vec::new();
    // A folder holding a checkpoint is not searched further; each real
    // folder is visited once, whatever links lead to it.
    for dir in crate::input::walk_dirs(roots, |d| !holds_checkpoint(d) && !skipped(d)) {
        if skipped(&dir) || !holds_checkpoint(&dir) {
            continue;
        }
        match checkpoint::read_meta(&dir) {
            Ok(meta) => {
                let run_dir = dir.parent().map_or_else(|| dir.clone(), Path::to_path_buf);
                out.push(RunRecord { dir: run_dir, meta });
            }
            Err(e) => refused.push((dir.clone(), e.to_string())),
        }
    }
    out.sort_by(|a, b| a.dir.cmp(&b.dir));
    refused.sort();
    (out, refused)
}

/// Runs of one study (one scenario name) trained with other settings than
/// the study's first run of their kind, beyond the grid's axes: one line
/// each, `RUN: field: a -> b; ...`. A study edited while it ran once mixed
/// its grid so, and the report compared the runs without a word.
pub fn mixed_settings(runs: &[RunRecord]) -> Vec<String> {
    let mut first: BTreeMap<(String, bool), &RunRecord> = BTreeMap::new();
    let mut out = Vec::new();
    for r in runs {
        let key = (r.meta.name.clone(), r.meta.strategy.has_world_model());
        let Some(base) = first.get(&key) else {
            first.insert(key, r);
            continue;
        };
        let differences = crate::train::settings_differences(&base.meta, &r.meta);
        if !differences.is_empty() {
            out.push(format!(
                "{} (against {}): {}",
                r.dir.display(),
                base.dir.display(),
                differences.join("; ")
            ));
        }
    }
    out
}

/// A delay as the tables order it: by its largest value (so 2 comes
/// before 10), then by its label.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct DelayCell {
    largest: usize,
    pub label: String,
}

impl std::fmt::Display for DelayCell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.label)
    }
}

/// The delay cell of an evaluation delay.
pub fn delay_cell(delay: &DelaySpec) -> DelayCell {
    DelayCell {
        largest: delay.max_delay(),
        label: delay_label(delay),
    }
}

/// A cell of the results table: (task, delay, strategy, observability).
pub type Key = (String, DelayCell, Strategy, String);

pub fn key(r: &RunRecord) -> Key {
    (
        r.meta.task.clone(),
        delay_cell(&r.meta.eval_delay),
        r.meta.strategy,
        observability_label(&r.meta.observability),
    )
}

/// The results grouped by cell: each seed's final return, by seed.
pub fn group(runs: &[RunRecord]) -> BTreeMap<Key, Vec<(u64, f64)>> {
    let mut cells: BTreeMap<Key, Vec<(u64, f64)>> = BTreeMap::new();
    for r in runs {
        if let Some(ret) = r.final_return() {
            cells.entry(key(r)).or_default().push((r.meta.seed, ret));
        }
    }
    for seeds in cells.values_mut() {
        seeds.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    }
    cells
}

/// The normalisation of a task: the random policy's mean return and the
/// undelayed agent's (all runs of the task at delay 0 with full
/// observability).
pub fn undelayed_return(runs: &[RunRecord], task: &str) -> Option<f64> {
    let values: Vec<f64> = runs
        .iter()
        .filter(|r| {
            r.meta.task == task
                && r.meta.eval_delay == DelaySpec::Constant(0)
                && r.meta.observability == Observability::Full
        })
        .filter_map(RunRecord::final_return)
        .collect();
    (!values.is_empty()).then(|| mean_se(&values).0)
}

/// `n` and the noun, plural unless `n` is 1: "1 run", "3 runs".
/// A length of time as a reader takes it in: `111 s`, `24.5 min`, `3.2 h`
/// (111 s of training once read `0.0 hours`).
pub fn duration(seconds: f64) -> String {
    if !seconds.is_finite() || seconds < 0.0 {
        "unknown".into()
    } else if seconds < 120.0 {
        format!("{seconds:.0} s")
    } else if seconds < 2.0 * 3600.0 {
        format!("{:.1} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

pub fn counted(n: usize, noun: &str) -> String {
    if n == 1 {
        format!("1 {noun}")
    } else {
        format!("{n} {noun}s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_is_singular_and_every_other_count_plural() {
        assert_eq!(counted(1, "run"), "1 run");
        assert_eq!(counted(0, "run"), "0 runs");
        assert_eq!(counted(69, "unfinished run"), "69 unfinished runs");
    }

    #[test]
    fn runs_of_one_study_with_other_settings_are_named() {
        let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/pendulum/checkpoint");
        let meta = checkpoint::read_meta(&shipped).unwrap();
        let run = |dir: &str, meta: &crate::checkpoint::CheckpointMeta| RunRecord {
            dir: dir.into(),
            meta: meta.clone(),
        };
        let mut edited = meta.clone();
        edited.train.train_ratio = 16.0;
        edited.seed += 1;
        let mut other_study = edited.clone();
        other_study.name = "another".into();
        let runs = [run("a", &meta), run("b", &edited), run("c", &other_study)];
        let mixed = mixed_settings(&runs);
        assert_eq!(mixed.len(), 1, "{mixed:?}");
        assert!(mixed[0].starts_with("b (against a): train.train_ratio:"), "{mixed:?}");
        // Grid axes (here the seed) are not settings.
        let mut seed_only = meta.clone();
        seed_only.seed += 7;
        assert!(mixed_settings(&[run("a", &meta), run("d", &seed_only)]).is_empty());
    }

    #[test]
    fn durations_are_in_the_unit_a_reader_takes_in() {
        assert_eq!(duration(111.0), "111 s");
        assert_eq!(duration(1470.0), "24.5 min");
        assert_eq!(duration(3.0 * 3600.0), "3.0 h");
        assert_eq!(duration(f64::NAN), "unknown");
    }

    #[test]
    fn delays_are_ordered_by_their_size_not_their_text() {
        let cell = |d: &DelaySpec| DelayCell {
            largest: d.max_delay(),
            label: delay_label(d),
        };
        let mut cells = [
            cell(&DelaySpec::Constant(10)),
            cell(&DelaySpec::Constant(2)),
            cell(&DelaySpec::Uniform { min: 0, max: 5 }),
            cell(&DelaySpec::Constant(0)),
        ];
        cells.sort();
        let labels: Vec<String> = cells.iter().map(ToString::to_string).collect();
        assert_eq!(
            labels,
            [
                "0",
                "2",
                delay_label(&DelaySpec::Uniform { min: 0, max: 5 }).as_str(),
                "10"
            ]
        );
    }
}
