//! What Enter on a scenario says before it starts anything: its runs, what
//! its folders hold already, the steps left and an estimate of the time
//! at the speed its own runs trained at; and, for a scenario whose runs
//! are all finished, their results instead.

use super::app::Confirm;
use crate::command::Command;
use crate::scenario::ScenarioKind;
use crate::session::catalog::ScenarioEntry;

/// The confirmation for starting `entry`; `Ok(None)` when every run is
/// finished (nothing to start); `Err` when it does not load.
pub fn scenario_confirmation(entry: &ScenarioEntry) -> Result<Option<Confirm>, String> {
    let path = entry.path.display();
    let (kind, runs) = entry.summary.clone().map_err(|e| format!("{path}: {e}"))?;
    if kind == ScenarioKind::Eval {
        return Ok(Some(Confirm {
            command: Command::EvalScenario(entry.path.clone()),
            text: format!(
                "Evaluate {path}?\n\n  {runs} evaluation{}, one after the other, in the background.\n\n\
                 Enter or y starts it; any other key does not.",
                plural(runs)
            ),
        }));
    }
    let Some(summary) = &entry.runs else {
        return Err(format!("{path}: its runs could not be read"));
    };
    if summary.all_finished() {
        return Ok(None);
    }
    let (lo, hi) = summary.steps_each;
    let budget = if lo == hi {
        format!("{lo} environment steps each")
    } else {
        format!("{lo} to {hi} environment steps each")
    };
    let to_start = summary.total - summary.finished - summary.interrupted - summary.changed;
    let mut lines = vec![
        format!("Train {path}?"),
        String::new(),
        format!(
            "  {} run{}, {budget}, one after the other in the background:",
            summary.total,
            plural(summary.total)
        ),
        format!(
            "  {} finished (skipped), {} interrupted (resumed from their checkpoints), {} to start",
            summary.finished, summary.interrupted, to_start
        ),
    ];
    if summary.changed > 0 {
        lines.push(format!(
            "  {} trained with other settings than the file's now: left alone (`delaylab study {path} --accept-changed` takes them as they stand)",
            summary.changed
        ));
    }
    lines.push(format!("  {} environment steps to train", summary.remaining_steps));
    lines.push(match summary.estimate_seconds() {
        Some(seconds) => format!(
            "  about {} at the speed its runs trained at here so far",
            crate::report::duration(seconds)
        ),
        None => "  no estimate yet: none of its runs has trained (the session shows its speed and ETA once it runs)"
            .to_string(),
    });
    lines.push(String::new());
    lines.push("Enter or y starts it; any other key does not. Quitting stops it with a checkpoint.".into());
    Ok(Some(Confirm {
        command: Command::Train(entry.path.clone()),
        text: lines.join("\n"),
    }))
}

/// A finished scenario: every run's last evaluation.
pub fn finished_scenario(entry: &ScenarioEntry) -> String {
    let mut lines = vec![format!(
        "{}: every run is finished; nothing to train.",
        entry.path.display()
    )];
    if let Some(summary) = &entry.runs {
        lines.push(String::new());
        lines.push("  run  last evaluation return".into());
        for (index, name, last) in &summary.results {
            let value = last.map_or_else(|| "-".to_string(), |v| format!("{v:.1}"));
            lines.push(format!("  {index:>3}  {value:>10}  {name}"));
        }
    }
    lines.push(String::new());
    lines.push("`delaylab report DIR` makes the tables and figures; 4 lists the checkpoints to load.".into());
    lines.join("\n")
}

fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::catalog::RunsSummary;

    fn entry(runs: RunsSummary) -> ScenarioEntry {
        ScenarioEntry {
            path: "scenarios/grid.ron".into(),
            summary: Ok((ScenarioKind::Study, runs.total)),
            runs: Some(runs),
        }
    }

    #[test]
    fn a_grid_says_its_size_what_is_done_and_how_long_the_rest_takes() {
        let summary = RunsSummary {
            total: 480,
            finished: 100,
            interrupted: 2,
            changed: 1,
            steps_each: (500_000, 500_000),
            remaining_steps: 189_000_000,
            seconds_per_step: Some(0.004),
            results: Vec::new(),
        };
        let confirm = scenario_confirmation(&entry(summary)).unwrap().unwrap();
        assert_eq!(confirm.command, Command::Train("scenarios/grid.ron".into()));
        for part in [
            "480 runs, 500000 environment steps each",
            "100 finished (skipped), 2 interrupted (resumed from their checkpoints), 377 to start",
            "1 trained with other settings",
            "189000000 environment steps to train",
            "about 210.0 h",
        ] {
            assert!(confirm.text.contains(part), "{part}: {}", confirm.text);
        }
    }

    #[test]
    fn a_finished_scenario_shows_its_results_and_starts_nothing() {
        let summary = RunsSummary {
            total: 2,
            finished: 2,
            steps_each: (1000, 1000),
            results: vec![(0, "0000-a".into(), Some(-151.8)), (1, "0001-b".into(), None)],
            ..RunsSummary::default()
        };
        let entry = entry(summary);
        assert_eq!(scenario_confirmation(&entry).unwrap(), None);
        let text = finished_scenario(&entry);
        assert!(text.contains("every run is finished"), "{text}");
        assert!(text.contains("-151.8  0000-a") && text.contains("-  0001-b"), "{text}");
        let broken = ScenarioEntry {
            summary: Err("bad.ron:1:1: expected a scenario".into()),
            runs: None,
            ..entry
        };
        assert!(
            scenario_confirmation(&broken)
                .unwrap_err()
                .contains("expected a scenario")
        );
    }
}
