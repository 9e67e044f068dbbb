//! Sessions: the live rollout a person steers (load a checkpoint, change
//! the delay and the strategy while it runs, step), and background jobs
//! (training, evaluation) on worker threads that report their state. The
//! REPL and the TUI drive the same [`Workspace`] with the same commands
//! ([`crate::command`]); neither computes anything itself.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use burn::tensor::Device;

use crate::agent::AgentNets;
use crate::agent::policy::{ActMode, Policy};
use crate::agent::probe::{LatentProbe, LatentTrace};
use crate::checkpoint::{self, CheckpointMeta};
use crate::command::{COMMANDS, Command, ImagineMode};
use crate::delay::{DelaySampler, DelaySpec, agent_env};
use crate::env::Segment;
use crate::episode::{AgentEnv, Chooser, Inputs, step_all};
use crate::eval::{EvalRequest, evaluate_checkpoint};
use crate::model::device::DeviceKind;
use crate::strategy::Strategy;
use crate::train::{CHECKPOINT_DIR, TrainEvent, TrainObserver, TrainOptions, Trainer};

pub mod worker;

/// The largest delay the live session's environment is made for.
pub const LIVE_MAX_DELAY: usize = 64;

/// How far the imagination runs beyond the present.
pub const IMAGINE_BEYOND: usize = 15;

/// A loaded checkpoint.
pub struct Loaded {
    pub dir: PathBuf,
    pub meta: CheckpointMeta,
    nets: AgentNets,
}

/// What the live episode looks like now.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub t: usize,
    pub obs_time: usize,
    pub delay: usize,
    pub strategy: Option<Strategy>,
    pub mode: ActMode,
    pub episode_return: f64,
    pub last_reward: f64,
    /// o_{t-d}, what the agent sees, and o_t, the truth.
    pub seen: Vec<f64>,
    pub truth: Vec<f64>,
    /// The picture's size for pixel observations, and the pictures of
    /// o_{t-d} and o_t (height x width x RGB).
    pub frame: Option<crate::env::FrameShape>,
    pub seen_frame: Vec<u8>,
    pub true_frame: Vec<u8>,
    pub pending: Vec<f64>,
    pub over: bool,
    /// The rewards of the episode so far, one per step.
    pub rewards: Vec<f64>,
    /// The body seen from the side, now.
    pub sketch: Vec<Segment>,
    /// The observation's channel names.
    pub channels: Vec<String>,
    pub imagine: ImagineMode,
    /// The world model's imagination against the truth (when `imagine`
    /// is not off).
    pub latent: Option<LatentTrace>,
    /// This episode's mean error of imagined observations, k steps ahead
    /// at index k-1.
    pub error_by_horizon: Vec<f64>,
}

/// The live rollout.
pub struct Live {
    loaded: Option<Loaded>,
    env: Option<AgentEnv>,
    policy: Option<Policy>,
    inputs: Option<Inputs>,
    device: Device,
    strategy: Option<Strategy>,
    delay: usize,
    mode: ActMode,
    seed: u64,
    episode_return: f64,
    last_reward: f64,
    rewards: Vec<f64>,
    probe: Option<LatentProbe>,
    imagine: ImagineMode,
    /// The frozen imagination: its anchor, length and delay.
    frozen: Option<(usize, usize, usize)>,
    trace: Option<LatentTrace>,
}

/// Why a command could not be carried out.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    #[error("{0}")]
    Usage(String),
    #[error(transparent)]
    Checkpoint(#[from] checkpoint::CheckpointError),
    #[error(transparent)]
    Stack(#[from] crate::delay::StackError),
    #[error(transparent)]
    Delay(#[from] crate::delay::DelayError),
    #[error(transparent)]
    Eval(#[from] crate::eval::EvalError),
    #[error(transparent)]
    Scenario(#[from] crate::scenario::ScenarioError),
    #[error(transparent)]
    Train(#[from] crate::train::TrainError),
    #[error(transparent)]
    Device(#[from] crate::model::device::DeviceError),
}

fn usage(message: impl Into<String>) -> SessionError {
    SessionError::Usage(message.into())
}

fn no_checkpoint() -> SessionError {
    usage("no checkpoint loaded: `load DIR` first (e.g. a run directory under runs/)")
}

/// A run directory's checkpoint, or the checkpoint itself.
pub fn checkpoint_dir(dir: &Path) -> PathBuf {
    let inner = dir.join(CHECKPOINT_DIR);
    if checkpoint::resolve(&inner).is_ok() {
        inner
    } else {
        dir.to_path_buf()
    }
}

impl Live {
    pub fn new(device: DeviceKind) -> Result<Self, SessionError> {
        Ok(Self {
            loaded: None,
            env: None,
            policy: None,
            inputs: None,
            device: device.device()?,
            strategy: None,
            delay: 0,
            mode: ActMode::Sample,
            seed: 0,
            episode_return: 0.0,
            last_reward: 0.0,
            rewards: Vec::new(),
            probe: None,
            imagine: ImagineMode::Off,
            frozen: None,
            trace: None,
        })
    }

    pub fn loaded(&self) -> Option<&Loaded> {
        self.loaded.as_ref()
    }

    pub fn delay(&self) -> usize {
        self.delay
    }

    pub fn strategy(&self) -> Option<Strategy> {
        self.strategy
    }

    pub fn mode(&self) -> ActMode {
        self.mode
    }

    /// Loads the checkpoint at `dir` and starts an episode at its
    /// evaluation delay with its strategy.
    pub fn load(&mut self, dir: &Path) -> Result<&CheckpointMeta, SessionError> {
        let dir = checkpoint_dir(dir);
        let meta = checkpoint::read_meta(&dir)?;
        let nets = checkpoint::load_nets(&dir, &meta, &self.device)?;
        self.strategy = Some(meta.strategy);
        self.delay = meta.eval_delay.max_delay().min(LIVE_MAX_DELAY);
        self.loaded = Some(Loaded { dir, meta, nets });
        self.reset(None)?;
        Ok(&self.loaded.as_ref().expect("just loaded").meta)
    }

    fn require(&self) -> Result<&Loaded, SessionError> {
        self.loaded.as_ref().ok_or_else(no_checkpoint)
    }

    /// A new episode (seeded with `seed`, or the next seed).
    pub fn reset(&mut self, seed: Option<u64>) -> Result<(), SessionError> {
        let seed = seed.unwrap_or(self.seed + 1);
        let Some(loaded) = self.loaded.as_ref() else {
            return Err(no_checkpoint());
        };
        let meta = &loaded.meta;
        let mut env = agent_env(
            &meta.task,
            Default::default(),
            meta.action_repeat,
            &meta.observability,
            meta.frame,
            &DelaySpec::Constant(self.delay),
            LIVE_MAX_DELAY.max(meta.train.max_delay),
        )?;
        env.reset(Some(seed));
        // The same seed plays the same episode, sampled actions included.
        self.device.seed(crate::env::stream_seed(seed, 0x11fe));
        let strategy = self.strategy.unwrap_or(meta.strategy);
        let shape = meta.shape();
        let policy = Policy::new(&loaded.nets, shape, strategy, &self.device, 1);
        let mut probe = LatentProbe::new(&loaded.nets, shape, strategy, &self.device);
        probe.reset(&agent_observation(&env));
        let inputs = Inputs::new(1, meta.shape().input_dim(), meta.action_dim);
        self.policy = Some(policy);
        self.probe = Some(probe);
        self.inputs = Some(inputs);
        self.env = Some(env);
        self.seed = seed;
        self.episode_return = 0.0;
        self.last_reward = 0.0;
        self.rewards.clear();
        self.frozen = None;
        self.refresh_trace();
        Ok(())
    }

    /// Sets what the latent probe imagines; freezing holds the
    /// imagination from the delivered observation of this moment.
    pub fn set_imagine(&mut self, mode: ImagineMode) {
        self.imagine = mode;
        self.frozen = None;
        if mode == ImagineMode::Freeze
            && let Some(env) = &self.env
        {
            self.frozen = Some((env.obs_time(), self.delay + IMAGINE_BEYOND, self.delay));
        }
        self.refresh_trace();
    }

    fn refresh_trace(&mut self) {
        let (Some(env), Some(probe)) = (&self.env, &mut self.probe) else {
            self.trace = None;
            return;
        };
        self.trace = match (self.imagine, self.frozen) {
            (ImagineMode::Off, _) => None,
            (ImagineMode::Freeze, Some((anchor, length, delay))) => Some(probe.imagine(anchor, length, delay, false)),
            _ => {
                let d = env.time() - env.obs_time();
                Some(probe.imagine(env.obs_time(), d + IMAGINE_BEYOND, d, true))
            }
        };
    }

    /// Observations arrive `d` steps late from the next step on (those
    /// under way are re-timed, as `DelayedEnv::set_delay` says).
    pub fn set_delay(&mut self, d: usize) -> Result<(), SessionError> {
        if d > LIVE_MAX_DELAY {
            return Err(usage(format!(
                "delay {d}: the live session handles delays up to {LIVE_MAX_DELAY}"
            )));
        }
        self.delay = d;
        if let Some(env) = &mut self.env {
            env.set_delay(DelaySampler::constant(d))?;
        }
        Ok(())
    }

    /// Acts with `strategy` from the next step on, if the checkpoint's
    /// networks allow it.
    pub fn set_strategy(&mut self, strategy: Strategy) -> Result<(), SessionError> {
        let loaded = self.require()?;
        loaded.meta.strategy.can_act_as(strategy).map_err(SessionError::Usage)?;
        self.strategy = Some(strategy);
        // The new policy's model state starts with the episode: begin the
        // same episode again.
        self.reset(Some(self.seed))
    }

    pub fn set_mode(&mut self, mode: ActMode) {
        self.mode = mode;
    }

    /// Takes up to `n` steps (stops at the episode's end).
    pub fn step(&mut self, n: usize) -> Result<Snapshot, SessionError> {
        self.require()?;
        for _ in 0..n {
            let (Some(env), Some(policy), Some(inputs)) = (&mut self.env, &mut self.policy, &mut self.inputs) else {
                break;
            };
            if env.is_over() {
                break;
            }
            let mut chooser = Chooser::Policy {
                policy,
                mode: self.mode,
            };
            let steps = step_all(std::slice::from_mut(env), &[true], &mut chooser, inputs)?;
            if let Some(Some(step)) = steps.first() {
                self.episode_return += step.reward;
                self.last_reward = step.reward;
                self.rewards.push(step.reward);
            }
            if let Some(probe) = &mut self.probe {
                probe.record(&inputs.actions, &agent_observation(env));
            }
            if self.imagine == ImagineMode::Follow {
                self.refresh_trace();
            }
        }
        if self.imagine == ImagineMode::Freeze {
            self.refresh_trace();
        }
        Ok(self.snapshot())
    }

    /// Plays `n` whole episodes from fresh resets; their returns.
    pub fn run(&mut self, n: usize) -> Result<Vec<f64>, SessionError> {
        let mut returns = Vec::with_capacity(n);
        for _ in 0..n {
            self.reset(None)?;
            loop {
                let snapshot = self.step(1000)?;
                if snapshot.over {
                    returns.push(snapshot.episode_return);
                    break;
                }
            }
        }
        Ok(returns)
    }

    pub fn snapshot(&self) -> Snapshot {
        let Some(env) = &self.env else {
            return Snapshot {
                delay: self.delay,
                strategy: self.strategy,
                imagine: self.imagine,
                mode: self.mode,
                ..Snapshot::default()
            };
        };
        Snapshot {
            t: env.time(),
            obs_time: env.obs_time(),
            delay: self.delay,
            strategy: self.strategy,
            mode: self.mode,
            episode_return: self.episode_return,
            last_reward: self.last_reward,
            seen: env.observation().to_vec(),
            truth: env.true_observation().to_vec(),
            frame: env.spec().frame,
            seen_frame: env.frame().to_vec(),
            true_frame: env.true_frame().to_vec(),
            pending: env.history().pending.to_vec(),
            over: env.is_over(),
            rewards: self.rewards.clone(),
            sketch: env.inner().sketch(),
            channels: channel_names(env.spec()),
            imagine: self.imagine,
            latent: self.trace.clone(),
            error_by_horizon: self
                .probe
                .as_ref()
                .map(LatentProbe::error_by_horizon)
                .unwrap_or_default(),
        }
    }
}

/// The observation the agent's model reads, undelayed.
fn agent_observation(env: &AgentEnv) -> Vec<f32> {
    let mut input = Vec::new();
    env.write_true_input(&mut input);
    input
}

/// One name per observation channel: the field's name, with an index
/// where a field has several.
pub fn channel_names(spec: &crate::env::EnvSpec) -> Vec<String> {
    let mut names = Vec::with_capacity(spec.obs_dim());
    for field in &spec.obs_fields {
        if field.size == 1 {
            names.push(field.name.to_string());
        } else {
            names.extend((0..field.size).map(|i| format!("{}[{i}]", field.name)));
        }
    }
    names
}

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
    fn starting() -> Self {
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

/// A background session.
pub struct Job {
    pub id: usize,
    pub label: String,
    status: Arc<Mutex<JobStatus>>,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<()>>,
}

/// A copy of a background session's state, for showing it.
#[derive(Clone, Debug, PartialEq)]
pub struct JobView {
    pub id: usize,
    pub label: String,
    pub status: JobStatus,
}

impl Job {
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

    fn set(status: &Arc<Mutex<JobStatus>>, value: JobState) {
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

struct JobProgress {
    status: Arc<Mutex<JobStatus>>,
    /// The run's place among the scenario's runs, and their number.
    run: (usize, usize),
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
                    status
                        .losses
                        .push((p.env_steps, m.world_model_loss, m.actor_loss, m.critic_loss));
                }
            }
            TrainEvent::Evaluated(e) => status.curve.push((e.env_steps, e.mean_return)),
            TrainEvent::Checkpointed(_) | TrainEvent::Note(_) => {}
        }
    }
}

/// The live session and the background sessions together: what a REPL or
/// a TUI steers.
pub struct Workspace {
    pub live: Live,
    pub jobs: Vec<Job>,
    device: DeviceKind,
}

/// What a command produced.
#[derive(Debug, PartialEq)]
pub enum Outcome {
    Text(String),
    Quit,
}

impl Workspace {
    pub fn new(device: DeviceKind) -> Result<Self, SessionError> {
        Ok(Self {
            live: Live::new(device)?,
            jobs: Vec::new(),
            device,
        })
    }

    fn spawn(
        &mut self,
        label: String,
        work: impl FnOnce(&AtomicBool, &Arc<Mutex<JobStatus>>) -> JobState + Send + 'static,
    ) -> usize {
        let id = self.jobs.len() + 1;
        let status = Arc::new(Mutex::new(JobStatus::starting()));
        let stop = Arc::new(AtomicBool::new(false));
        let (thread_status, thread_stop) = (status.clone(), stop.clone());
        let handle = std::thread::spawn(move || {
            let end = work(&thread_stop, &thread_status);
            Job::set(&thread_status, end);
        });
        self.jobs.push(Job {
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
        self.jobs.iter().map(Job::view).collect()
    }

    fn job(&mut self, id: usize) -> Result<&mut Job, SessionError> {
        let count = self.jobs.len();
        self.jobs
            .iter_mut()
            .find(|j| j.id == id)
            .ok_or_else(|| usage(format!("no session {id}: there are {count} (see `sessions`)")))
    }

    /// Carries out one command.
    pub fn execute(&mut self, command: Command) -> Result<Outcome, SessionError> {
        let text = match command {
            Command::Load(dir) => {
                let meta = self.live.load(&dir)?;
                describe_meta(meta)
            }
            Command::Delay(d) => {
                self.live.set_delay(d)?;
                format!("delay {d}")
            }
            Command::Strategy(s) => {
                self.live.set_strategy(s)?;
                format!("strategy {} (a new episode)", s.name())
            }
            Command::Mode(m) => {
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
            Command::Eval(episodes) => {
                let loaded = self.live.require()?;
                let dir = loaded.dir.clone();
                let request = EvalRequest {
                    delay: DelaySpec::Constant(self.live.delay),
                    strategy: self.live.strategy,
                    observability: None,
                    episodes: episodes.unwrap_or(10),
                    mode: self.live.mode,
                    seed: 0,
                    device: self.device,
                };
                let label = format!("eval {} at delay {}", dir.display(), self.live.delay);
                let id = self.spawn(label, move |_, _| match evaluate_checkpoint(&dir, &request) {
                    Ok(r) => JobState::Finished(format!(
                        "return {:.1} +- {:.1} over {} episodes",
                        r.mean_return,
                        r.std_return,
                        r.returns.len()
                    )),
                    Err(e) => JobState::Failed(e.to_string()),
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
                    let total = scenario.runs.len() as u64;
                    let started = std::time::Instant::now();
                    let mut lines = Vec::new();
                    for (i, run) in scenario.runs.iter().enumerate() {
                        if stop.load(Ordering::SeqCst) {
                            return JobState::Cancelled(format!("stopped after {i} of {total} evaluations"));
                        }
                        {
                            let mut s = status.lock().expect("not poisoned");
                            s.steps = Some((i as u64, total));
                            s.wall_seconds = started.elapsed().as_secs_f64();
                            s.state = JobState::Running(format!("evaluation {}/{total}", i + 1));
                        }
                        let crate::scenario::Job::Eval(job) = &run.job else {
                            return JobState::Failed(format!("run {} is not an evaluation", run.index));
                        };
                        let request = EvalRequest {
                            delay: run.delay.clone(),
                            strategy: job.strategy,
                            observability: Some(run.observability.clone()),
                            episodes: run.eval.episodes,
                            mode: run.eval.mode,
                            seed: run.seed,
                            device,
                        };
                        match evaluate_checkpoint(&checkpoint_dir(&job.checkpoint), &request) {
                            Ok(r) => {
                                lines.push(format!(
                                    "{} {} at delay {}: {:.1} +- {:.1}",
                                    r.task,
                                    r.strategy.name(),
                                    r.delay,
                                    r.mean_return,
                                    r.std_return
                                ));
                                status
                                    .lock()
                                    .expect("not poisoned")
                                    .curve
                                    .push((i as u64 + 1, r.mean_return));
                            }
                            Err(e) => return JobState::Failed(format!("run {}: {e}", run.index)),
                        }
                    }
                    JobState::Finished(lines.join("; "))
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
                    save_replay: true,
                };
                let label = format!("train {}", path.display());
                let id = self.spawn(label, move |stop, status| {
                    let count = scenario.runs.len();
                    for (i, run) in scenario.runs.iter().enumerate() {
                        let mut progress = JobProgress {
                            status: status.clone(),
                            run: (i, count),
                        };
                        let result = Trainer::new(run, Some(&path), &scenario.name, options.clone())
                            .and_then(|mut t| t.run(&mut progress, stop));
                        match result {
                            Ok(s) if s.outcome == crate::train::Outcome::Stopped => {
                                return JobState::Cancelled(format!(
                                    "stopped at step {}, checkpoint kept",
                                    s.env_steps
                                ));
                            }
                            Ok(_) => {}
                            Err(e) => return JobState::Failed(e.to_string()),
                        }
                    }
                    JobState::Finished(format!("{} runs trained", scenario.runs.len()))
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
            Command::Imagine(mode) => {
                self.live.set_imagine(mode);
                match &self.live.trace {
                    Some(trace) => describe_trace(trace),
                    None if mode == ImagineMode::Off => "imagination off".to_string(),
                    None => no_checkpoint().to_string(),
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
                return Ok(Outcome::Quit);
            }
        };
        Ok(Outcome::Text(text))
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

fn vector(values: &[f64]) -> String {
    values.iter().map(|v| format!("{v:+.3}")).collect::<Vec<_>>().join(" ")
}

/// The checkpoint's meta in a few lines.
pub fn describe_meta(meta: &CheckpointMeta) -> String {
    let eval = meta.evaluations.last().map_or_else(
        || "none".to_string(),
        |e| format!("{:.1} +- {:.1} at step {}", e.mean_return, e.std_return, e.env_steps),
    );
    format!(
        "checkpoint: {}{} ({} preset), strategy {}, trained at delay {}, evaluated at delay {}\n\
         {} env steps, {} updates; last evaluation {eval}",
        meta.task,
        meta.frame
            .map_or_else(String::new, |f| format!(" from {} x {} pixels", f.height, f.width)),
        meta.preset,
        meta.strategy.name(),
        crate::scenario::delay_label(&meta.train_delay),
        crate::scenario::delay_label(&meta.eval_delay),
        meta.env_steps,
        meta.updates
    )
}

/// An imagination against the truth, one line per step ahead.
pub fn describe_trace(trace: &LatentTrace) -> String {
    let mut out = format!(
        "imagined from o_{} at t {} ({} executed actions, then the actor's)\n   k  obs error  latent error",
        trace.anchor, trace.present, trace.executed
    );
    let show = |e: Option<f32>| e.map_or_else(|| "-".to_string(), |e| format!("{e:.4}"));
    for k in 0..trace.imagined.len() {
        let _ = write!(
            out,
            "\n{:>4}  {:>9}  {:>12}",
            k + 1,
            show(trace.obs_error[k]),
            show(trace.latent_error[k])
        );
    }
    out
}

/// The live step in a few lines: what the agent sees beside the truth.
pub fn describe_snapshot(s: &Snapshot) -> String {
    let (seen, truth) = match s.frame {
        None => (vector(&s.seen), vector(&s.truth)),
        Some(shape) => (
            describe_picture(&s.seen_frame, shape),
            describe_picture(&s.true_frame, shape),
        ),
    };
    format!(
        "t {} (sees o_{}), return {:.2}, last reward {:.3}{}\n  agent sees {seen}\n  truth      {truth}\n  pending    [{}]",
        s.t,
        s.obs_time,
        s.episode_return,
        s.last_reward,
        if s.over { ", episode over" } else { "" },
        vector(&s.pending)
    )
}

/// A picture in words: its size and mean colour (the TUI draws it).
fn describe_picture(pixels: &[u8], shape: crate::env::FrameShape) -> String {
    let mut sums = [0u64; 3];
    for rgb in pixels.chunks(3) {
        for (sum, &v) in sums.iter_mut().zip(rgb) {
            *sum += u64::from(v);
        }
    }
    let n = (pixels.len() / 3).max(1) as f64;
    format!(
        "a {} x {} picture, mean colour ({:.0}, {:.0}, {:.0})",
        shape.height,
        shape.width,
        sums[0] as f64 / n,
        sums[1] as f64 / n,
        sums[2] as f64 / n
    )
}
