//! The live session and the background sessions together, and the commands
//! carried out over them.

use std::fmt::Write as _;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use crate::acting::ActMode;
use crate::command::{COMMANDS, Command, ImagineMode};
use crate::delay::DelaySpec;
use crate::eval::{EvalEvent, EvalRequest, EvalRunsError, evaluate_checkpoint, evaluate_runs};
use crate::model::device::DeviceKind;
use crate::strategy::Strategy;
use crate::train::TrainOptions;

use super::*;

/// The live session and the background sessions together: what a REPL or
/// a TUI steers.
pub struct Workspace {
    pub live: Live,
    pub jobs: Vec<BackgroundJob>,
    device: DeviceKind,
    stopper: Stopper,
}

/// What a command produced.
#[derive(Debug, PartialEq)]
pub enum Reply {
    Text(String),
    Quit,
}

impl Workspace {
    pub fn new(device: DeviceKind) -> Result<Self, SessionError> {
        Ok(Self {
            live: Live::new(device)?,
            jobs: Vec::new(),
            device,
            stopper: Stopper::default(),
        })
    }

    /// A handle that stops every background session, for a signal handler.
    pub fn stopper(&self) -> Stopper {
        self.stopper.clone()
    }

    fn spawn(
        &mut self,
        label: String,
        work: impl FnOnce(&AtomicBool, &Arc<Mutex<JobStatus>>) -> JobState + Send + 'static,
    ) -> usize {
        let id = self.jobs.len() + 1;
        let status = Arc::new(Mutex::new(JobStatus::starting()));
        let stop = Arc::new(AtomicBool::new(false));
        self.stopper.register(&stop, &status);
        let (thread_status, thread_stop) = (status.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            let end = work(&thread_stop, &thread_status);
            BackgroundJob::set(&thread_status, end);
        });
        self.jobs.push(BackgroundJob {
            id,
            label,
            status,
            stop,
            handle: Some(handle),
        });
        id
    }

    /// Copies of every background session's state.
    pub fn job_views(&self) -> Vec<JobView> {
        self.jobs.iter().map(BackgroundJob::view).collect()
    }

    fn job(&mut self, id: usize) -> Result<&mut BackgroundJob, SessionError> {
        let count = self.jobs.len();
        self.jobs
            .iter_mut()
            .find(|j| j.id == id)
            .ok_or_else(|| usage(format!("no session {id}: there are {count} (see `sessions`)")))
    }

    /// Carries out one command.
    pub fn execute(&mut self, command: Command) -> Result<Reply, SessionError> {
        let text = match command {
            Command::Load(dir) => {
                let meta = self.live.load(&dir)?;
                describe_meta(meta)
            }
            Command::Delay(d) => {
                self.live.set_delay(d)?;
                format!("delay {d}")
            }
            Command::DelayBy(change) => {
                let d = (self.live.delay as i64).saturating_add(change).max(0) as usize;
                self.live.set_delay(d)?;
                format!("delay {d}")
            }
            Command::Strategy(s) => {
                self.live.set_strategy(s)?;
                format!("strategy {} (a new episode)", s.name())
            }
            Command::NextStrategy => {
                let loaded = self.live.require()?;
                let current = self.live.strategy.unwrap_or(loaded.meta.strategy);
                let start = Strategy::ALL.iter().position(|&s| s == current).unwrap_or(0);
                let next = (1..=Strategy::ALL.len())
                    .map(|i| Strategy::ALL[(start + i) % Strategy::ALL.len()])
                    .find(|&s| loaded.meta.strategy.can_act_as(s).is_ok())
                    .unwrap_or(current);
                self.live.set_strategy(next)?;
                format!("strategy {} (a new episode)", next.name())
            }
            Command::Mode(m) => {
                self.live.set_mode(m);
                format!("mode {m:?}").to_lowercase()
            }
            Command::ToggleMode => {
                let m = match self.live.mode {
                    ActMode::Sample => ActMode::Mean,
                    ActMode::Mean => ActMode::Sample,
                };
                self.live.set_mode(m);
                format!("mode {m:?}").to_lowercase()
            }
            Command::Reset(seed) => {
                self.live.reset(seed)?;
                format!("new episode (seed {})", self.live.seed)
            }
            Command::Step(n) => describe_snapshot(&self.live.step(n)?),
            Command::Run(n) => {
                let returns = self.live.run(n)?;
                let (mean, std) = crate::episode::mean_std(&returns);
                format!(
                    "{n} episodes: {} (mean {mean:.1} +- {std:.1})",
                    returns.iter().map(|r| format!("{r:.1}")).collect::<Vec<_>>().join(", ")
                )
            }
            Command::Show => self.show(),
            Command::Eval { episodes, delays } => {
                let loaded = self.live.require()?;
                let dir = loaded.dir.clone();
                let delays = delays.unwrap_or_else(|| vec![DelaySpec::Constant(self.live.delay)]);
                let labels: Vec<String> = delays.iter().map(DelaySpec::label).collect();
                let request = EvalRequest {
                    delay: DelaySpec::Constant(0),
                    strategy: self.live.strategy,
                    observability: None,
                    episodes: episodes.unwrap_or(10),
                    mode: self.live.mode,
                    seed: 0,
                    device: self.device,
                };
                let label = format!("eval {} at delay {}", dir.display(), labels.join(", "));
                let id = self.spawn(label, move |stop, status| {
                    let mut results = Vec::new();
                    for (i, delay) in delays.into_iter().enumerate() {
                        if stop.load(std::sync::atomic::Ordering::SeqCst) {
                            return JobState::Cancelled(format!("stopped after {i} of {} delays", labels.len()));
                        }
                        status.lock().expect("not poisoned").steps = Some((i as u64, labels.len() as u64));
                        let request = EvalRequest {
                            delay: match delay.load(std::path::Path::new(".")) {
                                Ok(d) => d,
                                Err(e) => return JobState::Failed(e.to_string()),
                            },
                            ..request.clone()
                        };
                        match evaluate_checkpoint(&dir, &request) {
                            Ok(r) => {
                                status
                                    .lock()
                                    .expect("not poisoned")
                                    .curve
                                    .push((i as u64 + 1, r.mean_return));
                                results.push(r);
                            }
                            Err(e) => return JobState::Failed(e.to_string()),
                        }
                    }
                    match results.as_slice() {
                        [r] => JobState::Finished(format!(
                            "return {:.1} +- {:.1} over {} episodes",
                            r.mean_return,
                            r.std_return,
                            r.returns.len()
                        )),
                        _ => JobState::Finished(format!(
                            "{} evaluations\n{}",
                            results.len(),
                            crate::eval::format_table(&results).trim_end()
                        )),
                    }
                });
                format!("session {id}: evaluating")
            }
            Command::EvalScenario(path) => {
                let scenario = crate::scenario::load(&path)?;
                if scenario.kind != crate::scenario::ScenarioKind::Eval {
                    return Err(usage(format!(
                        "{} is a {} scenario: `train` it",
                        path.display(),
                        scenario.kind.name()
                    )));
                }
                let device = self.device;
                let label = format!("eval {}", path.display());
                let id = self.spawn(label, move |stop, status| {
                    let started = std::time::Instant::now();
                    let outcome = evaluate_runs(&scenario.runs, None, device, stop, |event| match event {
                        EvalEvent::Starting { index, total, .. } => {
                            let mut s = status.lock().expect("not poisoned");
                            s.steps = Some((index as u64, total as u64));
                            s.wall_seconds = started.elapsed().as_secs_f64();
                            s.state = JobState::Running(format!("evaluation {}/{total}", index + 1));
                        }
                        EvalEvent::Done { index, result: r } => {
                            status
                                .lock()
                                .expect("not poisoned")
                                .curve
                                .push((index as u64 + 1, r.mean_return));
                        }
                    });
                    match outcome {
                        // The whole table: the TUI shows it on the session's
                        // panel, the REPL's `wait` prints it.
                        Ok(results) => JobState::Finished(format!(
                            "{} evaluations\n{}",
                            results.len(),
                            crate::eval::format_table(&results).trim_end()
                        )),
                        Err(stopped @ EvalRunsError::Stopped { .. }) => JobState::Cancelled(stopped.to_string()),
                        Err(EvalRunsError::Run { index, source, .. }) => {
                            JobState::Failed(format!("run {index}: {source}"))
                        }
                        Err(other) => JobState::Failed(other.to_string()),
                    }
                });
                format!("session {id}: evaluating")
            }
            Command::Train(path) => {
                let scenario = crate::scenario::load(&path)?;
                if scenario.kind == crate::scenario::ScenarioKind::Eval {
                    return Err(usage(format!("{} is an evaluation scenario", path.display())));
                }
                let options = TrainOptions {
                    device: self.device,
                    ..TrainOptions::default()
                };
                let label = format!("train {}", path.display());
                let id = self.spawn(label, move |stop, status| {
                    train_scenario(&scenario, &path, &options, stop, status)
                });
                format!("session {id}: training")
            }
            Command::Sessions => {
                if self.jobs.is_empty() {
                    "no sessions".to_string()
                } else {
                    self.jobs
                        .iter()
                        .map(|j| format!("{:>3}  {:<40} {}", j.id, j.label, j.state()))
                        .collect::<Vec<_>>()
                        .join("\n")
                }
            }
            Command::Wait(id) => {
                let ids: Vec<usize> = match id {
                    Some(id) => vec![self.job(id)?.id],
                    None => self.jobs.iter().map(|j| j.id).collect(),
                };
                let mut lines = Vec::new();
                for id in ids {
                    let job = self.job(id)?;
                    job.wait();
                    lines.push(format!("session {id}: {}", job.state()));
                }
                lines.join("\n")
            }
            Command::Cancel(id) => {
                let job = self.job(id)?;
                job.cancel();
                job.wait();
                format!("session {id}: {}", job.state())
            }
            Command::ToggleImagine(toggled) => {
                let now = self.live.imagine;
                let mode = match toggled {
                    ImagineMode::Freeze if now == ImagineMode::Freeze => ImagineMode::Follow,
                    ImagineMode::Freeze => ImagineMode::Freeze,
                    _ if now == ImagineMode::Off => ImagineMode::Follow,
                    _ => ImagineMode::Off,
                };
                return self.execute(Command::Imagine(mode));
            }
            Command::Imagine(mode) => {
                self.live.set_imagine(mode);
                match &self.live.trace {
                    Some(trace) => describe_trace(trace),
                    None if mode == ImagineMode::Off => "imagination off".to_string(),
                    None => match self.live.loaded() {
                        Some(loaded) if !loaded.meta.strategy.has_world_model() => format!(
                            "{} is model-free: it has no world model to imagine with",
                            loaded.meta.strategy.title()
                        ),
                        _ => no_checkpoint().to_string(),
                    },
                }
            }
            Command::Help => COMMANDS
                .iter()
                .map(|(_, text)| format!("  {text}"))
                .collect::<Vec<_>>()
                .join("\n"),
            Command::Quit => {
                for job in &mut self.jobs {
                    job.cancel();
                    job.wait();
                }
                return Ok(Reply::Quit);
            }
        };
        Ok(Reply::Text(text))
    }

    fn show(&self) -> String {
        let mut out = String::new();
        match self.live.loaded() {
            Some(loaded) => out.push_str(&describe_meta(&loaded.meta)),
            None => out.push_str("no checkpoint loaded (`load DIR`)"),
        }
        let _ = write!(
            out,
            "\nlive: delay {}, strategy {}, mode {:?}\n",
            self.live.delay,
            self.live.strategy.map_or("-", Strategy::name),
            self.live.mode
        );
        if self.live.loaded().is_some() {
            out.push_str(&describe_snapshot(&self.live.snapshot()));
        }
        out
    }
}

/// Trains a scenario's runs one after the other, as `delaylab study` does:
/// finished runs are skipped, interrupted ones resumed, and a run trained
/// with other settings than the scenario's now is left alone (named, with
/// `delaylab study --accept-changed` as the way to take it as it stands).
/// Stopped, it says which run's checkpoint was kept and how to go on.
fn train_scenario(
    scenario: &crate::scenario::Scenario,
    path: &std::path::Path,
    options: &TrainOptions,
    stop: &AtomicBool,
    status: &Arc<Mutex<JobStatus>>,
) -> JobState {
    use crate::train::{Opened, RunState, open_run, run_state};
    let count = scenario.runs.len();
    let (mut trained, mut skipped) = (0, Vec::new());
    for (i, run) in scenario.runs.iter().enumerate() {
        if let RunState::Changed { changes } = run_state(run, false) {
            skipped.push(format!(
                "run {} trained with other settings ({})",
                run.index,
                changes.join("; ")
            ));
            continue;
        }
        let mut trainer = match open_run(run, path, &scenario.name, options) {
            Ok(Opened::Trainer(trainer)) => trainer,
            Ok(Opened::Skipped(why)) => {
                if why != "finished" {
                    skipped.push(format!("run {}: {why}", run.index));
                }
                continue;
            }
            Err(e) => return JobState::Failed(format!("run {}: {e}", run.index)),
        };
        let mut progress = JobProgress {
            status: status.clone(),
            run: (i, count),
        };
        match trainer.run(&mut progress, stop) {
            Ok(s) if s.outcome == crate::train::Outcome::Stopped => {
                return JobState::Cancelled(format!(
                    "stopped at step {} of run {}, its checkpoint kept in {}; continue with `delaylab study {}` \
                     (or Enter on the scenario in the TUI)",
                    s.env_steps,
                    run.index,
                    s.checkpoint.display(),
                    path.display()
                ));
            }
            Ok(_) => trained += 1,
            Err(e) => return JobState::Failed(format!("run {}: {e}", run.index)),
        }
    }
    let mut text = format!(
        "{trained} of {count} runs trained, {} already finished",
        count - trained - skipped.len()
    );
    if !skipped.is_empty() {
        text.push_str(&format!(
            "; left alone: {} (`delaylab study {} --accept-changed` takes changed runs as they stand)",
            skipped.join("; "),
            path.display()
        ));
    }
    JobState::Finished(text)
}
