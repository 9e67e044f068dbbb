//! DeepMind Control Suite tasks (proprioceptive observations), as
//! dm_control 1.0.50's `suite/*.py` define them.
//!
//! Shared behaviour (`rl/control.py`, `mujoco/engine.py`, `suite/base.py`):
//!
//! - A step writes ctrl = action (unclipped: MuJoCo clamps ctrl-limited
//!   actuators internally, and rewards that read the control read the raw
//!   value), then advances the physics `n_sub_steps` times with dm_control's
//!   default "legacy" stepping, which leaves the position- and
//!   velocity-dependent fields in sync with the state: for RK4,
//!   `mj_step` n times then `mj_step1`; for every other integrator,
//!   `mj_step2` (finishing the step whose `mj_step1` already ran), `mj_step`
//!   n - 1 times, then `mj_step1`. Reward and observation are read after.
//! - A reset (`Physics.reset_context`): `mj_resetData` and `mj_forward`, the
//!   task's `initialize_episode`, then `mj_forward` again; both forward
//!   passes run with actuation disabled, as `Physics.reset`/`after_reset` do.
//! - The control timestep is a whole number of physics steps; an episode is
//!   `time_limit / control_timestep` = 1000 agent steps for all six tasks,
//!   and none of them terminates.

mod acrobot;
mod cartpole;
mod cheetah;
mod finger;
mod hopper;
mod randomizers;
mod rewards;
mod walker;

use mujoco_rs::prelude::{MjtDisableBit, MjtIntegrator};

use self::randomizers::JointRandomizer;
use super::{ActionSpace, EnvError, EnvSpec, MjSim, ObsField, ObsWriter, Task, TaskRng};

/// The tasks, one file each (the domain and its task).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DmcTaskKind {
    AcrobotSwingup,
    CartpoleBalance,
    CheetahRun,
    FingerSpin,
    HopperHop,
    WalkerWalk,
}

impl DmcTaskKind {
    pub const ALL: [DmcTaskKind; 6] = [
        DmcTaskKind::AcrobotSwingup,
        DmcTaskKind::CartpoleBalance,
        DmcTaskKind::CheetahRun,
        DmcTaskKind::FingerSpin,
        DmcTaskKind::HopperHop,
        DmcTaskKind::WalkerWalk,
    ];

    /// The one place that maps a task to its file.
    fn info(self) -> &'static Info {
        match self {
            DmcTaskKind::AcrobotSwingup => &acrobot::INFO,
            DmcTaskKind::CartpoleBalance => &cartpole::INFO,
            DmcTaskKind::CheetahRun => &cheetah::INFO,
            DmcTaskKind::FingerSpin => &finger::INFO,
            DmcTaskKind::HopperHop => &hopper::INFO,
            DmcTaskKind::WalkerWalk => &walker::INFO,
        }
    }

    pub fn name(self) -> &'static str {
        self.info().name
    }
}

/// What a task's file declares about it.
struct Info {
    name: &'static str,
    /// The domain's MJCF model.
    xml: &'static str,
    /// Seconds per episode (`_DEFAULT_TIME_LIMIT` of the domain).
    time_limit: f64,
    /// The control timestep the domain passes to `control.Environment`;
    /// `None` means one physics step per control step.
    control_timestep: Option<f64>,
    obs_fields: fn() -> Vec<ObsField>,
    /// Looks up what the task reads in the model, once.
    make: MakeDomain,
}

/// Makes a task's [`Domain`] from its model (and its name, for errors).
type MakeDomain = fn(&MjSim, &str) -> Result<Box<dyn Domain>, EnvError>;

/// What a task does that the others do not: its model edits, its initial
/// state, its reward and its observation.
trait Domain: Send {
    /// Model edits of `initialize_episode` (made on every reset, and once
    /// when the task is made).
    fn edit_model(&self, _sim: &mut MjSim) {}

    /// The task's `initialize_episode`, after `mj_resetData`, a forward
    /// pass and [`Domain::edit_model`].
    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng);

    fn reward(&self, sim: &MjSim) -> f64;

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>);
}

/// dm_control's `compute_n_steps`: the control timestep must be a whole
/// number of physics steps (to 1e-8).
fn compute_n_steps(task: &str, control_timestep: f64, physics_timestep: f64) -> Result<usize, EnvError> {
    let ratio = control_timestep / physics_timestep;
    if control_timestep < physics_timestep || (ratio - ratio.round()).abs() > 1e-8 {
        return Err(EnvError::Model {
            task: task.to_string(),
            message: format!(
                "control timestep {control_timestep} is not a whole multiple of the physics timestep {physics_timestep}"
            ),
        });
    }
    Ok(ratio.round() as usize)
}

// Components of a row-major 3x3 `xmat`, named as dm_control names them.
const XX: usize = 0;
const XZ: usize = 2;
const ZZ: usize = 8;

/// The simulation and how dm_control steps it.
struct Physics {
    sim: MjSim,
    /// RK4 takes the other legacy stepping path.
    rk4: bool,
    /// `randomize_limited_and_rotational_joints` for this model (finger,
    /// hopper and walker use it).
    randomizer: JointRandomizer,
}

impl Physics {
    /// `Physics.step(n)` with `legacy_step` (dm_control's default).
    fn step(&mut self, n: usize) {
        let data = self.sim.data_mut();
        if self.rk4 {
            for _ in 0..n {
                data.step();
            }
        } else {
            data.step2();
            for _ in 1..n {
                data.step();
            }
        }
        data.step1();
    }

    /// `Physics.after_reset`: `mj_forward` with actuation disabled.
    fn forward_without_actuation(&mut self) {
        let flag = MjtDisableBit::mjDSBL_ACTUATION as i32;
        let saved = self.sim.model().opt().disableflags;
        self.sim.model_mut().opt_mut().disableflags = saved | flag;
        self.sim.data_mut().forward();
        self.sim.model_mut().opt_mut().disableflags = saved;
    }

    /// `randomize_limited_and_rotational_joints`.
    fn randomize_joints(&mut self, rng: &mut TaskRng) {
        self.randomizer.randomize(rng, self.sim.data_mut().qpos_mut());
    }
}

/// One DeepMind Control Suite task.
pub struct DmcTask {
    kind: DmcTaskKind,
    spec: EnvSpec,
    physics: Physics,
    domain: Box<dyn Domain>,
    n_sub_steps: usize,
}

impl DmcTask {
    pub fn new(kind: DmcTaskKind) -> Result<Self, EnvError> {
        let info = kind.info();
        let name = info.name;
        let sim = MjSim::from_xml(
            name,
            info.xml,
            &[
                (
                    "./common/skybox.xml",
                    include_str!("../../../assets/dmc/common/skybox.xml"),
                ),
                (
                    "./common/visual.xml",
                    include_str!("../../../assets/dmc/common/visual.xml"),
                ),
                (
                    "./common/materials.xml",
                    include_str!("../../../assets/dmc/common/materials.xml"),
                ),
            ],
        )?;
        let timestep = sim.timestep();
        let n_sub_steps = match info.control_timestep {
            Some(control) => compute_n_steps(name, control, timestep)?,
            None => 1,
        };
        // control.Environment: dt = timestep * n_sub_steps, and an episode
        // ends once step_count >= time_limit / dt.
        let dt = timestep * n_sub_steps as f64;
        let episode_limit = (info.time_limit / dt).ceil() as usize;
        let (low, high) = sim.ctrl_range();
        let spec = EnvSpec {
            name: name.to_string(),
            obs_fields: (info.obs_fields)(),
            action: ActionSpace::Continuous { low, high },
            dt,
            episode_limit,
            frame: None,
        };
        let domain = (info.make)(&sim, name)?;
        let rk4 = sim.model().opt().integrator == MjtIntegrator::mjINT_RK4 as i32;
        let randomizer = JointRandomizer::new(&sim);
        let mut physics = Physics { sim, rk4, randomizer };
        // The model edits are made on every reset; making them now as well
        // keeps the model the same before the first reset.
        domain.edit_model(&mut physics.sim);
        Ok(Self {
            kind,
            spec,
            physics,
            domain,
            n_sub_steps,
        })
    }

    pub fn kind(&self) -> DmcTaskKind {
        self.kind
    }

    /// Physics steps per control step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    /// The legacy stepping path RK4 takes.
    #[cfg(test)]
    fn rk4(&self) -> bool {
        self.physics.rk4
    }
}

/// `np.linalg.norm(a - b)` of two points.
fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

impl Task for DmcTask {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut TaskRng) {
        // Physics.reset_context: reset() on entry, after_reset() on exit.
        self.physics.sim.reset_data();
        self.physics.forward_without_actuation();
        self.domain.edit_model(&mut self.physics.sim);
        self.domain.initialize_episode(&mut self.physics, rng);
        self.physics.forward_without_actuation();
    }

    fn step(&mut self, action: &[f64], _rng: &mut TaskRng) -> (f64, bool) {
        self.physics.sim.data_mut().ctrl_mut().copy_from_slice(action);
        self.physics.step(self.n_sub_steps);
        (self.domain.reward(&self.physics.sim), false)
    }

    fn observe(&self, obs: &mut [f64]) {
        let mut out = ObsWriter::new(obs);
        self.domain.observe(&self.physics.sim, &mut out);
        out.finish();
    }

    fn sim(&self) -> Option<&MjSim> {
        Some(&self.physics.sim)
    }

    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        Some(&mut self.physics.sim)
    }
}

#[cfg(test)]
mod tests;
