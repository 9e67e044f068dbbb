//! `delaylab report`: tables and figures from finished runs.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use delaylab::episode::{mean_std, random_returns};
use delaylab::report;

pub fn run(dirs: &[PathBuf], out_dir: &Path, random_episodes: usize, out: &mut impl Write) -> anyhow::Result<()> {
    for dir in dirs {
        anyhow::ensure!(dir.is_dir(), "{}: not a directory", dir.display());
    }
    let (runs, unfinished): (Vec<_>, Vec<_>) = report::find_runs(dirs)
        .into_iter()
        .partition(|r| r.meta.env_steps >= r.meta.train.env_steps);
    if !unfinished.is_empty() {
        writeln!(
            out,
            "left out {} (rerun their study to finish them): {}",
            report::counted(unfinished.len(), "unfinished run"),
            unfinished
                .iter()
                .map(|r| r.dir.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )?;
    }
    let evaluations = report::evals::find_evaluations(dirs)?;
    anyhow::ensure!(
        !runs.is_empty() || !evaluations.is_empty(),
        "no finished runs (checkpoint/meta.ron) and no evaluations (eval.json) under {}",
        dirs.iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    );
    let mut tasks: Vec<(String, usize)> = runs
        .iter()
        .map(|r| (r.meta.task.clone(), r.meta.action_repeat))
        .collect();
    tasks.sort();
    tasks.dedup_by(|a, b| a.0 == b.0);
    let mut random = BTreeMap::new();
    if random_episodes > 0 {
        for (task, repeat) in &tasks {
            random.insert(task.clone(), random_return(task, *repeat, random_episodes)?);
        }
    }
    std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
    let mut markdown = if runs.is_empty() {
        "# Results\n".to_string()
    } else {
        report::markdown(&runs, &random)
    };
    markdown.push_str(&report::evals::markdown(&evaluations));
    if !random.is_empty() {
        markdown.push_str("\nRandom policy (mean return):\n\n");
        for (task, value) in &random {
            markdown.push_str(&format!("- {task}: {value:.1}\n"));
        }
    }
    let mut figures = Vec::new();
    // The tasks of the runs and of the evaluations.
    let mut figure_tasks: Vec<&str> = tasks.iter().map(|(t, _)| t.as_str()).collect();
    figure_tasks.extend(evaluations.iter().map(|e| e.task.as_str()));
    figure_tasks.sort_unstable();
    figure_tasks.dedup();
    for task in figure_tasks {
        let slug = task.replace(['/', ' '], "-");
        let drawn = [
            report::figure::curves(&runs, task, &slug),
            report::figure::delay_bars(&runs, task, &slug),
            report::figure::masking(&runs, task, &slug),
        ]
        .into_iter()
        .flatten()
        .chain(report::figure::eval_bars(&evaluations, task, &slug));
        let references = report::figure::references(&runs, task, random.get(task).copied());
        // Each figure as SVG and as PNG; the Markdown shows the PNG.
        for mut figure in drawn {
            figure.references.clone_from(&references);
            let svg = out_dir.join(format!("{}.svg", figure.name));
            std::fs::write(&svg, report::draw::svg(&figure)?)
                .with_context(|| format!("cannot write {}", svg.display()))?;
            report::draw::png(&out_dir.join(format!("{}.png", figure.name)), &figure)?;
            figures.push(format!("{}.png", figure.name));
        }
    }
    if !figures.is_empty() {
        markdown.push_str("\nFigures:\n\n");
        for f in &figures {
            markdown.push_str(&format!("![{f}]({f})\n"));
        }
    }
    let md_path = out_dir.join("report.md");
    std::fs::write(&md_path, &markdown).with_context(|| format!("cannot write {}", md_path.display()))?;
    let csv_path = out_dir.join("runs.csv");
    std::fs::write(&csv_path, report::csv(&runs)).with_context(|| format!("cannot write {}", csv_path.display()))?;
    write!(out, "{markdown}")?;
    writeln!(
        out,
        "\n{}, {}; wrote {}, {} and {} in {}",
        report::counted(runs.len(), "run"),
        report::counted(evaluations.len(), "evaluation"),
        md_path.display(),
        csv_path.display(),
        report::counted(figures.len(), "figure"),
        out_dir.display()
    )?;
    Ok(())
}

/// The random policy's mean return on `task` (undelayed: delay does not
/// change what random actions earn).
fn random_return(task: &str, action_repeat: usize, episodes: usize) -> anyhow::Result<f64> {
    Ok(mean_std(&random_returns(task, action_repeat, episodes, 0)?).0)
}
