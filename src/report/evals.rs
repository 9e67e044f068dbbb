//! Evaluations of trained agents at other delays (`delaylab eval` on an
//! Eval scenario writes `eval.json` beside its runs): the report gathers
//! every `eval.json` under its folders into a table per task, a row per
//! strategy and training delay, a column per evaluated delay and
//! observability, each cell the mean +- standard error over the evaluated
//! checkpoints (the seeds) of their mean returns, with Welch's test of
//! Extended against the other strategies trained at the same delay.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::stats::{mean_se, welch};
use super::tables::p_text;
use crate::eval::EvalResult;
use crate::strategy::Strategy;

/// The file an evaluation grid writes.
pub const EVAL_FILE: &str = "eval.json";

/// Why an evaluation file could not be read.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct EvalFileError {
    pub path: PathBuf,
    pub message: String,
}

/// Every evaluation in the `eval.json` files under `roots` (searched
/// recursively, in path order).
pub fn find_evaluations(roots: &[PathBuf]) -> Result<Vec<EvalResult>, EvalFileError> {
    let mut files = Vec::new();
    let mut stack: Vec<PathBuf> = roots.to_vec();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else if path.file_name().is_some_and(|n| n == EVAL_FILE) {
                files.push(path);
            }
        }
    }
    files.sort();
    files.dedup();
    let mut out = Vec::new();
    for path in files {
        out.extend(read(&path)?);
    }
    Ok(out)
}

fn read(path: &Path) -> Result<Vec<EvalResult>, EvalFileError> {
    let fail = |message: String| EvalFileError {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
    serde_json::from_str(&text).map_err(|e| fail(format!("not an evaluation list: {e}")))
}

type Row = (usize, Strategy, String);
/// An evaluated delay and observability.
pub(crate) type Column = (String, String);

/// The Markdown section of the evaluations (empty without any).
pub fn markdown(results: &[EvalResult]) -> String {
    let mut by_task: BTreeMap<&str, BTreeMap<Row, BTreeMap<Column, Vec<f64>>>> = BTreeMap::new();
    for r in results {
        let order = Strategy::ALL
            .iter()
            .position(|&s| s == r.strategy)
            .unwrap_or(usize::MAX);
        by_task
            .entry(&r.task)
            .or_default()
            .entry((order, r.strategy, r.trained_delay.clone()))
            .or_default()
            .entry((r.delay.clone(), r.observability.clone()))
            .or_default()
            .push(r.mean_return);
    }
    let mut out = String::new();
    if by_task.is_empty() {
        return out;
    }
    out.push_str(
        "\n## Evaluations at other delays\n\nEach cell: the mean +- standard error over the evaluated checkpoints (seeds) of their \
         mean evaluation return, with the checkpoints in brackets.\n",
    );
    for (task, rows) in by_task {
        let mut columns: Vec<Column> = rows.values().flat_map(|c| c.keys().cloned()).collect();
        columns.sort_by_key(column_key);
        columns.dedup();
        let titles: Vec<String> = columns.iter().map(column_title).collect();
        let _ = writeln!(out, "\n### {task}\n");
        let _ = writeln!(out, "| strategy | trained at | {} |", titles.join(" | "));
        let _ = writeln!(out, "|---|---|{}", "---|".repeat(columns.len()));
        for ((_, strategy, trained), cells) in &rows {
            let values: Vec<String> = columns
                .iter()
                .map(|c| {
                    cells.get(c).map_or("-".into(), |v| {
                        let (m, se) = mean_se(v);
                        format!("{m:.1} +- {se:.1} ({})", v.len())
                    })
                })
                .collect();
            let _ = writeln!(out, "| {} | {trained} | {} |", strategy.title(), values.join(" | "));
        }
        let reference = Strategy::ALL[0];
        let tests: Vec<String> = rows
            .iter()
            .filter(|((_, s, _), _)| *s != reference)
            .filter_map(|((_, strategy, trained), cells)| {
                let base = rows.iter().find(|((_, s, t), _)| *s == reference && t == trained)?.1;
                let values: Vec<String> = columns
                    .iter()
                    .map(|c| match (base.get(c), cells.get(c)) {
                        (Some(a), Some(b)) => {
                            welch(a, b).map_or("-".into(), |w| format!("{:+.1}, {}", w.difference, p_text(w.p)))
                        }
                        _ => "-".into(),
                    })
                    .collect();
                Some(format!("| {} | {trained} | {} |", strategy.title(), values.join(" | ")))
            })
            .collect();
        if !tests.is_empty() {
            let _ = writeln!(
                out,
                "\n{} against each other strategy trained at the same delay: the difference of the means and \
                 Welch's two-sided t-test over checkpoints:\n",
                reference.title()
            );
            let _ = writeln!(out, "| against | trained at | {} |", titles.join(" | "));
            let _ = writeln!(out, "|---|---|{}", "---|".repeat(columns.len()));
            for line in tests {
                let _ = writeln!(out, "{line}");
            }
        }
    }
    out
}

/// Columns by delay as the tables order them (a number first, by size),
/// then by observability.
pub(crate) fn column_key((delay, obs): &Column) -> (usize, String, String) {
    (delay_size(delay), delay.clone(), obs.clone())
}

/// A delay's label's largest number ("5", "uniform 0..=10": 10), by which
/// delays are ordered; a label without one goes last.
pub(crate) fn delay_size(delay: &str) -> usize {
    delay
        .rsplit(|c: char| !c.is_ascii_digit())
        .find(|part| !part.is_empty())
        .and_then(|n| n.parse().ok())
        .unwrap_or(usize::MAX)
}

fn column_title((delay, obs): &Column) -> String {
    if obs == "full" {
        format!("at d = {delay}")
    } else {
        format!("at d = {delay}, {obs}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::acting::ActMode;

    fn result(strategy: Strategy, trained: &str, delay: &str, mean: f64, checkpoint: &str) -> EvalResult {
        EvalResult {
            checkpoint: PathBuf::from(checkpoint),
            task: "dmc/cartpole-balance".into(),
            strategy,
            trained_strategy: strategy,
            trained_delay: trained.into(),
            delay: delay.into(),
            observability: "full".into(),
            mode: ActMode::Mean,
            seed: 0,
            env_steps: 8000,
            returns: vec![mean],
            mean_return: mean,
            std_return: 0.0,
            outside_training: false,
        }
    }

    #[test]
    fn evaluations_are_drawn_as_bars_per_training_delay_grouped_by_the_evaluated_delay() {
        use crate::report::figure::{Body, eval_bars};
        let results = vec![
            result(Strategy::Extended, "uniform 0..=10", "10", 500.0, "a"),
            result(Strategy::Extended, "uniform 0..=10", "10", 600.0, "b"),
            result(Strategy::Extended, "uniform 0..=10", "2", 800.0, "a"),
            result(Strategy::Latent, "uniform 0..=10", "10", 300.0, "c"),
            result(Strategy::Extended, "5", "uniform 0..=10", 400.0, "e"),
        ];
        let figures = eval_bars(&results, "dmc/cartpole-balance", "cartpole");
        let names: Vec<&str> = figures.iter().map(|f| f.name.as_str()).collect();
        // By training delay, by size: 5 before uniform 0..=10.
        assert_eq!(
            names,
            ["evals-cartpole-trained-5", "evals-cartpole-trained-uniform-0-10"]
        );
        let Body::Bars(bars) = &figures[1].body else {
            panic!("bars expected");
        };
        assert_eq!(bars.categories, ["2", "10"]);
        assert_eq!(
            bars.bars[0],
            (Strategy::Extended, vec![Some((800.0, 0.0)), Some((550.0, 50.0))])
        );
        assert_eq!(bars.bars[1], (Strategy::Latent, vec![None, Some((300.0, 0.0))]));
        assert!(eval_bars(&results, "dmc/other", "other").is_empty());
    }

    #[test]
    fn evaluations_are_tabled_by_strategy_and_training_delay_against_the_evaluated_delay() {
        let results = vec![
            result(Strategy::Extended, "uniform 0..=10", "10", 500.0, "a"),
            result(Strategy::Extended, "uniform 0..=10", "10", 600.0, "b"),
            result(Strategy::Extended, "uniform 0..=10", "2", 800.0, "a"),
            result(Strategy::Latent, "uniform 0..=10", "10", 300.0, "c"),
            result(Strategy::Latent, "uniform 0..=10", "10", 320.0, "d"),
        ];
        let text = markdown(&results);
        // Columns ordered by delay: 2 before 10.
        assert!(
            text.contains("| strategy | trained at | at d = 2 | at d = 10 |"),
            "{text}"
        );
        assert!(
            text.contains("| Extended | uniform 0..=10 | 800.0 +- 0.0 (1) | 550.0 +- 50.0 (2) |"),
            "{text}"
        );
        assert!(
            text.contains("| Latent | uniform 0..=10 | - | 310.0 +- 10.0 (2) |"),
            "{text}"
        );
        let w = welch(&[500.0, 600.0], &[300.0, 320.0]).unwrap();
        assert!(
            text.contains(&format!("| Latent | uniform 0..=10 | - | +240.0, p = {:.3} |", w.p)),
            "{text}"
        );
        assert_eq!(markdown(&[]), "");
    }

    #[test]
    fn eval_files_are_found_under_the_folders_and_a_broken_one_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("runs/grid");
        std::fs::create_dir_all(&dir).unwrap();
        let results = vec![result(Strategy::Latent, "5", "uniform 0..=10", 400.0, "x")];
        std::fs::write(dir.join(EVAL_FILE), serde_json::to_string(&results).unwrap()).unwrap();
        assert_eq!(find_evaluations(&[tmp.path().to_path_buf()]).unwrap(), results);
        std::fs::write(dir.join(EVAL_FILE), "[1, 2").unwrap();
        let err = find_evaluations(&[tmp.path().to_path_buf()]).unwrap_err().to_string();
        assert!(
            err.contains("eval.json") && err.contains("not an evaluation list"),
            "{err}"
        );
    }
}
