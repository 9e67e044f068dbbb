//! `delaylab study`: the runs of a study, a few at a time, skipping the
//! finished ones and resuming the interrupted ones.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::Context;
use delaylab::scenario::{self, Run, ScenarioKind};
use delaylab::train::{
    Opened, Outcome, RunState, TrainEvent, TrainObserver, TrainOptions, Trainer, open_run, run_state,
};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::cli::StudyArgs;

mod sbatch;
mod slim;
mod status;
mod subprocess;

/// The variables a job array's task finds its index in: SLURM's, a
/// Kubernetes Indexed Job's, AWS Batch's; the first set is read.
pub const ARRAY_VARIABLES: [&str; 3] = [
    "SLURM_ARRAY_TASK_ID",
    "JOB_COMPLETION_INDEX",
    "AWS_BATCH_JOB_ARRAY_INDEX",
];

/// The run index of this job-array task (`--from-array`), checked against
/// the study's `total` runs.
fn array_index(total: usize) -> anyhow::Result<usize> {
    let Some((name, value)) = ARRAY_VARIABLES
        .iter()
        .find_map(|name| std::env::var(name).ok().map(|value| (*name, value)))
    else {
        anyhow::bail!(
            "--from-array: none of {} is set: run it as a task of a job array, or name the run with --run-index I",
            ARRAY_VARIABLES.join(", ")
        );
    };
    let index: usize = value
        .trim()
        .parse()
        .map_err(|_| anyhow::anyhow!("--from-array: {name}={value:?} is not a run index (a whole number from 0)"))?;
    anyhow::ensure!(
        index < total,
        "--from-array: {name}={index}, but the study has {total} runs (0 to {}): submit the array as 0-{}",
        total.saturating_sub(1),
        total.saturating_sub(1)
    );
    Ok(index)
}

/// `I/N` → (I, N), with 0 <= I < N.
pub fn parse_shard(text: &str) -> anyhow::Result<(usize, usize)> {
    let parsed = text
        .split_once('/')
        .and_then(|(i, n)| Some((i.trim().parse::<usize>().ok()?, n.trim().parse::<usize>().ok()?)));
    match parsed {
        Some((i, n)) if n > 0 && i < n => Ok((i, n)),
        _ => anyhow::bail!("--shard {text}: expected I/N with 0 <= I < N, e.g. 0/4"),
    }
}

/// The CRC-32 of the scenario file's bytes (`None` when it cannot be read).
pub fn scenario_crc(path: &std::path::Path) -> Option<u32> {
    delaylab::input::read_regular(path, 16 << 20)
        .ok()
        .map(|text| crc32fast::hash(text.as_bytes()))
}

pub fn run(mut args: StudyArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let crc_at_start = scenario_crc(&args.scenario);
    let scenario = scenario::load(&args.scenario)?;
    if args.child {
        if let Some(expected) = args.scenario_crc {
            anyhow::ensure!(
                crc_at_start == Some(expected),
                "{} was edited since the study started: the runs of one study are trained with the one \
                 configuration it started with; start the study again to train the rest with the new one",
                args.scenario.display()
            );
        }
    } else {
        args.scenario_crc = crc_at_start;
    }
    anyhow::ensure!(
        scenario.kind != ScenarioKind::Eval,
        "{} is an evaluation scenario: run it with `delaylab eval`",
        args.scenario.display()
    );
    anyhow::ensure!(args.jobs > 0, "--jobs must be at least 1");
    let options = TrainOptions {
        device: args.device.parse().context("--device")?,
        save_replay: !args.no_replay,
        fresh_replay: false,
    };
    let total = scenario.runs.len();
    if args.status {
        return status::print(&scenario, args.format, out);
    }
    if args.sbatch {
        return sbatch::print(&scenario, &args, out);
    }
    if let Some(image) = &args.kubernetes {
        return sbatch::print_kubernetes(&scenario, &args, image, out);
    }
    let array_index = if args.from_array {
        Some(array_index(total)?)
    } else {
        None
    };
    let selected: Vec<&Run> = match (args.run_index.or(array_index), &args.shard) {
        (Some(i), _) => vec![scenario.runs.get(i).with_context(|| {
            format!(
                "--run-index {i}: the scenario has {total} runs (0 to {})",
                total.saturating_sub(1)
            )
        })?],
        (None, Some(shard)) => {
            let (i, n) = parse_shard(shard)?;
            scenario.runs.iter().filter(|r| r.index % n == i).collect()
        }
        (None, None) => scenario.runs.iter().collect(),
    };
    if args.slim {
        return slim::run(&selected, !args.drop_weights, out);
    }
    // A child trains what its parent chose.
    let accept_changed = args.accept_changed || args.child;
    let states: Vec<RunState> = selected.iter().map(|r| run_state(r, accept_changed)).collect();
    let todo: Vec<&Run> = selected
        .iter()
        .zip(&states)
        .filter(|(_, s)| matches!(s, RunState::New | RunState::Interrupted { .. }))
        .map(|(r, _)| *r)
        .collect();
    let changed: Vec<String> = selected
        .iter()
        .zip(&states)
        .filter_map(|(r, s)| match s {
            RunState::Changed { changes } => Some(format!("  run {}: {}", r.index, changes.join("; "))),
            _ => None,
        })
        .collect();
    if args.child {
        return subprocess::run_child(todo.first().copied(), &scenario, &args.scenario, &options, out);
    }
    let changed_note = if changed.is_empty() {
        String::new()
    } else {
        format!(", {} changed since trained", changed.len())
    };
    writeln!(
        out,
        "{}: {} of {total} runs selected, {} finished, {} to train{changed_note}",
        scenario.name,
        selected.len(),
        selected.len() - todo.len() - changed.len(),
        todo.len()
    )?;
    if args.dry_run {
        for (run, state) in selected.iter().zip(&states) {
            let what = match state {
                RunState::New => "new".to_string(),
                RunState::Interrupted { env_steps } => format!("resume at step {env_steps}"),
                RunState::Finished => "finished".to_string(),
                RunState::Changed { changes } => format!("changed ({})", changes.join("; ")),
            };
            writeln!(out, "  {:>5}  {:<18} {}", run.index, what, run.dir.display())?;
        }
        return Ok(());
    }
    let placement = if args.jobs > 1 {
        let threads = threads_per_run(args.jobs);
        let described = match threads {
            None => "RAYON_NUM_THREADS threads".to_string(),
            Some(1) => "1 thread".to_string(),
            Some(n) => format!("{n} threads"),
        };
        writeln!(
            out,
            "{} runs at a time, each in a process of its own with {described}",
            args.jobs
        )?;
        Placement::Children { threads }
    } else {
        Placement::HereOnly
    };
    out.flush()?;

    let stop = Arc::new(AtomicBool::new(false));
    let children = subprocess::Children::default();
    let flag = stop.clone();
    let to_close = children.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        to_close.stop_all();
        eprintln!("\nstopping (Ctrl-C or a termination signal): every running run saves a checkpoint first; a second one quits at once");
    })
    .context("cannot install the Ctrl-C handler")?;

    let bars = MultiProgress::new();
    let overall = bars.add(ProgressBar::new(todo.len() as u64));
    overall.set_style(
        ProgressStyle::with_template("{spinner} {pos}/{len} runs done, elapsed {elapsed_precise}")
            .expect("a valid template"),
    );
    let queue = Mutex::new(todo.into_iter());
    let failures: Mutex<Vec<String>> = Mutex::new(Vec::new());
    let finished = Mutex::new(Vec::new());
    let skipped: Mutex<Vec<String>> = Mutex::new(Vec::new());
    std::thread::scope(|scope| {
        for _ in 0..args.jobs {
            scope.spawn(|| {
                loop {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let Some(run) = queue.lock().expect("not poisoned").next() else {
                        return;
                    };
                    let bar = run_bar(&bars, run.index);
                    let result = match placement {
                        Placement::HereOnly => train_here(run, &scenario, &args.scenario, &options, &bar, &stop),
                        Placement::Children { threads } => {
                            subprocess::train_in_child(run, &args, threads, &children, &stop, &mut ChildBar(&bar))
                        }
                    };
                    bar.finish_and_clear();
                    match result {
                        Ok(Ended::Finished(line)) => {
                            finished.lock().expect("not poisoned").push(line);
                            overall.inc(1);
                        }
                        Ok(Ended::Skipped(why)) => {
                            skipped
                                .lock()
                                .expect("not poisoned")
                                .push(format!("run {}: {why}", run.index));
                            overall.inc(1);
                        }
                        Ok(Ended::Stopped) => return,
                        Err(e) => {
                            failures
                                .lock()
                                .expect("not poisoned")
                                .push(format!("run {}: {e:#}", run.index));
                            if e.downcast_ref::<subprocess::CannotStart>().is_some() {
                                // Every later run would fail alike: take no more.
                                stop.store(true, Ordering::SeqCst);
                                return;
                            }
                        }
                    }
                }
            });
        }
    });
    overall.finish_and_clear();
    for line in finished.into_inner().expect("not poisoned") {
        writeln!(out, "{line}")?;
    }
    for line in skipped.into_inner().expect("not poisoned") {
        writeln!(out, "{line}")?;
    }
    let failures = failures.into_inner().expect("not poisoned");
    if stop.load(Ordering::Relaxed) {
        writeln!(out, "stopped; rerun the same command to continue")?;
    }
    if !failures.is_empty() {
        anyhow::bail!("{} runs failed:\n{}", failures.len(), failures.join("\n"));
    }
    refuse_changed(&changed)
}

/// Fails, listing them, when runs were trained with other settings than
/// the scenario's now.
fn refuse_changed(changed: &[String]) -> anyhow::Result<()> {
    if changed.is_empty() {
        return Ok(());
    }
    anyhow::bail!(
        "{} runs were trained with other settings than the scenario's now, and were neither counted nor trained:\n{}\n\
         pass --accept-changed to count their checkpoints as they are, or remove their folders to train them again",
        changed.len(),
        changed.join("\n")
    )
}

/// Where a study's runs train.
#[derive(Clone, Copy)]
enum Placement {
    /// One at a time on this process: nothing shares its random stream.
    HereOnly,
    /// Each in a child process with `threads` rayon threads (None: as
    /// RAYON_NUM_THREADS says).
    Children { threads: Option<usize> },
}

/// The rayon threads each of `jobs` child processes gets: an equal share of
/// the cores, or None where the user set RAYON_NUM_THREADS (the children
/// inherit it).
fn threads_per_run(jobs: usize) -> Option<usize> {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return None;
    }
    let cores = std::thread::available_parallelism().map_or(1, usize::from);
    Some((cores / jobs).max(1))
}

fn run_bar(bars: &MultiProgress, index: usize) -> ProgressBar {
    let bar = bars.add(ProgressBar::new(0));
    bar.set_style(
        ProgressStyle::with_template("  run {prefix:>4} [{bar:30}] {human_pos}/{human_len} ETA {eta} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(index.to_string());
    bar
}

/// Creates or resumes the run's trainer, as its directory says
/// (`train::open_run`); `Err` inside: skipped, and why.
fn trainer_for(
    run: &Run,
    scenario: &scenario::Scenario,
    path: &std::path::Path,
    options: &TrainOptions,
) -> anyhow::Result<Result<Trainer, String>> {
    Ok(match open_run(run, path, &scenario.name, options)? {
        Opened::Trainer(trainer) => Ok(*trainer),
        Opened::Skipped(why) => Err(format!("skipped: {why}")),
    })
}

/// How a run of the study ended.
pub enum Ended {
    /// It reached its budget: the line the study prints for it.
    Finished(String),
    /// It saved a checkpoint and stopped early.
    Stopped,
    /// Another process holds it or has finished it: why.
    Skipped(String),
}

/// The line a finished run leaves in the study's output.
fn summary_line(run: &Run, summary: &delaylab::train::TrainSummary) -> String {
    let eval = summary
        .last_eval
        .as_ref()
        .map_or_else(String::new, |e| format!(", evaluation return {:.1}", e.mean_return));
    format!(
        "run {}: {} env steps{eval} ({})",
        run.index,
        summary.env_steps,
        run.dir.display()
    )
}

/// Trains a run on a thread of this process.
fn train_here(
    run: &Run,
    scenario: &scenario::Scenario,
    path: &std::path::Path,
    options: &TrainOptions,
    bar: &ProgressBar,
    stop: &AtomicBool,
) -> anyhow::Result<Ended> {
    let mut trainer = match trainer_for(run, scenario, path, options)? {
        Ok(trainer) => trainer,
        Err(why) => return Ok(Ended::Skipped(why)),
    };
    let meta = trainer.meta();
    bar.set_length(meta.train.env_steps);
    bar.set_position(meta.env_steps);
    let mut observer = RunBar { bar: bar.clone() };
    let summary = trainer.run(&mut observer, stop)?;
    Ok(match summary.outcome {
        Outcome::Finished => Ended::Finished(summary_line(run, &summary)),
        Outcome::Stopped => Ended::Stopped,
    })
}

/// A run's progress bar, fed by the lines of its child process.
struct ChildBar<'a>(&'a ProgressBar);

impl subprocess::ChildObserver for ChildBar<'_> {
    fn progress(&mut self, env_steps: u64, total: u64) {
        self.0.set_length(total);
        self.0.set_position(env_steps);
    }
    fn evaluated(&mut self, mean_return: f64) {
        self.0.set_message(format!("eval {mean_return:.1}"));
    }
    fn note(&mut self, text: &str) {
        self.0.println(format!("note: {text}"));
    }
}

struct RunBar {
    bar: ProgressBar,
}

impl TrainObserver for RunBar {
    fn event(&mut self, event: TrainEvent<'_>) {
        match event {
            TrainEvent::Progress(p) => {
                self.bar.set_position(p.env_steps);
                if let Some(e) = &p.last_eval {
                    self.bar.set_message(format!("eval {:.1}", e.mean_return));
                }
            }
            TrainEvent::Note(text) => self.bar.println(format!("note: {text}")),
            TrainEvent::Evaluated(_) | TrainEvent::Checkpointed(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_are_checked() {
        assert_eq!(parse_shard("1/4").unwrap(), (1, 4));
        assert_eq!(parse_shard(" 0 / 1 ").unwrap(), (0, 1));
        for bad in ["4/4", "1", "a/b", "1/0", "-1/3"] {
            let e = parse_shard(bad).unwrap_err().to_string();
            assert!(e.contains("expected I/N"), "{bad}: {e}");
        }
    }
}
