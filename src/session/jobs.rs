//! Background sessions: training or evaluation on a thread of its own,
//! reporting its status through a mutex.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use crate::train::{TrainEvent, TrainObserver};

/// The state of a background session.
#[derive(Clone, Debug, PartialEq)]
pub enum JobState {
    Running(String),
    Finished(String),
    Failed(String),
    Cancelled(String),
}

/// What a background session has reported so far.
#[derive(Clone, Debug, PartialEq)]
pub struct JobStatus {
    pub state: JobState,
    /// Environment steps done and in all (training).
    pub steps: Option<(u64, u64)>,
    pub updates: u64,
    pub wall_seconds: f64,
    /// The learning curve: (env steps, mean evaluation return).
    pub curve: Vec<(u64, f64)>,
    /// (env steps, world model loss, actor loss, critic loss), one per report.
    pub losses: Vec<(u64, f32, f32, f32)>,
}

impl JobStatus {
    pub(super) fn starting() -> Self {
        Self {
            state: JobState::Running("starting".into()),
            steps: None,
            updates: 0,
            wall_seconds: 0.0,
            curve: Vec::new(),
            losses: Vec::new(),
        }
    }

    /// Environment steps per second so far.
    pub fn steps_per_second(&self) -> Option<f64> {
        let (done, _) = self.steps?;
        (self.wall_seconds > 0.0).then(|| done as f64 / self.wall_seconds)
    }

    /// Seconds left at the rate so far.
    pub fn eta_seconds(&self) -> Option<f64> {
        let (done, total) = self.steps?;
        let rate = self.steps_per_second()?;
        (rate > 0.0 && done <= total).then(|| (total - done) as f64 / rate)
    }

    /// The fraction done, where known.
    pub fn fraction(&self) -> Option<f64> {
        let (done, total) = self.steps?;
        (total > 0).then(|| (done as f64 / total as f64).min(1.0))
    }
}

impl std::fmt::Display for JobState {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JobState::Running(t) => write!(f, "running: {t}"),
            JobState::Finished(t) => write!(f, "done: {t}"),
            JobState::Failed(t) => write!(f, "failed: {t}"),
            JobState::Cancelled(t) => write!(f, "cancelled: {t}"),
        }
    }
}

/// Every background session's stop flag and state, shared: what a signal
/// handler (which cannot reach the workspace) needs to stop them all as
/// `quit` does and wait for them to save.
#[derive(Clone, Default)]
pub struct Stopper(Arc<Mutex<Vec<Registered>>>);

/// A session's stop flag and state.
type Registered = (Arc<AtomicBool>, Arc<Mutex<JobStatus>>);

impl Stopper {
    pub(super) fn register(&self, stop: &Arc<AtomicBool>, status: &Arc<Mutex<JobStatus>>) {
        if let Ok(mut jobs) = self.0.lock() {
            jobs.push((stop.clone(), status.clone()));
        }
    }

    /// Asks every session to stop (a training run saves a checkpoint
    /// first) and waits up to `timeout` for all to end.
    pub fn stop_all_and_wait(&self, timeout: std::time::Duration) {
        let jobs = self.0.lock().map(|j| j.clone()).unwrap_or_default();
        for (stop, _) in &jobs {
            stop.store(true, Ordering::SeqCst);
        }
        let deadline = std::time::Instant::now() + timeout;
        while std::time::Instant::now() < deadline
            && jobs
                .iter()
                .any(|(_, s)| s.lock().is_ok_and(|s| matches!(s.state, JobState::Running(_))))
        {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

/// A background session.
pub struct BackgroundJob {
    pub id: usize,
    pub label: String,
    pub(super) status: Arc<Mutex<JobStatus>>,
    pub(super) stop: Arc<AtomicBool>,
    pub(super) handle: Option<JoinHandle<()>>,
}

/// A copy of a background session's state, for showing it.
#[derive(Clone, Debug, PartialEq)]
pub struct JobView {
    pub id: usize,
    pub label: String,
    pub status: JobStatus,
}

impl BackgroundJob {
    pub fn state(&self) -> JobState {
        self.status().state
    }

    pub fn status(&self) -> JobStatus {
        self.status.lock().expect("not poisoned").clone()
    }

    pub fn view(&self) -> JobView {
        JobView {
            id: self.id,
            label: self.label.clone(),
            status: self.status(),
        }
    }

    pub(super) fn set(status: &Arc<Mutex<JobStatus>>, value: JobState) {
        status.lock().expect("not poisoned").state = value;
    }

    /// Asks the job to stop (a training run saves a checkpoint first).
    pub fn cancel(&self) {
        self.stop.store(true, Ordering::SeqCst);
    }

    /// Waits until the job has ended.
    pub fn wait(&mut self) {
        if let Some(handle) = self.handle.take() {
            let _ = handle.join();
        }
    }
}

pub(super) struct JobProgress {
    pub(super) status: Arc<Mutex<JobStatus>>,
    /// The run's place among the scenario's runs, and their number.
    pub(super) run: (usize, usize),
}

impl TrainObserver for JobProgress {
    fn event(&mut self, event: TrainEvent<'_>) {
        let mut status = self.status.lock().expect("not poisoned");
        match event {
            TrainEvent::Progress(p) => {
                let eval = p
                    .last_eval
                    .as_ref()
                    .map_or_else(String::new, |e| format!(", eval {:.1}", e.mean_return));
                let run = if self.run.1 > 1 {
                    format!("run {}/{}: ", self.run.0 + 1, self.run.1)
                } else {
                    String::new()
                };
                let phase = if p.prefilling { " (prefill)" } else { "" };
                status.state = JobState::Running(format!(
                    "{run}{}/{} steps{phase}, {} updates{eval}",
                    p.env_steps, p.total_steps, p.updates
                ));
                status.steps = Some((p.env_steps, p.total_steps));
                status.updates = p.updates;
                status.wall_seconds = p.wall_seconds;
                if let Some(m) = &p.metrics {
                    let value = |name| crate::learner::metric(m, name).unwrap_or(f32::NAN);
                    status.losses.push((
                        p.env_steps,
                        value("world_model_loss"),
                        value("actor_loss"),
                        value("critic_loss"),
                    ));
                }
            }
            TrainEvent::Evaluated(e) => status.curve.push((e.env_steps, e.mean_return)),
            TrainEvent::Checkpointed(_) | TrainEvent::Note(_) => {}
        }
    }
}
