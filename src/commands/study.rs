//! `delaylab study`: the runs of a study, a few at a time, skipping the
//! finished ones and resuming the interrupted ones.

use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use anyhow::Context;
use delaylab::scenario::{self, Run, ScenarioKind};
use delaylab::train::{CHECKPOINT_DIR, Outcome, TrainEvent, TrainObserver, TrainOptions, Trainer};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

use crate::cli::StudyArgs;

/// What a run's directory says about it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunState {
    New,
    /// A checkpoint short of the budget: resumed.
    Interrupted {
        env_steps: u64,
    },
    Finished,
}

pub fn run_state(run: &Run) -> RunState {
    let dir = run.dir.join(CHECKPOINT_DIR);
    match delaylab::checkpoint::read_meta(&dir) {
        Ok(meta) if meta.env_steps >= meta.train.env_steps => RunState::Finished,
        Ok(meta) => RunState::Interrupted {
            env_steps: meta.env_steps,
        },
        Err(_) => RunState::New,
    }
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

pub fn run(args: StudyArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let scenario = scenario::load(&args.scenario)?;
    anyhow::ensure!(
        scenario.kind != ScenarioKind::Eval,
        "{} is an evaluation scenario: run it with `delaylab eval`",
        args.scenario.display()
    );
    anyhow::ensure!(args.jobs > 0, "--jobs must be at least 1");
    let options = TrainOptions {
        device: args.device.parse().context("--device")?,
        save_replay: !args.no_replay,
    };
    let total = scenario.runs.len();
    let selected: Vec<&Run> = match (args.run_index, &args.shard) {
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
    let states: Vec<RunState> = selected.iter().map(|r| run_state(r)).collect();
    let todo: Vec<&Run> = selected
        .iter()
        .zip(&states)
        .filter(|(_, s)| **s != RunState::Finished)
        .map(|(r, _)| *r)
        .collect();
    writeln!(
        out,
        "{}: {} of {total} runs selected, {} finished, {} to train",
        scenario.name,
        selected.len(),
        selected.len() - todo.len(),
        todo.len()
    )?;
    if args.dry_run {
        for (run, state) in selected.iter().zip(&states) {
            let what = match state {
                RunState::New => "new".to_string(),
                RunState::Interrupted { env_steps } => format!("resume at step {env_steps}"),
                RunState::Finished => "finished".to_string(),
            };
            writeln!(out, "  {:>5}  {:<18} {}", run.index, what, run.dir.display())?;
        }
        return Ok(());
    }
    out.flush()?;

    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        if flag.swap(true, Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!("\nstopping: every running run saves a checkpoint first (Ctrl-C again quits at once)");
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
                    let result = train_run(run, &scenario, &args.scenario, &options, &bars, &stop);
                    match result {
                        Ok((Outcome::Finished, line)) => {
                            finished.lock().expect("not poisoned").push(line);
                            overall.inc(1);
                        }
                        Ok((Outcome::Stopped, _)) => return,
                        Err(e) => failures
                            .lock()
                            .expect("not poisoned")
                            .push(format!("run {}: {e:#}", run.index)),
                    }
                }
            });
        }
    });
    overall.finish_and_clear();
    for line in finished.into_inner().expect("not poisoned") {
        writeln!(out, "{line}")?;
    }
    let failures = failures.into_inner().expect("not poisoned");
    if stop.load(Ordering::Relaxed) {
        writeln!(out, "stopped; rerun the same command to continue")?;
    }
    if !failures.is_empty() {
        anyhow::bail!("{} runs failed:\n{}", failures.len(), failures.join("\n"));
    }
    Ok(())
}

fn train_run(
    run: &Run,
    scenario: &scenario::Scenario,
    path: &std::path::Path,
    options: &TrainOptions,
    bars: &MultiProgress,
    stop: &AtomicBool,
) -> anyhow::Result<(Outcome, String)> {
    let mut trainer = match run_state(run) {
        RunState::New => Trainer::new(run, Some(path), &scenario.name, options.clone())?,
        _ => Trainer::resume(&run.dir, options.clone())?,
    };
    let meta = trainer.meta();
    let bar = bars.add(ProgressBar::new(meta.train.env_steps));
    bar.set_style(
        ProgressStyle::with_template("  run {prefix:>4} [{bar:30}] {human_pos}/{human_len} ETA {eta} {msg}")
            .expect("a valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(run.index.to_string());
    bar.set_position(meta.env_steps);
    let mut observer = RunBar { bar: bar.clone() };
    let summary = trainer.run(&mut observer, stop)?;
    bar.finish_and_clear();
    let eval = summary
        .last_eval
        .map_or_else(String::new, |e| format!(", evaluation return {:.1}", e.mean_return));
    Ok((
        summary.outcome,
        format!(
            "run {}: {} env steps{eval} ({})",
            run.index,
            summary.env_steps,
            run.dir.display()
        ),
    ))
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
