//! `delaylab train`: runs the training loop with a progress bar, and stops
//! cleanly on Ctrl-C.

use std::io::Write;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context;
use delaylab::scenario::{self, Job, ScenarioKind};
use delaylab::train::{Outcome, TrainEvent, TrainObserver, TrainOptions, TrainSummary, Trainer};
use indicatif::{ProgressBar, ProgressStyle};

use crate::cli::TrainArgs;

pub fn run(args: TrainArgs, out: &mut impl Write) -> anyhow::Result<()> {
    let options = TrainOptions {
        device: args.device.parse().context("--device")?,
        save_replay: !args.no_replay,
        fresh_replay: args.fresh_replay,
    };
    let stop = stop_on_ctrl_c()?;
    if let Some(dir) = &args.resume {
        let mut trainer = Trainer::resume(dir, options).with_context(|| format!("cannot resume {}", dir.display()))?;
        let summary = train_one(&mut trainer, &args, &stop)?;
        return Ok(report(out, &trainer, &summary)?);
    }
    let path = args
        .scenario
        .as_ref()
        .expect("clap requires a scenario without --resume");
    let scenario = scenario::load(path)?;
    anyhow::ensure!(
        scenario.kind != ScenarioKind::Eval,
        "{} is an evaluation scenario: run it with `delaylab eval`",
        path.display()
    );
    let runs: Vec<_> = match args.run_index {
        Some(i) => vec![scenario.runs.get(i).with_context(|| {
            format!(
                "--run-index {i}: the scenario has {} runs (0 to {})",
                scenario.runs.len(),
                scenario.runs.len().saturating_sub(1)
            )
        })?],
        None => scenario.runs.iter().collect(),
    };
    for run in runs {
        debug_assert!(matches!(run.job, Job::Train(_)));
        let mut trainer = Trainer::new(run, Some(path), &scenario.name, options.clone())?;
        let summary = train_one(&mut trainer, &args, &stop)?;
        // A reader that went away (`| head`) stops the printing, not the
        // training: the next runs go on.
        match report(out, &trainer, &summary) {
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {}
            other => other?,
        }
        if summary.outcome == Outcome::Stopped {
            break;
        }
    }
    Ok(())
}

/// A flag that the first Ctrl-C, SIGTERM or SIGHUP sets (the loop then saves
/// and stops; the `termination` feature of ctrlc catches all three); a
/// second Ctrl-C quits at once.
fn stop_on_ctrl_c() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    ctrlc::set_handler(move || {
        // Never eprintln!: it panics when standard error is gone.
        let mut stderr = std::io::stderr();
        if flag.swap(true, Ordering::SeqCst) {
            let _ = writeln!(stderr, "\ninterrupted again: quitting without a checkpoint");
            std::process::exit(130);
        }
        let _ = writeln!(
            stderr,
            "\nstopping (Ctrl-C or a termination signal): saving a checkpoint first; a second one quits at once"
        );
    })
    .context("cannot install the Ctrl-C handler")?;
    Ok(stop)
}

fn train_one(trainer: &mut Trainer, args: &TrainArgs, stop: &AtomicBool) -> anyhow::Result<TrainSummary> {
    let meta = trainer.meta();
    let header = format!(
        "training {} on {} ({} preset, {} strategy), run directory {}",
        meta.name,
        meta.task,
        meta.preset,
        meta.strategy.name(),
        trainer.run_dir().display()
    );
    let mut observer = BarObserver::new(meta.train.env_steps, meta.env_steps, args.quiet);
    observer.line(&header);
    Ok(trainer.run(&mut observer, stop)?)
}

fn report(out: &mut impl Write, trainer: &Trainer, summary: &TrainSummary) -> std::io::Result<()> {
    let verb = match summary.outcome {
        Outcome::Finished => "finished",
        Outcome::Stopped => "stopped",
    };
    write!(
        out,
        "{verb}: {} env steps, {} updates, {:.0} s",
        summary.env_steps, summary.updates, summary.wall_seconds
    )?;
    if let Some(e) = &summary.last_eval {
        write!(
            out,
            "; evaluation return {:.1} +- {:.1} over {} episodes",
            e.mean_return, e.std_return, e.episodes
        )?;
    }
    writeln!(out, "\ntime: {}", summary.time)?;
    if let Some(peak) = delaylab::learner::memory::peak_resident_bytes() {
        writeln!(
            out,
            "memory: {} at the most (resident, this process so far)",
            delaylab::learner::memory::gib(peak)
        )?;
    }
    writeln!(out, "checkpoint: {}", summary.checkpoint.display())?;
    if summary.outcome == Outcome::Stopped {
        writeln!(
            out,
            "continue with: delaylab train --resume {}",
            trainer.run_dir().display()
        )?;
    }
    out.flush()?;
    Ok(())
}

/// Draws the indicatif bar (on stderr, hidden when it is not a terminal).
/// A standard error that goes away (`2>&1 | head`, a dead `tee`, a dropped
/// ssh session) ends the printing, never the training: it once panicked in
/// `eprintln!` and lost the run's last stretch.
struct BarObserver {
    bar: ProgressBar,
    quiet: bool,
    status: String,
    /// Standard error could not be written: print nothing more.
    silent: bool,
}

impl BarObserver {
    fn new(total: u64, done: u64, quiet: bool) -> Self {
        let bar = if quiet {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(total)
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} {elapsed_precise} [{wide_bar}] {human_pos}/{human_len} steps, {per_sec}, ETA {eta}\n  {msg}",
            )
            .expect("a valid template")
            .progress_chars("=> "),
        );
        bar.set_position(done);
        bar.enable_steady_tick(Duration::from_millis(200));
        Self {
            bar,
            quiet,
            status: String::new(),
            silent: false,
        }
    }

    fn line(&mut self, text: &str) {
        if self.silent {
            return;
        }
        let written = self.bar.suspend(|| writeln!(std::io::stderr(), "{text}"));
        if written.is_err() {
            self.silent = true;
            self.bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
        }
    }
}

impl TrainObserver for BarObserver {
    fn event(&mut self, event: TrainEvent<'_>) {
        match event {
            TrainEvent::Progress(p) => {
                self.bar.set_position(p.env_steps);
                let mut status = if p.prefilling {
                    "collecting random experience".to_string()
                } else {
                    format!("{} updates", p.updates)
                };
                if let Some(e) = &p.last_eval {
                    status.push_str(&format!(", eval return {:.1}", e.mean_return));
                }
                if let Some(r) = p.train_return {
                    status.push_str(&format!(", train return {r:.1}"));
                }
                if let Some(loss) = p
                    .metrics
                    .as_ref()
                    .and_then(|m| delaylab::learner::metric(m, "world_model_loss"))
                {
                    status.push_str(&format!(", model loss {loss:.3}"));
                }
                if status != self.status {
                    self.bar.set_message(status.clone());
                    self.status = status;
                }
            }
            TrainEvent::Evaluated(e) => self.line(&format!(
                "step {:>9}: evaluation return {:.1} +- {:.1} ({} episodes)",
                e.env_steps, e.mean_return, e.std_return, e.episodes
            )),
            TrainEvent::Checkpointed(dir) => {
                if self.quiet {
                    self.line(&format!("checkpoint saved: {}", dir.display()));
                }
            }
            TrainEvent::Note(text) => self.line(&format!("note: {text}")),
        }
    }
}

impl Drop for BarObserver {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}
