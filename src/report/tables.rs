//! The report's tables, in Markdown: per task, the final returns in the
//! paper's shape (a row per strategy or baseline, a column per delay and
//! observability; mean +- standard error over seeds), the same normalised
//! (random policy 0, undelayed agent 1), and Welch's t-test of Extended
//! against every other strategy per column, and what the delay and the
//! masking cost each strategy (its return at the largest delay against the
//! smallest, the most masked against full observability, by the same
//! test); then every cell with its per-seed values. And the CSV of
//! every run.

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
pub(super) fn p_text(p: f64) -> String {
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
            if v.len() == 1 {
                format!("{m:.1} (1 seed, no s.e.)")
            } else {
                format!("{m:.1} +- {se:.1} ({})", v.len())
            }
        });
        out.push_str("\nIn brackets: the seeds. One seed has no standard error.\n");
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
                if v.len() == 1 {
                    format!("{m:.2} (no s.e.)")
                } else {
                    format!("{m:.2} +- {se:.2}")
                }
            });
        }
        significance(&mut out, &table);
        delay_cost(&mut out, &table);
        mask_cost(&mut out, &table);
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
        let spread = if values.len() == 1 {
            "(no s.e.)".to_string()
        } else {
            format!("+- {se:.1}")
        };
        let _ = writeln!(
            out,
            "| {task} | {delay} | {} | {obs} | {mean:.1} {spread} | {} | {} |",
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
        .map(|((_, s), (n, secs))| {
            format!(
                "{} {} ({})",
                s.title(),
                super::duration(*secs),
                super::counted(*n, "run")
            )
        })
        .collect();
    let _ = writeln!(
        out,
        "\nTraining wall time, summed over the {} own clocks: {}; {}.",
        if count == 1 {
            "run's".to_string()
        } else {
            format!("{count} runs'")
        },
        super::duration(total),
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
    let builds: Vec<String> = builds
        .iter()
        .map(|(by, n)| format!("{by}: {}", super::counted(*n, "run")))
        .collect();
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

/// What the delay costs each strategy: its final return at the largest
/// delay of the fully observed columns against the smallest one above 0
/// (d = 0 is the undelayed reference, not a delay a strategy was run at),
/// with Welch's test. Nothing where fewer than two such delays ran.
fn delay_cost(out: &mut String, table: &TaskTable) {
    let delays: Vec<&Column> = table
        .columns
        .iter()
        .filter(|(delay, obs)| obs == "full" && delay.largest > 0)
        .collect();
    if let (Some(&first), Some(&last)) = (delays.first(), delays.last())
        && first != last
    {
        change(out, table, first, last, "What the delay costs each strategy");
    }
}

/// What masking costs each strategy, at each delay that ran both fully
/// observed and masked: the most masked column (the largest rho) against
/// full observability, with Welch's test.
fn mask_cost(out: &mut String, table: &TaskTable) {
    for full in table.columns.iter().filter(|(_, obs)| obs == "full") {
        // Columns sort by delay, then label: "full" before "mask rho=0.5"
        // before "mask rho=1".
        if let Some(masked) = table
            .columns
            .iter()
            .rfind(|(delay, obs)| *delay == full.0 && obs != "full")
        {
            change(out, table, full, masked, "What masking costs each strategy");
        }
    }
}

/// Each strategy's mean in column `to` against column `from`: both means,
/// the change (and as a fraction of `from`'s), and Welch's test.
fn change(out: &mut String, table: &TaskTable, from: &Column, to: &Column, what: &str) {
    let (from_title, to_title) = (column_title(from), column_title(to));
    let _ = writeln!(
        out,
        "\n{what}: its mean at {to_title} minus at {from_title}, that as a fraction of the mean at {from_title}, \
         and Welch's two-sided t-test over seeds:\n"
    );
    let _ = writeln!(out, "| strategy | {from_title} | {to_title} | change | test |");
    let _ = writeln!(out, "|---|---|---|---|---|");
    for (strategy, cells) in &table.rows {
        let (Some(a), Some(b)) = (cells.get(from), cells.get(to)) else {
            continue;
        };
        let (ma, mb) = (mean_se(a).0, mean_se(b).0);
        let relative = if ma.abs() > 1e-9 {
            format!(" ({:+.0} %)", 100.0 * (mb - ma) / ma.abs())
        } else {
            String::new()
        };
        let test = welch(b, a).map_or("-".into(), |w| p_text(w.p));
        let _ = writeln!(
            out,
            "| {} | {ma:.1} | {mb:.1} | {:+.1}{relative} | {test} |",
            strategy.title(),
            mb - ma
        );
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delay::DelaySpec;
    use crate::report::delay_cell;

    fn column(d: usize, obs: &str) -> Column {
        (delay_cell(&DelaySpec::Constant(d)), obs.to_string())
    }

    #[test]
    fn the_delays_cost_is_the_largest_delay_against_the_smallest_above_zero() {
        let columns = vec![
            column(0, "full"),
            column(2, "full"),
            column(20, "full"),
            column(20, "rho=1"),
        ];
        let cells = |values: [&[f64]; 4]| -> BTreeMap<Column, Vec<f64>> {
            columns.iter().cloned().zip(values.map(<[f64]>::to_vec)).collect()
        };
        let table = TaskTable {
            columns: columns.clone(),
            rows: vec![
                (
                    Strategy::Extended,
                    // d = 0 and the masked column are left out of the comparison.
                    cells([
                        &[0.0, 0.0],
                        &[800.0, 820.0, 840.0],
                        &[400.0, 420.0, 440.0],
                        &[9.0, 10.0],
                    ]),
                ),
                (
                    Strategy::Latent,
                    columns[1..2].iter().cloned().map(|c| (c, vec![500.0])).collect(),
                ),
            ],
        };
        let mut out = String::new();
        delay_cost(&mut out, &table);
        assert!(out.contains("its mean at d = 20 minus at d = 2"), "{out}");
        // -400 of 820 is -49 %; both sides vary, so Welch's test applies.
        let expected = format!(
            "| Extended | 820.0 | 420.0 | -400.0 (-49 %) | {} |",
            p_text(welch(&[400.0, 420.0, 440.0], &[800.0, 820.0, 840.0]).unwrap().p)
        );
        assert!(out.contains(&expected), "{out}");
        // Latent did not run at d = 20: no row.
        assert!(!out.contains("| Latent |"), "{out}");

        // The masked column at d = 20 against the full one there.
        let mut out = String::new();
        mask_cost(&mut out, &table);
        assert!(
            out.contains("What masking costs each strategy: its mean at d = 20, rho=1 minus at d = 20"),
            "{out}"
        );
        assert!(out.contains("| Extended | 420.0 | 9.5 | -410.5 (-98 %) |"), "{out}");

        // One delay above zero: nothing to compare.
        let single = TaskTable {
            columns: columns[..2].to_vec(),
            rows: vec![(Strategy::Extended, cells([&[0.0], &[1.0], &[], &[]]))],
        };
        let mut out = String::new();
        delay_cost(&mut out, &single);
        assert!(out.is_empty(), "{out}");
    }
}
