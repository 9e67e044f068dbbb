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

mod randomizers;
mod rewards;

use mujoco_rs::prelude::{MjtDisableBit, MjtIntegrator};

use self::randomizers::{JointRandomizer, normal, uniform};
use self::rewards::{DEFAULT_VALUE_AT_MARGIN, Sigmoid, tolerance};
use super::{ActionSpace, EnvError, EnvSpec, FieldKind, MjSim, ObsField, ObsWriter, Task, TaskRng};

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

    pub fn name(self) -> &'static str {
        match self {
            DmcTaskKind::AcrobotSwingup => "dmc/acrobot-swingup",
            DmcTaskKind::CartpoleBalance => "dmc/cartpole-balance",
            DmcTaskKind::CheetahRun => "dmc/cheetah-run",
            DmcTaskKind::FingerSpin => "dmc/finger-spin",
            DmcTaskKind::HopperHop => "dmc/hopper-hop",
            DmcTaskKind::WalkerWalk => "dmc/walker-walk",
        }
    }

    fn xml(self) -> &'static str {
        match self {
            DmcTaskKind::AcrobotSwingup => include_str!("../../../assets/dmc/acrobot.xml"),
            DmcTaskKind::CartpoleBalance => include_str!("../../../assets/dmc/cartpole.xml"),
            DmcTaskKind::CheetahRun => include_str!("../../../assets/dmc/cheetah.xml"),
            DmcTaskKind::FingerSpin => include_str!("../../../assets/dmc/finger.xml"),
            DmcTaskKind::HopperHop => include_str!("../../../assets/dmc/hopper.xml"),
            DmcTaskKind::WalkerWalk => include_str!("../../../assets/dmc/walker.xml"),
        }
    }

    /// Seconds per episode (`_DEFAULT_TIME_LIMIT` of each domain).
    fn time_limit(self) -> f64 {
        match self {
            DmcTaskKind::AcrobotSwingup | DmcTaskKind::CartpoleBalance | DmcTaskKind::CheetahRun => 10.0,
            DmcTaskKind::FingerSpin | DmcTaskKind::HopperHop => 20.0,
            DmcTaskKind::WalkerWalk => 25.0,
        }
    }

    /// The control timestep the domain passes to `control.Environment`;
    /// `None` means one physics step per control step.
    fn control_timestep(self) -> Option<f64> {
        match self {
            DmcTaskKind::FingerSpin | DmcTaskKind::HopperHop => Some(0.02),
            DmcTaskKind::WalkerWalk => Some(0.025),
            _ => None,
        }
    }

    fn obs_fields(self) -> Vec<ObsField> {
        use FieldKind::{Other, Position, Velocity};
        match self {
            DmcTaskKind::AcrobotSwingup => vec![
                ObsField::new("orientations", 4, Position),
                ObsField::new("velocity", 2, Velocity),
            ],
            DmcTaskKind::CartpoleBalance => vec![
                ObsField::new("position", 3, Position),
                ObsField::new("velocity", 2, Velocity),
            ],
            DmcTaskKind::CheetahRun => vec![
                ObsField::new("position", 8, Position),
                ObsField::new("velocity", 9, Velocity),
            ],
            DmcTaskKind::FingerSpin => vec![
                ObsField::new("position", 4, Position),
                ObsField::new("velocity", 3, Velocity),
                ObsField::new("touch", 2, Other),
            ],
            DmcTaskKind::HopperHop => vec![
                ObsField::new("position", 6, Position),
                ObsField::new("velocity", 7, Velocity),
                ObsField::new("touch", 2, Other),
            ],
            DmcTaskKind::WalkerWalk => vec![
                ObsField::new("orientations", 14, Position),
                ObsField::new("height", 1, Position),
                ObsField::new("velocity", 9, Velocity),
            ],
        }
    }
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

/// What each task looks up in its model, once.
enum Layout {
    Acrobot {
        shoulder: usize,
        elbow: usize,
        upper_arm: usize,
        lower_arm: usize,
        target: usize,
        tip: usize,
    },
    Cartpole {
        slider: usize,
        pole: usize,
    },
    Cheetah {
        /// (qpos address, low, high) of the limited joints.
        limited: Vec<(usize, f64, f64)>,
        speed: usize,
    },
    Finger {
        target_site: usize,
        tip_site: usize,
        hinge_dof: usize,
        proximal: usize,
        distal: usize,
        tip: usize,
        spinner: usize,
        proximal_velocity: usize,
        distal_velocity: usize,
        hinge_velocity: usize,
        touchtop: usize,
        touchbottom: usize,
    },
    Hopper {
        torso: usize,
        foot: usize,
        speed: usize,
        touch_toe: usize,
        touch_heel: usize,
    },
    Walker {
        torso: usize,
        speed: usize,
    },
}

impl Layout {
    fn new(kind: DmcTaskKind, sim: &MjSim) -> Result<Self, EnvError> {
        let task = kind.name();
        Ok(match kind {
            DmcTaskKind::AcrobotSwingup => Layout::Acrobot {
                shoulder: sim.joint_qpos_adr(task, "shoulder")?,
                elbow: sim.joint_qpos_adr(task, "elbow")?,
                upper_arm: sim.body_id(task, "upper_arm")?,
                lower_arm: sim.body_id(task, "lower_arm")?,
                target: sim.site_id(task, "target")?,
                tip: sim.site_id(task, "tip")?,
            },
            DmcTaskKind::CartpoleBalance => {
                // The pole is body 2 (`xmat[2:]`); qpos[1:] are its hinges.
                let nbody = sim.model().ffi().nbody as usize;
                if nbody != 3 || sim.nq() != 2 || sim.nv() != 2 {
                    return Err(EnvError::Model {
                        task: task.to_string(),
                        message: format!("expected one cart and one pole, got {nbody} bodies"),
                    });
                }
                Layout::Cartpole {
                    slider: sim.joint_qpos_adr(task, "slider")?,
                    pole: 2,
                }
            }
            DmcTaskKind::CheetahRun => {
                let model = sim.model();
                let limited = (0..model.ffi().njnt as usize)
                    .filter(|&j| model.jnt_limited()[j])
                    .map(|j| {
                        let [low, high] = model.jnt_range()[j];
                        (model.jnt_qposadr()[j] as usize, low, high)
                    })
                    .collect();
                Layout::Cheetah {
                    limited,
                    speed: sim.sensor_adr(task, "torso_subtreelinvel")?,
                }
            }
            DmcTaskKind::FingerSpin => Layout::Finger {
                target_site: sim.site_id(task, "target")?,
                tip_site: sim.site_id(task, "tip")?,
                hinge_dof: sim.joint_dof_adr(task, "hinge")?,
                proximal: sim.sensor_adr(task, "proximal")?,
                distal: sim.sensor_adr(task, "distal")?,
                tip: sim.sensor_adr(task, "tip")?,
                spinner: sim.sensor_adr(task, "spinner")?,
                proximal_velocity: sim.sensor_adr(task, "proximal_velocity")?,
                distal_velocity: sim.sensor_adr(task, "distal_velocity")?,
                hinge_velocity: sim.sensor_adr(task, "hinge_velocity")?,
                touchtop: sim.sensor_adr(task, "touchtop")?,
                touchbottom: sim.sensor_adr(task, "touchbottom")?,
            },
            DmcTaskKind::HopperHop => Layout::Hopper {
                torso: sim.body_id(task, "torso")?,
                foot: sim.body_id(task, "foot")?,
                speed: sim.sensor_adr(task, "torso_subtreelinvel")?,
                touch_toe: sim.sensor_adr(task, "touch_toe")?,
                touch_heel: sim.sensor_adr(task, "touch_heel")?,
            },
            DmcTaskKind::WalkerWalk => Layout::Walker {
                torso: sim.body_id(task, "torso")?,
                speed: sim.sensor_adr(task, "torso_subtreelinvel")?,
            },
        })
    }
}

/// Finger: attempts at a collision-free initial state before giving up
/// (dm_control raises an error then; here the last attempt is kept).
const FINGER_MAX_ATTEMPTS: usize = 1000;
/// Finger-spin: the hinge velocity at or below which the reward is 1.
const FINGER_SPIN_VELOCITY: f64 = 15.0;
/// Finger-spin's hinge damping, set on every reset.
const FINGER_HINGE_DAMPING: f64 = 0.03;
/// Cheetah: physics steps that let the randomised pose settle.
const CHEETAH_SETTLE_STEPS: usize = 200;
const CHEETAH_RUN_SPEED: f64 = 10.0;
const HOPPER_STAND_HEIGHT: f64 = 0.6;
const HOPPER_HOP_SPEED: f64 = 2.0;
const WALKER_STAND_HEIGHT: f64 = 1.2;
const WALKER_WALK_SPEED: f64 = 1.0;

/// One DeepMind Control Suite task.
pub struct DmcTask {
    kind: DmcTaskKind,
    spec: EnvSpec,
    sim: MjSim,
    layout: Layout,
    n_sub_steps: usize,
    /// RK4 takes the other legacy stepping path.
    rk4: bool,
    /// `randomize_limited_and_rotational_joints` for this model (finger,
    /// hopper and walker use it).
    randomizer: JointRandomizer,
}

impl DmcTask {
    pub fn new(kind: DmcTaskKind) -> Result<Self, EnvError> {
        let name = kind.name();
        let sim = MjSim::from_xml(
            name,
            kind.xml(),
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
        let n_sub_steps = match kind.control_timestep() {
            Some(control) => compute_n_steps(name, control, timestep)?,
            None => 1,
        };
        // control.Environment: dt = timestep * n_sub_steps, and an episode
        // ends once step_count >= time_limit / dt.
        let dt = timestep * n_sub_steps as f64;
        let episode_limit = (kind.time_limit() / dt).ceil() as usize;
        let (low, high) = sim.ctrl_range();
        let spec = EnvSpec {
            name: name.to_string(),
            obs_fields: kind.obs_fields(),
            action: ActionSpace::Continuous { low, high },
            dt,
            episode_limit,
            frame: None,
        };
        let layout = Layout::new(kind, &sim)?;
        let rk4 = sim.model().opt().integrator == MjtIntegrator::mjINT_RK4 as i32;
        let randomizer = JointRandomizer::new(&sim);
        let mut task = Self {
            kind,
            spec,
            sim,
            layout,
            n_sub_steps,
            rk4,
            randomizer,
        };
        // Finger's model edits are made on every reset; making them now as
        // well keeps the model the same before the first reset.
        task.edit_model();
        Ok(task)
    }

    pub fn kind(&self) -> DmcTaskKind {
        self.kind
    }

    /// Physics steps per control step.
    pub fn n_sub_steps(&self) -> usize {
        self.n_sub_steps
    }

    /// `Physics.step(n)` with `legacy_step` (dm_control's default).
    fn physics_step(&mut self, n: usize) {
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

    /// Model edits of `initialize_episode` (finger-spin only).
    fn edit_model(&mut self) {
        if let Layout::Finger {
            target_site,
            tip_site,
            hinge_dof,
            ..
        } = self.layout
        {
            let model = self.sim.model_mut();
            model.site_rgba_mut()[target_site][3] = 0.0;
            model.site_rgba_mut()[tip_site][3] = 0.0;
            model.dof_damping_mut()[hinge_dof] = FINGER_HINGE_DAMPING;
        }
    }

    /// The task's `initialize_episode`, after `mj_resetData` and a forward pass.
    fn initialize_episode(&mut self, rng: &mut TaskRng) {
        use std::f64::consts::PI;
        self.edit_model();
        match &self.layout {
            &Layout::Acrobot { shoulder, elbow, .. } => {
                let qpos = self.sim.data_mut().qpos_mut();
                qpos[shoulder] = uniform(rng, -PI, PI);
                qpos[elbow] = uniform(rng, -PI, PI);
            }
            &Layout::Cartpole { slider, .. } => {
                let data = self.sim.data_mut();
                let qpos = data.qpos_mut();
                qpos[slider] = uniform(rng, -0.1, 0.1);
                for q in &mut qpos[1..] {
                    *q = uniform(rng, -0.034, 0.034);
                }
                for v in data.qvel_mut() {
                    *v = 0.01 * normal(rng);
                }
            }
            Layout::Cheetah { limited, .. } => {
                let limited = limited.as_slice();
                let qpos = self.sim.data_mut().qpos_mut();
                for &(adr, low, high) in limited {
                    qpos[adr] = uniform(rng, low, high);
                }
                // Stabilise the model, then start the clock again.
                self.physics_step(CHEETAH_SETTLE_STEPS);
                self.sim.set_time(0.0);
            }
            Layout::Finger { .. } => {
                for _ in 0..FINGER_MAX_ATTEMPTS {
                    self.randomizer.randomize(rng, self.sim.data_mut().qpos_mut());
                    self.forward_without_actuation();
                    if self.sim.ncon() == 0 {
                        break;
                    }
                }
            }
            Layout::Hopper { .. } | Layout::Walker { .. } => {
                self.randomizer.randomize(rng, self.sim.data_mut().qpos_mut());
            }
        }
    }

    fn reward(&self) -> f64 {
        let data = self.sim.data();
        let sensors = data.sensordata();
        let inf = f64::INFINITY;
        match self.layout {
            Layout::Acrobot { target, tip, .. } => {
                let radius = self.sim.model().site_size()[target][0];
                let site_xpos = data.site_xpos();
                let distance = distance(&site_xpos[target], &site_xpos[tip]);
                tolerance(distance, (0.0, radius), 1.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN)
            }
            Layout::Cartpole { slider, pole } => {
                let pole_cos = data.xmat()[pole][ZZ];
                let upright = (pole_cos + 1.0) / 2.0;
                let cart = data.qpos()[slider];
                let centered = tolerance(cart, (0.0, 0.0), 2.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN);
                let centered = (1.0 + centered) / 2.0;
                let control = data.ctrl()[0];
                let small_control = tolerance(control, (0.0, 0.0), 1.0, Sigmoid::Quadratic, 0.0);
                let small_control = (4.0 + small_control) / 5.0;
                let small_velocity = data.qvel()[1..]
                    .iter()
                    .map(|&w| tolerance(w, (0.0, 0.0), 5.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN))
                    .fold(inf, f64::min);
                let small_velocity = (1.0 + small_velocity) / 2.0;
                upright * small_control * small_velocity * centered
            }
            Layout::Cheetah { speed, .. } => tolerance(
                sensors[speed],
                (CHEETAH_RUN_SPEED, inf),
                CHEETAH_RUN_SPEED,
                Sigmoid::Linear,
                0.0,
            ),
            Layout::Finger { hinge_velocity, .. } => {
                f64::from(u8::from(sensors[hinge_velocity] <= -FINGER_SPIN_VELOCITY))
            }
            Layout::Hopper { torso, foot, speed, .. } => {
                let xipos = data.xipos();
                let height = xipos[torso][2] - xipos[foot][2];
                let standing = tolerance(
                    height,
                    (HOPPER_STAND_HEIGHT, 2.0),
                    0.0,
                    Sigmoid::Gaussian,
                    DEFAULT_VALUE_AT_MARGIN,
                );
                let hopping = tolerance(
                    sensors[speed],
                    (HOPPER_HOP_SPEED, inf),
                    HOPPER_HOP_SPEED / 2.0,
                    Sigmoid::Linear,
                    0.5,
                );
                standing * hopping
            }
            Layout::Walker { torso, speed, .. } => {
                let standing = tolerance(
                    data.xpos()[torso][2],
                    (WALKER_STAND_HEIGHT, inf),
                    WALKER_STAND_HEIGHT / 2.0,
                    Sigmoid::Gaussian,
                    DEFAULT_VALUE_AT_MARGIN,
                );
                let upright = (1.0 + data.xmat()[torso][ZZ]) / 2.0;
                let stand_reward = (3.0 * standing + upright) / 4.0;
                let move_reward = tolerance(
                    sensors[speed],
                    (WALKER_WALK_SPEED, inf),
                    WALKER_WALK_SPEED / 2.0,
                    Sigmoid::Linear,
                    0.5,
                );
                stand_reward * (5.0 * move_reward + 1.0) / 6.0
            }
        }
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
        self.sim.reset_data();
        self.forward_without_actuation();
        self.initialize_episode(rng);
        self.forward_without_actuation();
    }

    fn step(&mut self, action: &[f64], _rng: &mut TaskRng) -> (f64, bool) {
        self.sim.data_mut().ctrl_mut().copy_from_slice(action);
        self.physics_step(self.n_sub_steps);
        (self.reward(), false)
    }

    fn observe(&self, obs: &mut [f64]) {
        let data = self.sim.data();
        let (qpos, qvel, sensors) = (data.qpos(), data.qvel(), data.sensordata());
        let mut out = ObsWriter::new(obs);
        match self.layout {
            Layout::Acrobot {
                upper_arm, lower_arm, ..
            } => {
                let xmat = data.xmat();
                out.put(&[
                    xmat[upper_arm][XZ],
                    xmat[lower_arm][XZ],
                    xmat[upper_arm][ZZ],
                    xmat[lower_arm][ZZ],
                ]);
                out.put(qvel);
            }
            Layout::Cartpole { slider, pole } => {
                let xmat = data.xmat();
                out.put(&[qpos[slider], xmat[pole][ZZ], xmat[pole][XZ]]);
                out.put(qvel);
            }
            Layout::Cheetah { .. } => {
                out.put(&qpos[1..]);
                out.put(qvel);
            }
            Layout::Finger {
                proximal,
                distal,
                tip,
                spinner,
                proximal_velocity,
                distal_velocity,
                hinge_velocity,
                touchtop,
                touchbottom,
                ..
            } => {
                out.put(&[
                    sensors[proximal],
                    sensors[distal],
                    sensors[tip] - sensors[spinner],
                    sensors[tip + 2] - sensors[spinner + 2],
                ]);
                out.put(&[
                    sensors[proximal_velocity],
                    sensors[distal_velocity],
                    sensors[hinge_velocity],
                ]);
                out.put(&[sensors[touchtop].ln_1p(), sensors[touchbottom].ln_1p()]);
            }
            Layout::Hopper {
                touch_toe, touch_heel, ..
            } => {
                out.put(&qpos[1..]);
                out.put(qvel);
                out.put(&[sensors[touch_toe].ln_1p(), sensors[touch_heel].ln_1p()]);
            }
            Layout::Walker { torso, .. } => {
                let xmat = data.xmat();
                out.put_iter(xmat[1..].iter().flat_map(|m| [m[XX], m[XZ]]));
                out.put(&[data.xpos()[torso][2]]);
                out.put(qvel);
            }
        }
        out.finish();
    }

    fn sim(&self) -> Option<&MjSim> {
        Some(&self.sim)
    }

    fn sim_mut(&mut self) -> Option<&mut MjSim> {
        Some(&mut self.sim)
    }
}

#[cfg(test)]
mod tests;
