//! Hopper (`suite/hopper.py`), task hop: a one-legged hopper rewarded for
//! standing and hopping forward.

use super::rewards::{DEFAULT_VALUE_AT_MARGIN, Sigmoid, tolerance};
use super::{Domain, Info, Physics};
use crate::env::{EnvError, FieldKind, MjSim, ObsField, ObsWriter, TaskRng};

const STAND_HEIGHT: f64 = 0.6;
const HOP_SPEED: f64 = 2.0;

pub(super) const INFO: Info = Info {
    name: "dmc/hopper-hop",
    xml: include_str!("../../../assets/dmc/hopper.xml"),
    time_limit: 20.0,
    control_timestep: Some(0.02),
    obs_fields: || {
        vec![
            ObsField::new("position", 6, FieldKind::Position),
            ObsField::new("velocity", 7, FieldKind::Velocity),
            ObsField::new("touch", 2, FieldKind::Other),
        ]
    },
    make: |sim, task| Ok(Box::new(Hopper::new(sim, task)?)),
};

struct Hopper {
    torso: usize,
    foot: usize,
    speed: usize,
    touch_toe: usize,
    touch_heel: usize,
}

impl Hopper {
    fn new(sim: &MjSim, task: &str) -> Result<Self, EnvError> {
        Ok(Self {
            torso: sim.body_id(task, "torso")?,
            foot: sim.body_id(task, "foot")?,
            speed: sim.sensor_adr(task, "torso_subtreelinvel")?,
            touch_toe: sim.sensor_adr(task, "touch_toe")?,
            touch_heel: sim.sensor_adr(task, "touch_heel")?,
        })
    }
}

impl Domain for Hopper {
    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng) {
        physics.randomize_joints(rng);
    }

    fn reward(&self, sim: &MjSim) -> f64 {
        let data = sim.data();
        let xipos = data.xipos();
        let height = xipos[self.torso][2] - xipos[self.foot][2];
        let standing = tolerance(
            height,
            (STAND_HEIGHT, 2.0),
            0.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let hopping = tolerance(
            data.sensordata()[self.speed],
            (HOP_SPEED, f64::INFINITY),
            HOP_SPEED / 2.0,
            Sigmoid::Linear,
            0.5,
        );
        standing * hopping
    }

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>) {
        let data = sim.data();
        let sensors = data.sensordata();
        out.put(&data.qpos()[1..]);
        out.put(data.qvel());
        out.put(&[sensors[self.touch_toe].ln_1p(), sensors[self.touch_heel].ln_1p()]);
    }
}
