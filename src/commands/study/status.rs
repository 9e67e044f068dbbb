//! `delaylab study FILE --status`: every run's state, read from the run
//! folders alone (the checkpoint's meta.ron, the lock, metrics.csv, the
//! failure file), so that it answers the same from any node that sees the
//! runs folder.

use std::io::Write;
use std::path::Path;

use delaylab::checkpoint::CHECKPOINT_DIR;
use delaylab::scenario::{Job, Run, Scenario};
use delaylab::train::lock;
use delaylab::train::metrics::CSV_FILE;
use serde::Serialize;

use crate::cli::ListFormat;

/// One run's state.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunStatus {
    pub index: usize,
    /// finished, running, interrupted, failed, changed or not started.
    pub state: &'static str,
    /// Agent steps trained: the checkpoint's, or while running the latest
    /// logged row's.
    pub steps: u64,
    /// The run's budget of agent steps.
    pub total: u64,
    /// Where and since when it runs, what changed, or the failure's last line.
    pub detail: String,
    pub dir: String,
}

/// The agent steps of the last row of `dir`'s metrics.csv.
fn logged_steps(dir: &Path) -> Option<u64> {
    let text = delaylab::input::read_regular(&dir.join(CSV_FILE), delaylab::train::metrics::MAX_METRICS_BYTES).ok()?;
    let last = text.lines().skip(1).filter(|l| !l.trim().is_empty()).last()?;
    last.split(',').next()?.parse::<f64>().ok().map(|s| s as u64)
}

/// The state of `run`, from its folder.
pub fn run_status(run: &Run) -> RunStatus {
    let total = match &run.job {
        Job::Train(job) => job.train.env_steps,
        _ => 0,
    };
    let meta = delaylab::checkpoint::read_meta(&run.dir.join(CHECKPOINT_DIR)).ok();
    let saved = meta.as_ref().map_or(0, |m| m.env_steps);
    let failure = delaylab::input::read_regular(&run.dir.join(delaylab::train::FAILED_FILE), 1 << 20).ok();
    let (state, steps, detail) = if let Some((who, age)) = lock::holder(&run.dir) {
        let steps = logged_steps(&run.dir).unwrap_or(saved).max(saved);
        ("running", steps, format!("{who}, for {} min", age.as_secs() / 60))
    } else if let Some(text) = failure {
        let last = text.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("").trim();
        ("failed", saved, last.chars().take(300).collect())
    } else if let Some(meta) = &meta {
        let changes = delaylab::train::config_changes(run, meta);
        if !changes.is_empty() {
            ("changed", saved, changes.join("; "))
        } else if meta.env_steps >= meta.train.env_steps {
            ("finished", saved, String::new())
        } else {
            ("interrupted", saved, String::new())
        }
    } else {
        ("not started", 0, String::new())
    };
    RunStatus {
        index: run.index,
        state,
        steps,
        total,
        detail,
        dir: run.dir.display().to_string(),
    }
}

/// Prints every run's state as a table or JSON lines, with a count per
/// state.
pub fn print(scenario: &Scenario, format: ListFormat, out: &mut impl Write) -> anyhow::Result<()> {
    let statuses: Vec<RunStatus> = scenario.runs.iter().map(run_status).collect();
    match format {
        ListFormat::Json => {
            for status in &statuses {
                writeln!(out, "{}", serde_json::to_string(status)?)?;
            }
        }
        ListFormat::Table => {
            writeln!(out, "{:>5}  {:<12} {:>21}  detail", "run", "state", "steps")?;
            for s in &statuses {
                let steps = format!("{}/{}", s.steps, s.total);
                writeln!(out, "{:>5}  {:<12} {:>21}  {}", s.index, s.state, steps, s.detail)?;
            }
            let mut counts: Vec<(&str, usize)> = Vec::new();
            for s in &statuses {
                match counts.iter_mut().find(|(state, _)| *state == s.state) {
                    Some((_, n)) => *n += 1,
                    None => counts.push((s.state, 1)),
                }
            }
            let summary: Vec<String> = counts.iter().map(|(state, n)| format!("{n} {state}")).collect();
            writeln!(
                out,
                "{}: {} runs: {}",
                scenario.name,
                statuses.len(),
                summary.join(", ")
            )?;
        }
    }
    Ok(())
}
