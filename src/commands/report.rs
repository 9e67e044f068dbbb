//! `delaylab report`: tables and figures from finished runs.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use delaylab::episode::{mean_std, random_returns};
use delaylab::report;

pub fn run(
    dirs: &[PathBuf],
    out_dir: &Path,
    random_episodes: usize,
    accept_mixed: bool,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    for dir in dirs {
        anyhow::ensure!(dir.is_dir(), "{}: not a directory", dir.display());
    }
    let (found, refused) = report::find_runs_and_refusals(dirs);
    for (dir, why) in &refused {
        writeln!(out, "left out {}: {why}", dir.display())?;
    }
    let (runs, unfinished): (Vec<_>, Vec<_>) = found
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
    let replacing = check_out_dir(out_dir)?;
    std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;
    std::fs::write(
        out_dir.join(REPORT_MARKER),
        "a delaylab report folder (`delaylab report` replaces what is in it)\n",
    )
    .with_context(|| format!("cannot write in {}", out_dir.display()))?;
    if replacing {
        writeln!(out, "replacing the earlier report in {}", out_dir.display())?;
    }
    let mut markdown = if runs.is_empty() {
        "# Results\n".to_string()
    } else {
        report::markdown(&runs, &random)
    };
    let mixed = report::mixed_settings(&runs);
    anyhow::ensure!(
        mixed.is_empty() || accept_mixed,
        "{} trained with other settings than their study's first run, so the tables would put unlike runs in \
         one cell:\n  {}\nretrain them with the study's settings, report them apart, or pass --accept-mixed to \
         report them together under a warning",
        report::counted(mixed.len(), "run"),
        mixed.join("\n  ")
    );
    if !mixed.is_empty() {
        writeln!(
            out,
            "warning: {} trained with other settings than their study's first run (the tables put them in one \
             cell with the others; see report.md):",
            report::counted(mixed.len(), "run")
        )?;
        let mut section = String::from(
            "\n## Warning: runs trained with other settings\n\nThese runs differ from their study's first run in more \
             than the grid's axes, so their cells mix configurations:\n\n",
        );
        for line in &mixed {
            writeln!(out, "  {line}")?;
            section.push_str(&format!("- {line}\n"));
        }
        let at = markdown.find('\n').map_or(markdown.len(), |i| i + 1);
        markdown.insert_str(at, &section);
    }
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
            write_whole(&svg, report::draw::svg(&figure)?.as_bytes())?;
            let png = out_dir.join(format!("{}.png", figure.name));
            let png_tmp = out_dir.join(format!(".{}.png.tmp", figure.name));
            report::draw::png(&png_tmp, &figure)?;
            std::fs::rename(&png_tmp, &png).with_context(|| format!("cannot write {}", png.display()))?;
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
    write_whole(&md_path, markdown.as_bytes())?;
    let csv_path = out_dir.join("runs.csv");
    write_whole(&csv_path, report::csv(&runs).as_bytes())?;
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

/// Writes `path` whole or not at all: to a hidden temporary name, then one
/// rename, so a kill or a full disk leaves the report that was there (a kill
/// once left a 0-byte report.md where a good one had been).
fn write_whole(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("report");
    let tmp = path.with_file_name(format!(".{name}.tmp"));
    std::fs::write(&tmp, bytes)
        .and_then(|()| std::fs::rename(&tmp, path))
        .with_context(|| format!("cannot write {}", path.display()))
}

/// The file that marks a folder as a report delaylab wrote.
const REPORT_MARKER: &str = ".delaylab-report";

/// A report replaces only a report: `--out` must be new, empty, or a
/// folder `delaylab report` wrote (its marker, or a report.md of ours from
/// before the marker). Whether a report is being replaced.
fn check_out_dir(dir: &Path) -> anyhow::Result<bool> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        anyhow::ensure!(
            std::fs::symlink_metadata(dir).is_err(),
            "--out {}: is there and is not a folder",
            dir.display()
        );
        return Ok(false);
    };
    let names: Vec<String> = entries
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    if names.is_empty() {
        return Ok(false);
    }
    let ours = dir.join(REPORT_MARKER).is_file() || delaylab::input::starts_with(&dir.join("report.md"), "# Results");
    anyhow::ensure!(
        ours,
        "--out {}: the folder holds files delaylab did not write ({}{}); a report goes to a new or empty folder, \
         or replaces an earlier report",
        dir.display(),
        names.iter().take(5).cloned().collect::<Vec<_>>().join(", "),
        if names.len() > 5 { ", ..." } else { "" }
    );
    Ok(true)
}
