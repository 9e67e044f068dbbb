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
use crate::delay::modern_label;
use crate::eval::EvalResult;
use crate::strategy::Strategy;

/// The file an evaluation writes ([`crate::eval::RESULTS_FILE`]).
pub const EVAL_FILE: &str = crate::eval::RESULTS_FILE;

/// Why an evaluation file could not be read.
pub type EvalFileError = crate::eval::ResultsFileError;

/// Every evaluation in the `eval.json` files under `roots` (searched
/// recursively, in path order).
pub fn find_evaluations(roots: &[PathBuf]) -> Result<Vec<EvalResult>, EvalFileError> {
    // Each real folder once, whatever links lead to it.
    let mut files: Vec<PathBuf> = crate::input::walk_dirs(roots, |_| true)
        .into_iter()
        .map(|dir| dir.join(EVAL_FILE))
        .filter(|path| path.is_file())
        .collect();
    files.sort();
    files.dedup();
    let mut out = Vec::new();
    for path in files {
        out.extend(read(&path)?);
    }
    Ok(out)
}

fn read(path: &Path) -> Result<Vec<EvalResult>, EvalFileError> {
    crate::eval::read_results(path)
}

/// A row of the evaluations' tables: a strategy trained at a delay, and
/// how its checkpoints were evaluated (action mode, episodes), since
/// evaluations are averaged only with their like.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) struct Row {
    pub order: usize,
    pub strategy: Strategy,
    pub trained: String,
    /// `mean` or `sample`.
    pub mode: String,
    pub episodes: usize,
}

impl Row {
    /// How the row's checkpoints were evaluated: `mean actions, 10 episodes`.
    pub fn evaluated(&self) -> String {
        format!("{} actions, {} episodes", self.mode, self.episodes)
    }
}

/// An evaluated delay and observability.
pub(crate) type Column = (String, String);

/// What a cell averages: each checkpoint's mean return (its evaluations
/// with distinct seeds pooled), and the episodes each played in all.
#[derive(Clone, Debug, Default, PartialEq)]
pub(crate) struct Cell {
    pub per_checkpoint: Vec<f64>,
    pub episodes: Vec<usize>,
}

impl Cell {
    /// The mean and standard error over checkpoints (0 for one).
    pub fn mean_se(&self) -> (f64, f64) {
        mean_se(&self.per_checkpoint)
    }

    /// `550.0 +- 50.0 (2 x 10)`: checkpoints x episodes each; one
    /// checkpoint has no standard error, and says so.
    pub fn text(&self) -> String {
        let (m, se) = self.mean_se();
        let (lo, hi) = (
            self.episodes.iter().min().copied().unwrap_or(0),
            self.episodes.iter().max().copied().unwrap_or(0),
        );
        let episodes = if lo == hi { lo.to_string() } else { format!("{lo}-{hi}") };
        match self.per_checkpoint.len() {
            1 => format!("{m:.1} (1 x {episodes}, no s.e.)"),
            n => format!("{m:.1} +- {se:.1} ({n} x {episodes})"),
        }
    }
}

/// Every task's cells. Evaluations of one checkpoint (its path, with or
/// without `checkpoint/`, relative or absolute) with the same settings and
/// seed count once, the last read; with other seeds they are pooled into
/// that checkpoint's one value, so a cell's count is of checkpoints.
pub(crate) fn gather(results: &[EvalResult]) -> BTreeMap<String, BTreeMap<Row, BTreeMap<Column, Cell>>> {
    type Key = (String, Row, Column, PathBuf);
    let mut by_seed: BTreeMap<Key, BTreeMap<u64, (f64, usize)>> = BTreeMap::new();
    for r in results {
        let row = Row {
            order: Strategy::ALL
                .iter()
                .position(|&s| s == r.strategy)
                .unwrap_or(usize::MAX),
            strategy: r.strategy,
            trained: modern_label(&r.trained_delay),
            mode: format!("{:?}", r.mode).to_lowercase(),
            episodes: r.returns.len(),
        };
        let column = (modern_label(&r.delay), r.observability.clone());
        by_seed
            .entry((r.task.clone(), row, column, same_checkpoint(&r.checkpoint)))
            .or_default()
            .insert(r.seed, (r.mean_return, r.returns.len()));
    }
    let mut out: BTreeMap<String, BTreeMap<Row, BTreeMap<Column, Cell>>> = BTreeMap::new();
    for ((task, row, column, _), seeds) in by_seed {
        let means: Vec<f64> = seeds.values().map(|(m, _)| *m).collect();
        let cell = out
            .entry(task)
            .or_default()
            .entry(row)
            .or_default()
            .entry(column)
            .or_default();
        cell.per_checkpoint.push(means.iter().sum::<f64>() / means.len() as f64);
        cell.episodes.push(seeds.values().map(|(_, e)| e).sum());
    }
    out
}

/// One name for a checkpoint however it was given: the run's folder,
/// absolute where it exists.
fn same_checkpoint(path: &Path) -> PathBuf {
    let run = if path.file_name().is_some_and(|n| n == "checkpoint") {
        path.parent().unwrap_or(path)
    } else {
        path
    };
    run.canonicalize().unwrap_or_else(|_| run.to_path_buf())
}

/// The Markdown section of the evaluations (empty without any).
pub fn markdown(results: &[EvalResult]) -> String {
    let by_task = gather(results);
    let mut out = String::new();
    if by_task.is_empty() {
        return out;
    }
    out.push_str(
        "\n## Evaluations at other delays\n\nEach cell: the mean +- standard error over the evaluated checkpoints of their \
         mean evaluation return; in brackets, checkpoints x episodes each. Only like is averaged with like: each row is \
         one strategy, training delay, action mode and number of episodes; a checkpoint evaluated again with other seeds \
         is still one checkpoint (its episodes pooled), and again with the same seed counts once. A cell of one \
         checkpoint has no standard error.\n",
    );
    for (task, rows) in by_task {
        let mut columns: Vec<Column> = rows.values().flat_map(|c| c.keys().cloned()).collect();
        columns.sort_by_key(column_key);
        columns.dedup();
        let titles: Vec<String> = columns.iter().map(column_title).collect();
        let _ = writeln!(out, "\n### {task}\n");
        let _ = writeln!(
            out,
            "| strategy | trained at | evaluated with | {} |",
            titles.join(" | ")
        );
        let _ = writeln!(out, "|---|---|---|{}", "---|".repeat(columns.len()));
        for (row, cells) in &rows {
            let values: Vec<String> = columns
                .iter()
                .map(|c| cells.get(c).map_or("-".into(), Cell::text))
                .collect();
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} |",
                row.strategy.title(),
                row.trained,
                row.evaluated(),
                values.join(" | ")
            );
        }
        let reference = Strategy::ALL[0];
        let tests: Vec<String> = rows
            .iter()
            .filter(|(row, _)| row.strategy != reference)
            .filter_map(|(row, cells)| {
                let base = rows
                    .iter()
                    .find(|(r, _)| {
                        r.strategy == reference
                            && r.trained == row.trained
                            && r.mode == row.mode
                            && r.episodes == row.episodes
                    })?
                    .1;
                let values: Vec<String> = columns
                    .iter()
                    .map(|c| match (base.get(c), cells.get(c)) {
                        (Some(a), Some(b)) => welch(&a.per_checkpoint, &b.per_checkpoint)
                            .map_or("-".into(), |w| format!("{:+.1}, {}", w.difference, p_text(w.p))),
                        _ => "-".into(),
                    })
                    .collect();
                Some(format!(
                    "| {} | {} | {} | {} |",
                    row.strategy.title(),
                    row.trained,
                    row.evaluated(),
                    values.join(" | ")
                ))
            })
            .collect();
        if !tests.is_empty() {
            let _ = writeln!(
                out,
                "\n{} against each other strategy trained at the same delay and evaluated alike: the difference of \
                 the means and Welch's two-sided t-test over checkpoints (- where either side has fewer than two):\n",
                reference.title()
            );
            let _ = writeln!(
                out,
                "| against | trained at | evaluated with | {} |",
                titles.join(" | ")
            );
            let _ = writeln!(out, "|---|---|---|{}", "---|".repeat(columns.len()));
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

/// A delay's label's largest number ("5", "uniform 0-10": 10), by which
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
            build: "delaylab 0.1.0 (test)".into(),
        }
    }

    #[test]
    fn evaluations_are_drawn_as_bars_per_training_delay_grouped_by_the_evaluated_delay() {
        use crate::report::figure::{Body, eval_bars};
        let results = vec![
            result(Strategy::Extended, "uniform 0-10", "10", 500.0, "a"),
            result(Strategy::Extended, "uniform 0-10", "10", 600.0, "b"),
            result(Strategy::Extended, "uniform 0-10", "2", 800.0, "a"),
            result(Strategy::Latent, "uniform 0..=10", "10", 300.0, "c"),
            result(Strategy::Extended, "5", "uniform 0-10", 400.0, "e"),
        ];
        let figures = eval_bars(&results, "dmc/cartpole-balance", "cartpole");
        let names: Vec<&str> = figures.iter().map(|f| f.name.as_str()).collect();
        // By training delay, by size: 5 before uniform 0-10 (an old label,
        // `0..=10`, is the same delay).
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
            result(Strategy::Extended, "uniform 0-10", "10", 500.0, "a"),
            result(Strategy::Extended, "uniform 0-10", "10", 600.0, "b"),
            result(Strategy::Extended, "uniform 0-10", "2", 800.0, "a"),
            result(Strategy::Latent, "uniform 0-10", "10", 300.0, "c"),
            result(Strategy::Latent, "uniform 0-10", "10", 320.0, "d"),
        ];
        let text = markdown(&results);
        // Columns ordered by delay: 2 before 10.
        assert!(
            text.contains("| strategy | trained at | evaluated with | at d = 2 | at d = 10 |"),
            "{text}"
        );
        assert!(
            text.contains(
                "| Extended | uniform 0-10 | mean actions, 1 episodes | 800.0 (1 x 1, no s.e.) | 550.0 +- 50.0 (2 x 1) |"
            ),
            "{text}"
        );
        assert!(
            text.contains("| Latent | uniform 0-10 | mean actions, 1 episodes | - | 310.0 +- 10.0 (2 x 1) |"),
            "{text}"
        );
        let w = welch(&[500.0, 600.0], &[300.0, 320.0]).unwrap();
        assert!(
            text.contains(&format!(
                "| Latent | uniform 0-10 | mean actions, 1 episodes | - | +240.0, p = {:.3} |",
                w.p
            )),
            "{text}"
        );
        assert_eq!(markdown(&[]), "");
    }

    /// A one-off evaluation with sampled actions beside a grid's with mean
    /// actions, of one checkpoint named two ways: once averaged into one
    /// cell, `-980.8 +- 14.1 (3)`, where "(3)" read as three checkpoints.
    #[test]
    fn unlike_evaluations_are_not_averaged_and_a_checkpoint_counts_once() {
        let with = |mean: f64, mode: ActMode, seed: u64, checkpoint: &str| EvalResult {
            mode,
            seed,
            returns: vec![mean; 10],
            ..result(Strategy::Extended, "5", "8", mean, checkpoint)
        };
        let results = vec![
            with(-900.0, ActMode::Sample, 0, "runs/p/0000/checkpoint"),
            with(-1000.0, ActMode::Mean, 0, "runs/p/0000"),
            with(-960.0, ActMode::Mean, 1, "runs/p/0000"),
            // The grid evaluated again: the same seed, the newest kept.
            with(-1010.0, ActMode::Mean, 0, "runs/p/0000/checkpoint"),
        ];
        let text = markdown(&results);
        assert!(
            text.contains("| Extended | 5 | mean actions, 10 episodes | -985.0 (1 x 20, no s.e.) |"),
            "{text}"
        );
        assert!(
            text.contains("| Extended | 5 | sample actions, 10 episodes | -900.0 (1 x 10, no s.e.) |"),
            "{text}"
        );
        assert!(!text.contains("(3"), "{text}");
        // Two kinds of evaluation: a figure each.
        let figures = crate::report::figure::eval_bars(&results, "dmc/cartpole-balance", "cartpole");
        let names: Vec<&str> = figures.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "evals-cartpole-trained-5-mean-10ep",
                "evals-cartpole-trained-5-sample-10ep"
            ]
        );
    }

    #[test]
    fn eval_files_are_found_under_the_folders_and_a_broken_one_is_named() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("runs/grid");
        std::fs::create_dir_all(&dir).unwrap();
        let results = vec![result(Strategy::Latent, "5", "uniform 0-10", 400.0, "x")];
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
