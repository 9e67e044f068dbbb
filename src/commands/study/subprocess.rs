//! `delaylab study --jobs N` with N > 1: each run in a process of its own.
//!
//! burn's CPU backends draw their random numbers from one generator per
//! process, so two runs trained on threads of one process interleave their
//! draws and neither can be rerun on its own. A process per run keeps each
//! run's stream to itself: a run trained beside others is the same run as
//! `delaylab study FILE --run-index I` trained alone with the same thread
//! count.
//!
//! The child is `delaylab study FILE --run-index I --child`. It reports on
//! standard output, one [`Line`] per line, and stops (saving a checkpoint,
//! as on Ctrl-C) when its standard input closes: that is how the parent
//! passes a Ctrl-C on, and a child whose parent died stops the same way.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::Context;
use delaylab::scenario::{self, Run};
use delaylab::train::{Outcome, TrainEvent, TrainObserver, TrainOptions};

use crate::cli::StudyArgs;

/// One line of a child's report to its parent.
#[derive(Clone, Debug, PartialEq)]
pub enum Line {
    Progress {
        env_steps: u64,
        total: u64,
    },
    Evaluated {
        mean_return: f64,
    },
    Note(String),
    /// The run reached its budget; the line the study prints for it.
    Finished(String),
    /// The run saved a checkpoint and stopped early.
    Stopped,
    /// Another process holds the run or has finished it: why.
    Skipped(String),
}

impl Line {
    pub fn encode(&self) -> String {
        let one_line = |text: &str| text.replace(['\n', '\r'], " ");
        match self {
            Line::Progress { env_steps, total } => format!("progress {env_steps} {total}"),
            // f64's Display writes the shortest text that parses back to it.
            Line::Evaluated { mean_return } => format!("eval {mean_return}"),
            Line::Note(text) => format!("note {}", one_line(text)),
            Line::Finished(summary) => format!("finished {}", one_line(summary)),
            Line::Stopped => "stopped".to_string(),
            Line::Skipped(why) => format!("skipped {}", one_line(why)),
        }
    }

    pub fn parse(text: &str) -> Option<Line> {
        let (word, rest) = text.split_once(' ').unwrap_or((text, ""));
        match word {
            "progress" => {
                let (done, total) = rest.split_once(' ')?;
                Some(Line::Progress {
                    env_steps: done.parse().ok()?,
                    total: total.parse().ok()?,
                })
            }
            "eval" => Some(Line::Evaluated {
                mean_return: rest.parse().ok()?,
            }),
            "note" => Some(Line::Note(rest.to_string())),
            "finished" => Some(Line::Finished(rest.to_string())),
            "stopped" if rest.is_empty() => Some(Line::Stopped),
            "skipped" => Some(Line::Skipped(rest.to_string())),
            _ => None,
        }
    }
}

/// The standard inputs of the running children, by process id: dropping
/// one closes it, which asks that child to stop.
#[derive(Clone, Default)]
pub struct Children(Arc<Mutex<HashMap<u32, ChildStdin>>>);

impl Children {
    fn lock(&self) -> MutexGuard<'_, HashMap<u32, ChildStdin>> {
        // A panic elsewhere must not keep Ctrl-C from reaching the children.
        self.0.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    fn add(&self, id: u32, stdin: ChildStdin) {
        self.lock().insert(id, stdin);
    }

    fn remove(&self, id: u32) {
        self.lock().remove(&id);
    }

    /// Asks every running child to save a checkpoint and stop.
    pub fn stop_all(&self) {
        self.lock().clear();
    }
}

/// What the parent does with a child's report.
pub trait ChildObserver {
    fn progress(&mut self, env_steps: u64, total: u64);
    fn evaluated(&mut self, mean_return: f64);
    fn note(&mut self, text: &str);
}

/// Trains `run` in a child process with `threads` rayon threads (None:
/// whatever RAYON_NUM_THREADS says) and waits for it.
pub fn train_in_child(
    run: &Run,
    args: &StudyArgs,
    threads: Option<usize>,
    children: &Children,
    stop: &AtomicBool,
    observer: &mut dyn ChildObserver,
) -> anyhow::Result<super::Ended> {
    let mut command = Command::new(this_program()?);
    command.arg("study").arg(&args.scenario).args([
        "--run-index",
        &run.index.to_string(),
        "--device",
        &args.device,
        "--child",
    ]);
    if args.no_replay {
        command.arg("--no-replay");
    }
    // The runs of one study are trained with the one configuration it
    // started with: a child refuses the file if it was edited since.
    if let Some(crc) = args.scenario_crc {
        command.args(["--scenario-crc", &crc.to_string()]);
    }
    if let Some(threads) = threads {
        command.env("RAYON_NUM_THREADS", threads.to_string());
    }
    command
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = command.spawn().map_err(CannotStart)?;
    let id = child.id();
    children.add(id, child.stdin.take().expect("stdin is piped"));
    // A Ctrl-C that came between the spawn and the add found nothing to close.
    if stop.load(Ordering::SeqCst) {
        children.remove(id);
    }
    let mut stderr = child.stderr.take().expect("stderr is piped");
    let errors = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let mut outcome = None;
    for line in BufReader::new(child.stdout.take().expect("stdout is piped")).lines() {
        let Ok(line) = line else { break };
        match Line::parse(&line) {
            Some(Line::Progress { env_steps, total }) => observer.progress(env_steps, total),
            Some(Line::Evaluated { mean_return }) => observer.evaluated(mean_return),
            Some(Line::Note(text)) => observer.note(&text),
            Some(Line::Finished(summary)) => outcome = Some(super::Ended::Finished(summary)),
            Some(Line::Stopped) => outcome = Some(super::Ended::Stopped),
            Some(Line::Skipped(why)) => outcome = Some(super::Ended::Skipped(why)),
            // Not the protocol: show it rather than lose it.
            None => observer.note(&line),
        }
    }
    let status = child.wait().context("waiting for the run's process")?;
    children.remove(id);
    let errors = errors.join().unwrap_or_default();
    match outcome {
        Some(outcome) if status.success() => Ok(outcome),
        _ => {
            let errors = errors.trim();
            let separator = if errors.is_empty() { "" } else { ": " };
            anyhow::bail!("its process ended ({status}){separator}{errors}")
        }
    }
}

/// A run's process could not be started: no later run could be either, so
/// the study stops taking runs (the running ones go on).
#[derive(Debug, thiserror::Error)]
#[error("cannot start the run's process: {0}")]
pub struct CannotStart(std::io::Error);

/// The program a run's process starts: this very build. On Linux that is
/// `/proc/self/exe`, the running binary even when its file has been
/// replaced (a rebuild in the middle of a study) or deleted since: the
/// child then is the parent's build, as a run trained in the parent's
/// process would be. Elsewhere, the file this program was started from.
fn this_program() -> anyhow::Result<std::path::PathBuf> {
    let proc_exe = std::path::Path::new("/proc/self/exe");
    if cfg!(target_os = "linux") && proc_exe.exists() {
        return Ok(proc_exe.to_path_buf());
    }
    std::env::current_exe().context("cannot find this program to start the run's process")
}

/// The child's side: trains `run` (None: it is finished already), reporting
/// to `out` in [`Line`]s, until the budget is spent or standard input closes.
pub fn run_child(
    run: Option<&Run>,
    scenario: &scenario::Scenario,
    path: &std::path::Path,
    options: &TrainOptions,
    out: &mut impl Write,
) -> anyhow::Result<()> {
    let Some(run) = run else {
        // Another study finished it since the parent looked.
        let why = "skipped: finished by another process".to_string();
        writeln!(out, "{}", Line::Skipped(why).encode())?;
        return Ok(out.flush()?);
    };
    let stop = Arc::new(AtomicBool::new(false));
    // Ctrl-C at a terminal reaches the whole process group, this child too,
    // and the parent closes standard input on it as well: the one Ctrl-C
    // then stops the run twice over. Only a second signal quits at once, so
    // signals are counted apart from the stop (which the closed input may
    // have set first).
    let flag = stop.clone();
    let signals = std::sync::atomic::AtomicUsize::new(0);
    ctrlc::set_handler(move || {
        if signals.fetch_add(1, Ordering::SeqCst) > 0 {
            std::process::exit(130);
        }
        flag.store(true, Ordering::SeqCst);
    })
    .context("cannot install the Ctrl-C handler")?;
    let flag = stop.clone();
    std::thread::spawn(move || {
        let _ = std::io::copy(&mut std::io::stdin().lock(), &mut std::io::sink());
        flag.store(true, Ordering::SeqCst);
    });
    let mut trainer = match super::trainer_for(run, scenario, path, options)? {
        Ok(trainer) => trainer,
        Err(why) => {
            writeln!(out, "{}", Line::Skipped(why).encode())?;
            return Ok(out.flush()?);
        }
    };
    let mut reporter = LineReporter {
        out,
        last_progress: None,
    };
    let summary = trainer.run(&mut reporter, &stop)?;
    let last = match summary.outcome {
        Outcome::Finished => Line::Finished(super::summary_line(run, &summary)),
        Outcome::Stopped => Line::Stopped,
    };
    reporter.send(&last);
    Ok(())
}

/// How often a child reports its step count.
const PROGRESS_EVERY: Duration = Duration::from_millis(200);

struct LineReporter<'a, W: Write> {
    out: &'a mut W,
    last_progress: Option<Instant>,
}

impl<W: Write> LineReporter<'_, W> {
    /// A parent that has gone cannot read; the closed standard input stops
    /// the run, so a failed write needs nothing more.
    fn send(&mut self, line: &Line) {
        let _ = writeln!(self.out, "{}", line.encode()).and_then(|()| self.out.flush());
    }
}

impl<W: Write> TrainObserver for LineReporter<'_, W> {
    fn event(&mut self, event: TrainEvent<'_>) {
        match event {
            TrainEvent::Progress(p) => {
                let due = self.last_progress.is_none_or(|t| t.elapsed() >= PROGRESS_EVERY);
                if due || p.env_steps >= p.total_steps {
                    self.last_progress = Some(Instant::now());
                    self.send(&Line::Progress {
                        env_steps: p.env_steps,
                        total: p.total_steps,
                    });
                }
            }
            TrainEvent::Evaluated(e) => self.send(&Line::Evaluated {
                mean_return: e.mean_return,
            }),
            TrainEvent::Note(text) => self.send(&Line::Note(text.to_string())),
            TrainEvent::Checkpointed(_) => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_survive_the_round_trip() {
        let lines = [
            Line::Progress {
                env_steps: 1200,
                total: 8000,
            },
            Line::Evaluated {
                mean_return: -181.234_567_890_123_4,
            },
            Line::Evaluated { mean_return: f64::NAN },
            Line::Note("resumed at step 2000".to_string()),
            Line::Finished("run 3: 8000 env steps, evaluation return -682.1 (runs/x)".to_string()),
            Line::Stopped,
            Line::Skipped("skipped: in use by process 12 on host h".to_string()),
        ];
        for line in lines {
            let parsed = Line::parse(&line.encode()).unwrap();
            match (&line, &parsed) {
                (Line::Evaluated { mean_return: a }, Line::Evaluated { mean_return: b }) if a.is_nan() => {
                    assert!(b.is_nan());
                }
                _ => assert_eq!(parsed, line),
            }
        }
    }

    #[test]
    fn notes_become_one_line_and_other_text_is_not_a_line() {
        let encoded = Line::Note("two\nlines".to_string()).encode();
        assert_eq!(encoded, "note two lines");
        for text in [
            "",
            "progress 1",
            "progress a b",
            "eval x",
            "stopped now",
            "Error: no such file",
        ] {
            assert_eq!(Line::parse(text), None, "{text:?}");
        }
    }
}
