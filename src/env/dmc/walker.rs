//! Walker (`suite/walker.py`), task walk: a planar biped rewarded for
//! standing upright and walking forward.

use super::rewards::{DEFAULT_VALUE_AT_MARGIN, Sigmoid, tolerance};
use super::{Domain, Info, Physics};
use super::{XX, XZ, ZZ};
use crate::env::{EnvError, FieldKind, MjSim, ObsField, ObsWriter, TaskRng};

const STAND_HEIGHT: f64 = 1.2;
const WALK_SPEED: f64 = 1.0;

pub(super) const INFO: Info = Info {
    name: "dmc/walker-walk",
    xml: include_str!("../../../assets/dmc/walker.xml"),
    time_limit: 25.0,
    control_timestep: Some(0.025),
    obs_fields: || {
        vec![
            ObsField::new("orientations", 14, FieldKind::Position),
            ObsField::new("height", 1, FieldKind::Position),
            ObsField::new("velocity", 9, FieldKind::Velocity),
        ]
    },
    make: |sim, task| Ok(Box::new(Walker::new(sim, task)?)),
};

struct Walker {
    torso: usize,
    speed: usize,
}

impl Walker {
    fn new(sim: &MjSim, task: &str) -> Result<Self, EnvError> {
        Ok(Self {
            torso: sim.body_id(task, "torso")?,
            speed: sim.sensor_adr(task, "torso_subtreelinvel")?,
        })
    }
}

impl Domain for Walker {
    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng) {
        physics.randomize_joints(rng);
    }

    fn reward(&self, sim: &MjSim) -> f64 {
        let data = sim.data();
        let inf = f64::INFINITY;
        let standing = tolerance(
            data.xpos()[self.torso][2],
            (STAND_HEIGHT, inf),
            STAND_HEIGHT / 2.0,
            Sigmoid::Gaussian,
            DEFAULT_VALUE_AT_MARGIN,
        );
        let upright = (1.0 + data.xmat()[self.torso][ZZ]) / 2.0;
        let stand_reward = (3.0 * standing + upright) / 4.0;
        let move_reward = tolerance(
            data.sensordata()[self.speed],
            (WALK_SPEED, inf),
            WALK_SPEED / 2.0,
            Sigmoid::Linear,
            0.5,
        );
        stand_reward * (5.0 * move_reward + 1.0) / 6.0
    }

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>) {
        let data = sim.data();
        let xmat = data.xmat();
        out.put_iter(xmat[1..].iter().flat_map(|m| [m[XX], m[XZ]]));
        out.put(&[data.xpos()[self.torso][2]]);
        out.put(data.qvel());
    }
}
