//! Gymnasium's MuJoCo tasks, version 4 (the versions the paper used), as
//! `gymnasium/envs/mujoco/*_v4.py` define them.
//!
//! Shared behaviour (`mujoco_env.py`): a step writes ctrl = action once,
//! runs `frame_skip` physics steps, then `mj_rnePostConstraint`; a reset is
//! `mj_resetData` followed by the task's noise and `mj_forward`. Actions
//! outside the bounds are passed to MuJoCo unclipped and enter the control
//! cost unclipped, as in the reference.

use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use super::{ActionSpace, EnvError, EnvSpec, FieldKind, MjSim, ObsField, ObsWriter, Task, TaskRng};

/// The Gymnasium v4 tasks delaylab offers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GymTaskKind {
    HalfCheetah,
    Hopper,
    Walker2d,
    Swimmer,
    Reacher,
    HumanoidStandup,
}

impl GymTaskKind {
    pub const ALL: [GymTaskKind; 6] = [
        GymTaskKind::HalfCheetah,
        GymTaskKind::HumanoidStandup,
        GymTaskKind::Reacher,
        GymTaskKind::Swimmer,
        GymTaskKind::Hopper,
        GymTaskKind::Walker2d,
    ];

    pub fn name(self) -> &'static str {
        match self {
            GymTaskKind::HalfCheetah => "gym/HalfCheetah-v4",
            GymTaskKind::Hopper => "gym/Hopper-v4",
            GymTaskKind::Walker2d => "gym/Walker2d-v4",
            GymTaskKind::Swimmer => "gym/Swimmer-v4",
            GymTaskKind::Reacher => "gym/Reacher-v4",
            GymTaskKind::HumanoidStandup => "gym/HumanoidStandup-v4",
        }
    }

    fn xml(self) -> &'static str {
        match self {
            GymTaskKind::HalfCheetah => include_str!("../../../assets/gym/half_cheetah.xml"),
            GymTaskKind::Hopper => include_str!("../../../assets/gym/hopper.xml"),
            GymTaskKind::Walker2d => include_str!("../../../assets/gym/walker2d.xml"),
            GymTaskKind::Swimmer => include_str!("../../../assets/gym/swimmer.xml"),
            GymTaskKind::Reacher => include_str!("../../../assets/gym/reacher.xml"),
            GymTaskKind::HumanoidStandup => include_str!("../../../assets/gym/humanoidstandup.xml"),
        }
    }

    fn frame_skip(self) -> usize {
        match self {
            GymTaskKind::HalfCheetah | GymTaskKind::HumanoidStandup => 5,
            GymTaskKind::Hopper | GymTaskKind::Walker2d | GymTaskKind::Swimmer => 4,
            GymTaskKind::Reacher => 2,
        }
    }

    fn episode_limit(self) -> usize {
        match self {
            GymTaskKind::Reacher => 50,
            _ => 1000,
        }
    }

    /// The observation layout for a model with `nq` positions, `nv`
    /// velocities and `nbody` bodies (the world body included).
    fn obs_fields(self, nq: usize, nv: usize, nbody: usize) -> Vec<ObsField> {
        use FieldKind::{Other, Position, Velocity};
        match self {
            GymTaskKind::HalfCheetah | GymTaskKind::Hopper | GymTaskKind::Walker2d => vec![
                ObsField::new("qpos[1:]", nq - 1, Position),
                ObsField::new("qvel", nv, Velocity),
            ],
            GymTaskKind::Swimmer => vec![
                ObsField::new("qpos[2:]", nq - 2, Position),
                ObsField::new("qvel", nv, Velocity),
            ],
            GymTaskKind::Reacher => vec![
                ObsField::new("cos(qpos[:2])", 2, Position),
                ObsField::new("sin(qpos[:2])", 2, Position),
                ObsField::new("target", nq - 2, Position),
                ObsField::new("qvel[:2]", 2, Velocity),
                ObsField::new("fingertip - target", 3, Position),
            ],
            GymTaskKind::HumanoidStandup => vec![
                ObsField::new("qpos[2:]", nq - 2, Position),
                ObsField::new("qvel", nv, Velocity),
                ObsField::new("cinert", 10 * nbody, Other),
                ObsField::new("cvel", 6 * nbody, Velocity),
                ObsField::new("qfrc_actuator", nv, Other),
                ObsField::new("cfrc_ext", 6 * nbody, Other),
            ],
        }
    }
}

/// One Gymnasium v4 task.
pub struct GymTask {
    kind: GymTaskKind,
    sim: MjSim,
    spec: EnvSpec,
    /// qpos0 of the model: the centre of the reset noise.
    init_qpos: Vec<f64>,
    /// Reacher: the bodies whose centre-of-mass positions enter the
    /// observation and the reward.
    reacher_bodies: Option<(usize, usize)>,
    /// Scratch for reset noise, so resets do not allocate.
    qpos_scratch: Vec<f64>,
    qvel_scratch: Vec<f64>,
}

impl GymTask {
    pub fn new(kind: GymTaskKind) -> Result<Self, EnvError> {
        let name = kind.name();
        let sim = MjSim::from_xml(name, kind.xml(), &[])?;
        let (nq, nv) = (sim.nq(), sim.nv());
        let nbody = sim.model().ffi().nbody as usize;
        let (low, high) = sim.ctrl_range();
        let spec = EnvSpec {
            name: name.to_string(),
            obs_fields: kind.obs_fields(nq, nv, nbody),
            action: ActionSpace::Continuous { low, high },
            dt: sim.timestep() * kind.frame_skip() as f64,
            episode_limit: kind.episode_limit(),
            frame: None,
        };
        let reacher_bodies = match kind {
            GymTaskKind::Reacher => Some((sim.body_id(name, "fingertip")?, sim.body_id(name, "target")?)),
            _ => None,
        };
        let init_qpos = sim.data().qpos().to_vec();
        Ok(Self {
            kind,
            sim,
            spec,
            init_qpos,
            reacher_bodies,
            qpos_scratch: vec![0.0; nq],
            qvel_scratch: vec![0.0; nv],
        })
    }

    fn healthy(&self) -> bool {
        let qpos = self.sim.data().qpos();
        let (z, angle) = (qpos[1], qpos[2]);
        match self.kind {
            GymTaskKind::Hopper => {
                let qvel = self.sim.data().qvel();
                let state_ok = qpos[2..].iter().chain(qvel).all(|&s| -100.0 < s && s < 100.0);
                state_ok && 0.7 < z && -0.2 < angle && angle < 0.2
            }
            GymTaskKind::Walker2d => 0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0,
            _ => true,
        }
    }

    /// fingertip - target, from the body positions of the last forward pass.
    fn reacher_offset(&self) -> [f64; 3] {
        let (tip, target) = self.reacher_bodies.expect("Reacher bodies looked up at construction");
        let xpos = self.sim.data().xpos();
        [
            xpos[tip][0] - xpos[target][0],
            xpos[tip][1] - xpos[target][1],
            xpos[tip][2] - xpos[target][2],
        ]
    }

    fn simulate(&mut self, action: &[f64]) {
        self.sim.step_with_ctrl(action, self.kind.frame_skip());
        self.sim.data_mut().rne_post_constraint();
    }
}

/// Adds U(-scale, scale) noise to each value, as `np_random.uniform`.
fn add_uniform_noise(rng: &mut TaskRng, values: &mut [f64], scale: f64) {
    for v in values {
        *v += rng.random_range(-scale..scale);
    }
}

fn sum_of_squares(values: &[f64]) -> f64 {
    values.iter().map(|v| v * v).sum()
}

impl Task for GymTask {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut TaskRng) {
        self.sim.reset_data();
        let (qpos, qvel) = (&mut self.qpos_scratch, &mut self.qvel_scratch);
        qpos.copy_from_slice(&self.init_qpos);
        qvel.fill(0.0);
        match self.kind {
            GymTaskKind::HalfCheetah => {
                add_uniform_noise(rng, qpos, 0.1);
                for v in qvel.iter_mut() {
                    let z: f64 = StandardNormal.sample(rng);
                    *v += 0.1 * z;
                }
            }
            GymTaskKind::Hopper | GymTaskKind::Walker2d => {
                add_uniform_noise(rng, qpos, 5e-3);
                add_uniform_noise(rng, qvel, 5e-3);
            }
            GymTaskKind::Swimmer => {
                add_uniform_noise(rng, qpos, 0.1);
                add_uniform_noise(rng, qvel, 0.1);
            }
            GymTaskKind::HumanoidStandup => {
                add_uniform_noise(rng, qpos, 0.01);
                add_uniform_noise(rng, qvel, 0.01);
            }
            GymTaskKind::Reacher => {
                add_uniform_noise(rng, qpos, 0.1);
                let goal = loop {
                    let goal: [f64; 2] = [rng.random_range(-0.2..0.2), rng.random_range(-0.2..0.2)];
                    if goal[0].hypot(goal[1]) < 0.2 {
                        break goal;
                    }
                };
                let nq = qpos.len();
                qpos[nq - 2..].copy_from_slice(&goal);
                add_uniform_noise(rng, qvel, 0.005);
                let nv = qvel.len();
                qvel[nv - 2..].fill(0.0);
            }
        }
        let data = self.sim.data_mut();
        data.qpos_mut().copy_from_slice(&self.qpos_scratch);
        data.qvel_mut().copy_from_slice(&self.qvel_scratch);
        data.forward();
    }

    fn step(&mut self, action: &[f64], _rng: &mut TaskRng) -> (f64, bool) {
        let dt = self.spec.dt;
        match self.kind {
            GymTaskKind::HalfCheetah | GymTaskKind::Hopper | GymTaskKind::Walker2d | GymTaskKind::Swimmer => {
                let x_before = self.sim.data().qpos()[0];
                self.simulate(action);
                let x_velocity = (self.sim.data().qpos()[0] - x_before) / dt;
                match self.kind {
                    GymTaskKind::HalfCheetah => (x_velocity - 0.1 * sum_of_squares(action), false),
                    GymTaskKind::Swimmer => (x_velocity - 1e-4 * sum_of_squares(action), false),
                    _ => {
                        // v4 pays the healthy reward on every step while
                        // terminate_when_unhealthy is on (its default).
                        let healthy_reward = 1.0;
                        let reward = (x_velocity + healthy_reward) - 1e-3 * sum_of_squares(action);
                        (reward, !self.healthy())
                    }
                }
            }
            GymTaskKind::Reacher => {
                // v4 takes the distance before the step.
                let offset = self.reacher_offset();
                let reward_dist = -sum_of_squares(&offset).sqrt();
                let reward_ctrl = -sum_of_squares(action);
                self.simulate(action);
                (reward_dist + reward_ctrl, false)
            }
            GymTaskKind::HumanoidStandup => {
                self.simulate(action);
                let data = self.sim.data();
                let uph_cost = data.qpos()[2] / self.sim.timestep();
                let quad_ctrl_cost = 0.1 * sum_of_squares(data.ctrl());
                let impact: f64 = data.cfrc_ext().iter().flatten().map(|v| v * v).sum();
                let quad_impact_cost = (0.5e-6 * impact).min(10.0);
                (uph_cost - quad_ctrl_cost - quad_impact_cost + 1.0, false)
            }
        }
    }

    fn observe(&self, obs: &mut [f64]) {
        let data = self.sim.data();
        let (qpos, qvel) = (data.qpos(), data.qvel());
        let mut out = ObsWriter::new(obs);
        match self.kind {
            GymTaskKind::HalfCheetah => {
                out.put(&qpos[1..]);
                out.put(qvel);
            }
            GymTaskKind::Hopper | GymTaskKind::Walker2d => {
                out.put(&qpos[1..]);
                out.put_iter(qvel.iter().map(|v| v.clamp(-10.0, 10.0)));
            }
            GymTaskKind::Swimmer => {
                out.put(&qpos[2..]);
                out.put(qvel);
            }
            GymTaskKind::Reacher => {
                out.put_iter(qpos[..2].iter().map(|q| q.cos()));
                out.put_iter(qpos[..2].iter().map(|q| q.sin()));
                out.put(&qpos[2..]);
                out.put(&qvel[..2]);
                out.put(&self.reacher_offset());
            }
            GymTaskKind::HumanoidStandup => {
                out.put(&qpos[2..]);
                out.put(qvel);
                out.put(data.cinert().as_flattened());
                out.put(data.cvel().as_flattened());
                out.put(data.qfrc_actuator());
                out.put(data.cfrc_ext().as_flattened());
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
