//! Environments: one [`Env`] trait over every task, the task registry, and
//! the task implementations (Gymnasium and DeepMind Control Suite over
//! MuJoCo, and pure-Rust toy tasks).
//!
//! A task implements the small [`Task`] trait (physics, reward, observation);
//! [`TaskEnv`] turns it into an [`Env`] and owns everything tasks share: the
//! seeded random number generator, action validation, the step counter and
//! the episode limit. Wrappers such as [`ActionRepeat`] are themselves
//! [`Env`]s.

pub mod dmc;
pub mod gym;
pub mod mask;
pub mod pixels;
pub mod registry;
mod repeat;
pub mod sim;
pub mod toy;
pub mod wrappers;

pub use mask::{MaskError, MaskMode, VelocityMask};
pub use pixels::{FrameShape, PixelObs, RenderQuality};
pub use registry::{TaskParams, make, make_with, task_names};
pub use repeat::ActionRepeat;
pub use sim::{MjSim, PhysicsState, Segment};

use rand::SeedableRng;
use serde::Serialize;

/// The random number generator behind every reset: seeded, portable and fast.
pub type TaskRng = rand_chacha::ChaCha8Rng;

/// An independent seed for sub-stream `stream` of a run seeded `seed`
/// (environments, evaluation, replay): splitmix64 of both, so nearby seeds
/// and streams give unrelated values.
pub fn stream_seed(seed: u64, stream: u64) -> u64 {
    fn splitmix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    splitmix(seed ^ splitmix(stream))
}

/// Everything that can go wrong when making or driving an environment.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    #[error(
        "unknown task `{name}`{}; known tasks: {} (`delaylab env list` describes them)",
        crate::names::did_you_mean(name, &known.iter().map(String::as_str).collect::<Vec<_>>()),
        known.join(", ")
    )]
    UnknownTask { name: String, known: Vec<String> },
    #[error("task `{task}` has no parameter `{param}`{}", if valid.is_empty() { " (it takes none)".to_string() } else { format!("; valid: {}", valid.join(", ")) })]
    UnknownParam {
        task: String,
        param: String,
        valid: Vec<&'static str>,
    },
    #[error("task parameter `{param}` = {value} is out of range: {expected}")]
    ParamOutOfRange {
        param: &'static str,
        value: f64,
        expected: &'static str,
    },
    #[error("action has {got} components, task `{task}` expects {expected}")]
    ActionLength { task: String, expected: usize, got: usize },
    #[error("action component {index} is {value}: actions must be finite")]
    NonFiniteAction { index: usize, value: f64 },
    #[error("step called before the first reset")]
    NotReset,
    #[error("task `{task}` has no physics state (it is not a MuJoCo task)")]
    NoPhysicsState { task: String },
    #[error("state field `{field}` has {got} values, task `{task}` expects {expected}")]
    StateShape {
        task: String,
        field: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("state field `{field}` component {index} is {value}: states must be finite")]
    NonFiniteState {
        field: &'static str,
        index: usize,
        value: f64,
    },
    #[error("MuJoCo could not load the model of `{task}`: {message}")]
    Model { task: String, message: String },
    #[error("the model of `{task}` has no {kind} named `{name}`")]
    MissingElement {
        task: String,
        kind: &'static str,
        name: String,
    },
    #[error("action repeat must be at least 1, got {0}")]
    ActionRepeat(usize),
    #[error(transparent)]
    Pixels(#[from] pixels::RenderError),
    /// A rendering failure on reset, reported by the step after it.
    #[error("{0}")]
    Render(String),
}

/// What kind of quantity an observation component is: the velocity-masking
/// study needs to know which components are velocities.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FieldKind {
    Position,
    Velocity,
    Other,
}

/// A named, contiguous part of the flat observation vector, in the
/// reference implementation's order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ObsField {
    pub name: &'static str,
    pub size: usize,
    pub kind: FieldKind,
}

impl ObsField {
    pub const fn new(name: &'static str, size: usize, kind: FieldKind) -> Self {
        Self { name, size, kind }
    }
}

/// The action space.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum ActionSpace {
    /// A box of real actions; the bounds are the reference's action space
    /// (finite actions outside them are passed on as the reference does).
    Continuous { low: Vec<f64>, high: Vec<f64> },
    /// `n` discrete choices, given as a vector of `n` scores (a one-hot
    /// vector, as a policy samples it); the choice is the largest score.
    Discrete { n: usize },
}

impl ActionSpace {
    /// Components of an action vector.
    pub fn dim(&self) -> usize {
        match self {
            ActionSpace::Continuous { low, .. } => low.len(),
            ActionSpace::Discrete { n } => *n,
        }
    }

    /// A uniformly random action (one-hot for discrete spaces).
    pub fn sample(&self, rng: &mut impl rand::Rng) -> Vec<f64> {
        use rand::RngExt;
        match self {
            ActionSpace::Continuous { low, high } => low
                .iter()
                .zip(high)
                .map(|(&l, &h)| l + (h - l) * rng.random::<f64>())
                .collect(),
            ActionSpace::Discrete { n } => {
                let choice = rng.random_range(0..*n);
                (0..*n).map(|i| f64::from(u8::from(i == choice))).collect()
            }
        }
    }
}

/// The static facts of a task.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EnvSpec {
    /// The stable task name, e.g. `gym/HalfCheetah-v4`.
    pub name: String,
    pub obs_fields: Vec<ObsField>,
    pub action: ActionSpace,
    /// Seconds of simulated time per control step.
    pub dt: f64,
    /// Control steps after which an episode is truncated.
    pub episode_limit: usize,
    /// The camera picture's size, for pixel observations (then
    /// `obs_fields` is empty).
    pub frame: Option<FrameShape>,
}

impl EnvSpec {
    pub fn obs_dim(&self) -> usize {
        self.obs_fields.iter().map(|f| f.size).sum()
    }

    pub fn action_dim(&self) -> usize {
        self.action.dim()
    }

    /// Bytes of one frame (0 for vector observations).
    pub fn frame_len(&self) -> usize {
        self.frame.map_or(0, |f| f.len())
    }

    /// Numbers in the agent's input: the vector's or the frame's.
    pub fn input_dim(&self) -> usize {
        self.obs_dim() + self.frame_len()
    }

    /// Indices of the observation components that are velocities.
    pub fn velocity_indices(&self) -> Vec<usize> {
        let mut start = 0;
        let mut indices = Vec::new();
        for field in &self.obs_fields {
            if field.kind == FieldKind::Velocity {
                indices.extend(start..start + field.size);
            }
            start += field.size;
        }
        indices
    }
}

/// What one step returns besides the new observation.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Step {
    pub reward: f64,
    /// The task reached a terminal state (e.g. Hopper fell).
    pub terminated: bool,
    /// The episode limit was reached.
    pub truncated: bool,
}

impl Step {
    pub fn is_last(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An environment: seeded resets, steps, and (for MuJoCo tasks) the
/// physics state.
///
/// The observation lives inside the environment and is read with
/// [`Env::observation`], so a step allocates nothing. Stepping on after the
/// end of an episode is allowed and simulates on (the delayed wrapper needs
/// it: the end reaches a delayed agent late); `terminated` and `truncated`
/// keep telling that the episode is over.
pub trait Env: Send {
    fn spec(&self) -> &EnvSpec;
    /// Starts an episode. `Some(seed)` reseeds the environment's generator;
    /// `None` continues its stream, so successive episodes differ.
    fn reset(&mut self, seed: Option<u64>);
    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError>;
    /// The current observation, flattened in the reference's order (empty
    /// for pixel observations).
    fn observation(&self) -> &[f64];
    /// The current camera picture, height x width x RGB, for pixel
    /// observations; empty otherwise.
    fn frame(&self) -> &[u8] {
        &[]
    }
    /// Control steps since the last reset.
    fn elapsed_steps(&self) -> usize;
    /// qpos and qvel, for MuJoCo tasks (`None` by default: no physics).
    fn physics_state(&self) -> Option<PhysicsState> {
        None
    }
    /// Overwrites qpos and qvel, recomputes the derived quantities (forward
    /// kinematics) and the observation. The solver's warm start and the
    /// controls are cleared so that the state alone determines what follows.
    /// By default refused: the environment has no physics state.
    fn set_physics_state(&mut self, _state: &PhysicsState) -> Result<(), EnvError> {
        Err(EnvError::NoPhysicsState {
            task: self.spec().name.clone(),
        })
    }
    /// The MuJoCo simulation behind the task, for analysis and drawing.
    fn sim(&self) -> Option<&MjSim> {
        None
    }
    /// The same, writable: the renderer updates its scene from the data.
    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        None
    }
    /// The body seen from the side, for drawing (empty where a task has no
    /// body to show, the default).
    fn sketch(&self) -> Vec<Segment> {
        Vec::new()
    }
}

/// One task's physics, reward and observation; [`TaskEnv`] does the rest.
pub trait Task: Send {
    fn spec(&self) -> &EnvSpec;
    /// Draws the initial state from the task's distribution.
    fn reset(&mut self, rng: &mut TaskRng);
    /// Advances one control step with an action of the right length whose
    /// components are finite. Returns (reward, terminated). Stochastic
    /// tasks draw from `rng`, the environment's seeded generator.
    fn step(&mut self, action: &[f64], rng: &mut TaskRng) -> (f64, bool);
    /// Writes the observation of the current state.
    fn observe(&self, obs: &mut [f64]);
    fn sim(&self) -> Option<&MjSim> {
        None
    }
    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        None
    }
    /// The body seen from the side: the simulation's geoms by default.
    fn sketch(&self) -> Vec<Segment> {
        self.sim().map(MjSim::side_view).unwrap_or_default()
    }
}

/// Makes an [`Env`] of a [`Task`].
pub struct TaskEnv<T: Task> {
    task: T,
    rng: TaskRng,
    obs: Vec<f64>,
    elapsed: usize,
    started: bool,
}

impl<T: Task> TaskEnv<T> {
    pub fn new(task: T) -> Self {
        let obs = vec![0.0; task.spec().obs_dim()];
        Self {
            task,
            rng: TaskRng::seed_from_u64(0),
            obs,
            elapsed: 0,
            started: false,
        }
    }

    pub fn task(&self) -> &T {
        &self.task
    }
}

/// Checks an action's length and finiteness.
pub fn validate_action(spec: &EnvSpec, action: &[f64]) -> Result<(), EnvError> {
    if action.len() != spec.action_dim() {
        return Err(EnvError::ActionLength {
            task: spec.name.clone(),
            expected: spec.action_dim(),
            got: action.len(),
        });
    }
    match action.iter().position(|a| !a.is_finite()) {
        Some(index) => Err(EnvError::NonFiniteAction {
            index,
            value: action[index],
        }),
        None => Ok(()),
    }
}

impl<T: Task> Env for TaskEnv<T> {
    fn spec(&self) -> &EnvSpec {
        self.task.spec()
    }

    fn reset(&mut self, seed: Option<u64>) {
        if let Some(seed) = seed {
            self.rng = TaskRng::seed_from_u64(seed);
        }
        self.task.reset(&mut self.rng);
        self.task.observe(&mut self.obs);
        self.elapsed = 0;
        self.started = true;
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        if !self.started {
            return Err(EnvError::NotReset);
        }
        validate_action(self.task.spec(), action)?;
        let (reward, terminated) = self.task.step(action, &mut self.rng);
        self.task.observe(&mut self.obs);
        self.elapsed += 1;
        Ok(Step {
            reward,
            terminated,
            truncated: self.elapsed >= self.task.spec().episode_limit,
        })
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }

    fn physics_state(&self) -> Option<PhysicsState> {
        self.task.sim().map(MjSim::state)
    }

    fn set_physics_state(&mut self, state: &PhysicsState) -> Result<(), EnvError> {
        let name = self.task.spec().name.clone();
        let sim = self
            .task
            .sim_mut()
            .ok_or(EnvError::NoPhysicsState { task: name.clone() })?;
        sim.set_state(&name, state)?;
        self.task.observe(&mut self.obs);
        Ok(())
    }

    fn sim(&self) -> Option<&MjSim> {
        self.task.sim()
    }

    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        self.task.sim_mut()
    }

    fn sketch(&self) -> Vec<Segment> {
        self.task.sketch()
    }
}

/// A boxed environment is the environment it holds.
impl wrappers::Wrapper for Box<dyn Env> {
    type Inner = dyn Env;
    fn inner(&self) -> &(dyn Env + 'static) {
        &**self
    }
    fn inner_mut(&mut self) -> &mut (dyn Env + 'static) {
        &mut **self
    }
}

/// Fills an observation buffer part by part and checks, in debug builds,
/// that the parts add up to its length.
pub(crate) struct ObsWriter<'a> {
    obs: &'a mut [f64],
    at: usize,
}

impl<'a> ObsWriter<'a> {
    pub(crate) fn new(obs: &'a mut [f64]) -> Self {
        Self { obs, at: 0 }
    }

    pub(crate) fn put(&mut self, values: &[f64]) {
        self.obs[self.at..self.at + values.len()].copy_from_slice(values);
        self.at += values.len();
    }

    pub(crate) fn put_iter(&mut self, values: impl IntoIterator<Item = f64>) {
        for v in values {
            self.obs[self.at] = v;
            self.at += 1;
        }
    }

    pub(crate) fn finish(self) {
        debug_assert_eq!(self.at, self.obs.len(), "observation layout and writer disagree");
    }
}
