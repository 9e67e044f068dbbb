//! Cheetah (`suite/cheetah.py`), task run: a planar runner rewarded for
//! forward speed.

use super::randomizers::uniform;
use super::rewards::{Sigmoid, tolerance};
use super::{Domain, Info, Physics};
use crate::env::{EnvError, FieldKind, MjSim, ObsField, ObsWriter, TaskRng};

/// Physics steps that let the randomised pose settle.
const SETTLE_STEPS: usize = 200;
const RUN_SPEED: f64 = 10.0;

pub(super) const INFO: Info = Info {
    name: "dmc/cheetah-run",
    xml: include_str!("../../../assets/dmc/cheetah.xml"),
    time_limit: 10.0,
    control_timestep: None,
    obs_fields: || {
        vec![
            ObsField::new("position", 8, FieldKind::Position),
            ObsField::new("velocity", 9, FieldKind::Velocity),
        ]
    },
    make: |sim, task| Ok(Box::new(Cheetah::new(sim, task)?)),
};

struct Cheetah {
    /// (qpos address, low, high) of the limited joints.
    limited: Vec<(usize, f64, f64)>,
    speed: usize,
}

impl Cheetah {
    fn new(sim: &MjSim, task: &str) -> Result<Self, EnvError> {
        let model = sim.model();
        let limited = (0..model.ffi().njnt as usize)
            .filter(|&j| model.jnt_limited()[j])
            .map(|j| {
                let [low, high] = model.jnt_range()[j];
                (model.jnt_qposadr()[j] as usize, low, high)
            })
            .collect();
        Ok(Self {
            limited,
            speed: sim.sensor_adr(task, "torso_subtreelinvel")?,
        })
    }
}

impl Domain for Cheetah {
    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng) {
        let qpos = physics.sim.data_mut().qpos_mut();
        for &(adr, low, high) in &self.limited {
            qpos[adr] = uniform(rng, low, high);
        }
        // Stabilise the model, then start the clock again.
        physics.step(SETTLE_STEPS);
        physics.sim.set_time(0.0);
    }

    fn reward(&self, sim: &MjSim) -> f64 {
        let sensors = sim.data().sensordata();
        tolerance(
            sensors[self.speed],
            (RUN_SPEED, f64::INFINITY),
            RUN_SPEED,
            Sigmoid::Linear,
            0.0,
        )
    }

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>) {
        let data = sim.data();
        out.put(&data.qpos()[1..]);
        out.put(data.qvel());
    }
}
