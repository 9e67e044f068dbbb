//! The report's tables, in Markdown: per task, the final returns in the
//! paper's shape (a row per strategy or baseline, a column per delay and
//! observability; mean +- standard error over seeds), the same normalised
//! (random policy 0, undelayed agent 1), and Welch's t-test of Extended
//! against every other strategy per column; then every cell with its
//! per-seed values. And the CSV of every run.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write as _;

use super::stats::{mean_se, welch};
use super::{DelayCell, RunRecord, group, key, undelayed_return};
use crate::strategy::Strategy;

/// A column of a task's table: a delay and an observability.
type Column = (DelayCell, String);

fn column_title((delay, obs): &Column) -> String {
    if obs == "full" {
        format!("d = {delay}")
    } else {
        format!("d = {delay}, {obs}")
    }
}

fn order(strategy: Strategy) -> usize {
    Strategy::ALL.iter().position(|&s| s == strategy).unwrap_or(usize::MAX)
}

/// One task's cells: per strategy (in [`Strategy::ALL`]'s order), per
/// column, the seeds' final returns.
struct TaskTable {
    columns: Vec<Column>,
    rows: Vec<(Strategy, BTreeMap<Column, Vec<f64>>)>,
}

/// Per strategy (in [`Strategy::ALL`]'s order), per column, the seeds'
/// values.
type Cells = BTreeMap<(usize, Strategy), BTreeMap<Column, Vec<f64>>>;

fn task_tables(runs: &[RunRecord]) -> BTreeMap<String, TaskTable> {
    let mut by: BTreeMap<String, Cells> = BTreeMap::new();
    for ((task, delay, strategy, obs), seeds) in group(runs) {
        by.entry(task)
            .or_default()
            .entry((order(strategy), strategy))
            .or_default()
            .insert((delay, obs), seeds.iter().map(|s| s.1).collect());
    }
    by.into_iter()
        .map(|(task, rows)| {
            let columns: BTreeSet<Column> = rows.values().flat_map(|c| c.keys().cloned()).collect();
            let table = TaskTable {
                columns: columns.into_iter().collect(),
                rows: rows.into_iter().map(|((_, s), cells)| (s, cells)).collect(),
            };
            (task, table)
        })
        .collect()
}

fn header(out: &mut String, first: &str, columns: &[Column]) {
    let titles: Vec<String> = columns.iter().map(column_title).collect();
    let _ = writeln!(out, "| {first} | {} |", titles.join(" | "));
    let _ = writeln!(out, "|---|{}", "---|".repeat(columns.len()));
}

/// A task's table: its header, then a row per strategy with `cell` of
/// each column's seed values ("-" where it has none).
fn rows(out: &mut String, table: &TaskTable, cell: impl Fn(&[f64]) -> String) {
    header(out, "strategy", &table.columns);
    for (strategy, cells) in &table.rows {
        let values: Vec<String> = table
            .columns
            .iter()
            .map(|c| cells.get(c).map_or("-".into(), |v| cell(v)))
            .collect();
        let _ = writeln!(out, "| {} | {} |", strategy.title(), values.join(" | "));
    }
}

/// The two-sided p-value as the table shows it.
fn p_text(p: f64) -> String {
    if p < 0.001 {
        "p < 0.001".into()
    } else {
        format!("p = {p:.3}")
    }
}

/// The Markdown report.
pub fn markdown(runs: &[RunRecord], random: &BTreeMap<String, f64>) -> String {
    let mut out = String::from(
        "# Results\n\nFinal evaluation return (the last evaluation of each run), mean +- standard error over seeds.\n",
    );
    for (task, table) in task_tables(runs) {
        let _ = writeln!(out, "\n## {task}\n");
        rows(&mut out, &table, |v| {
            let (m, se) = mean_se(v);
            format!("{m:.1} +- {se:.1} ({})", v.len())
        });
        out.push_str("\nIn brackets: the seeds.\n");
        let references = (random.get(&task), undelayed_return(runs, &task));
        if let (Some(&low), Some(high)) = references
            && (high - low).abs() > 1e-9
        {
            let _ = writeln!(
                out,
                "\nNormalised, (return - random) / (undelayed - random), with the random policy's {low:.1} and the \
                 undelayed runs' {high:.1} (all strategies at d = 0 with full observability):\n"
            );
            rows(&mut out, &table, |v| {
                let scaled: Vec<f64> = v.iter().map(|x| (x - low) / (high - low)).collect();
                let (m, se) = mean_se(&scaled);
                format!("{m:.2} +- {se:.2}")
            });
        }
        significance(&mut out, &table);
        compute(&mut out, runs, &task);
    }
    out.push_str("\n## Every cell\n\n");
    out.push_str(
        "| task | delay | strategy | observability | return | seeds | per seed |\n|---|---|---|---|---|---|---|\n",
    );
    for ((task, delay, strategy, obs), seeds) in group(runs) {
        let values: Vec<f64> = seeds.iter().map(|s| s.1).collect();
        let (mean, se) = mean_se(&values);
        let per_seed: Vec<String> = seeds.iter().map(|(seed, v)| format!("{seed}: {v:.1}")).collect();
        let _ = writeln!(
            out,
            "| {task} | {delay} | {} | {obs} | {mean:.1} +- {se:.1} | {} | {} |",
            strategy.name(),
            values.len(),
            per_seed.join(", ")
        );
    }
    out
}

/// What the task's runs cost: their training wall time, in total and per
/// strategy (each run's own clock, so runs trained side by side add up).
fn compute(out: &mut String, runs: &[RunRecord], task: &str) {
    let mut by: BTreeMap<(usize, Strategy), (usize, f64)> = BTreeMap::new();
    for r in runs.iter().filter(|r| r.meta.task == task) {
        let entry = by.entry((order(r.meta.strategy), r.meta.strategy)).or_default();
        entry.0 += 1;
        entry.1 += r.meta.wall_seconds;
    }
    let total: f64 = by.values().map(|v| v.1).sum();
    let count: usize = by.values().map(|v| v.0).sum();
    let parts: Vec<String> = by
        .iter()
        .map(|((_, s), (n, secs))| format!("{} {:.1} h ({n} runs)", s.title(), secs / 3600.0))
        .collect();
    let _ = writeln!(
        out,
        "\nTraining wall time, summed over the {count} runs' own clocks: {:.1} hours; {}.",
        total / 3600.0,
        parts.join(", ")
    );
    // Which builds trained them (a run resumed by another build names both).
    let mut builds: BTreeMap<String, usize> = BTreeMap::new();
    for r in runs.iter().filter(|r| r.meta.task == task) {
        let by = match r.meta.trained_by.as_slice() {
            [] => crate::checkpoint::NOT_RECORDED.to_string(),
            by => by.join(", then "),
        };
        *builds.entry(by).or_default() += 1;
    }
    let builds: Vec<String> = builds.iter().map(|(by, n)| format!("{by}: {n} runs")).collect();
    let _ = writeln!(out, "Trained by delaylab {}.", builds.join("; "));
}

/// Welch's t-test of the reference strategy (Extended where it ran, else
/// the first row) against each other row, per column.
fn significance(out: &mut String, table: &TaskTable) {
    let Some((reference, reference_cells)) = table
        .rows
        .iter()
        .find(|(s, _)| *s == Strategy::ALL[0])
        .or(table.rows.first())
    else {
        return;
    };
    if table.rows.len() < 2 {
        return;
    }
    let _ = writeln!(
        out,
        "\n{} against each other strategy: the difference of the means and Welch's two-sided t-test over \
         seeds (\"-\" where either side has fewer than two seeds or neither varies):\n",
        reference.title()
    );
    header(out, "against", &table.columns);
    for (strategy, cells) in table.rows.iter().filter(|(s, _)| s != reference) {
        let values: Vec<String> = table
            .columns
            .iter()
            .map(|c| match (reference_cells.get(c), cells.get(c)) {
                (Some(a), Some(b)) => {
                    welch(a, b).map_or("-".into(), |w| format!("{:+.1}, {}", w.difference, p_text(w.p)))
                }
                _ => "-".into(),
            })
            .collect();
        let _ = writeln!(out, "| {} | {} |", strategy.title(), values.join(" | "));
    }
}

/// The CSV of every run.
pub fn csv(runs: &[RunRecord]) -> String {
    let mut out = String::from("run,task,strategy,delay,observability,seed,env_steps,final_return\n");
    for r in runs {
        let (task, delay, strategy, obs) = key(r);
        let _ = writeln!(
            out,
            "{},{task},{},{delay},{obs},{},{},{}",
            r.dir.display(),
            strategy.name(),
            r.meta.seed,
            r.meta.env_steps,
            r.final_return().map_or(String::new(), |v| v.to_string())
        );
    }
    out
}
