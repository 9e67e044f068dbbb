//! Acrobot (`suite/acrobot.py`), task swingup: a two-link pendulum whose
//! tip must reach a target above it.

use std::f64::consts::PI;

use super::randomizers::uniform;
use super::rewards::{DEFAULT_VALUE_AT_MARGIN, Sigmoid, tolerance};
use super::{Domain, Info, Physics};
use super::{XZ, ZZ, distance};
use crate::env::{EnvError, FieldKind, MjSim, ObsField, ObsWriter, TaskRng};

pub(super) const INFO: Info = Info {
    name: "dmc/acrobot-swingup",
    xml: include_str!("../../../assets/dmc/acrobot.xml"),
    time_limit: 10.0,
    control_timestep: None,
    obs_fields: || {
        vec![
            ObsField::new("orientations", 4, FieldKind::Position),
            ObsField::new("velocity", 2, FieldKind::Velocity),
        ]
    },
    make: |sim, task| Ok(Box::new(Acrobot::new(sim, task)?)),
};

struct Acrobot {
    shoulder: usize,
    elbow: usize,
    upper_arm: usize,
    lower_arm: usize,
    target: usize,
    tip: usize,
}

impl Acrobot {
    fn new(sim: &MjSim, task: &str) -> Result<Self, EnvError> {
        Ok(Self {
            shoulder: sim.joint_qpos_adr(task, "shoulder")?,
            elbow: sim.joint_qpos_adr(task, "elbow")?,
            upper_arm: sim.body_id(task, "upper_arm")?,
            lower_arm: sim.body_id(task, "lower_arm")?,
            target: sim.site_id(task, "target")?,
            tip: sim.site_id(task, "tip")?,
        })
    }
}

impl Domain for Acrobot {
    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng) {
        let qpos = physics.sim.data_mut().qpos_mut();
        qpos[self.shoulder] = uniform(rng, -PI, PI);
        qpos[self.elbow] = uniform(rng, -PI, PI);
    }

    fn reward(&self, sim: &MjSim) -> f64 {
        let radius = sim.model().site_size()[self.target][0];
        let site_xpos = sim.data().site_xpos();
        let distance = distance(&site_xpos[self.target], &site_xpos[self.tip]);
        tolerance(distance, (0.0, radius), 1.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN)
    }

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>) {
        let data = sim.data();
        let xmat = data.xmat();
        out.put(&[
            xmat[self.upper_arm][XZ],
            xmat[self.lower_arm][XZ],
            xmat[self.upper_arm][ZZ],
            xmat[self.lower_arm][ZZ],
        ]);
        out.put(data.qvel());
    }
}
