//! Cartpole (`suite/cartpole.py`), task balance: keep the pole upright
//! with the cart near the centre.

use super::randomizers::{normal, uniform};
use super::rewards::{DEFAULT_VALUE_AT_MARGIN, Sigmoid, tolerance};
use super::{Domain, Info, Physics};
use super::{XZ, ZZ};
use crate::env::{EnvError, FieldKind, MjSim, ObsField, ObsWriter, TaskRng};

pub(super) const INFO: Info = Info {
    name: "dmc/cartpole-balance",
    xml: include_str!("../../../assets/dmc/cartpole.xml"),
    time_limit: 10.0,
    control_timestep: None,
    obs_fields: || {
        vec![
            ObsField::new("position", 3, FieldKind::Position),
            ObsField::new("velocity", 2, FieldKind::Velocity),
        ]
    },
    make: |sim, task| Ok(Box::new(Cartpole::new(sim, task)?)),
};

struct Cartpole {
    slider: usize,
    pole: usize,
}

impl Cartpole {
    fn new(sim: &MjSim, task: &str) -> Result<Self, EnvError> {
        // The pole is body 2 (`xmat[2:]`); qpos[1:] are its hinges.
        let nbody = sim.model().ffi().nbody as usize;
        if nbody != 3 || sim.nq() != 2 || sim.nv() != 2 {
            return Err(EnvError::Model {
                task: task.to_string(),
                message: format!("expected one cart and one pole, got {nbody} bodies"),
            });
        }
        Ok(Self {
            slider: sim.joint_qpos_adr(task, "slider")?,
            pole: 2,
        })
    }
}

impl Domain for Cartpole {
    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng) {
        let data = physics.sim.data_mut();
        let qpos = data.qpos_mut();
        qpos[self.slider] = uniform(rng, -0.1, 0.1);
        for q in &mut qpos[1..] {
            *q = uniform(rng, -0.034, 0.034);
        }
        for v in data.qvel_mut() {
            *v = 0.01 * normal(rng);
        }
    }

    fn reward(&self, sim: &MjSim) -> f64 {
        let data = sim.data();
        let pole_cos = data.xmat()[self.pole][ZZ];
        let upright = (pole_cos + 1.0) / 2.0;
        let cart = data.qpos()[self.slider];
        let centered = tolerance(cart, (0.0, 0.0), 2.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN);
        let centered = (1.0 + centered) / 2.0;
        let control = data.ctrl()[0];
        let small_control = tolerance(control, (0.0, 0.0), 1.0, Sigmoid::Quadratic, 0.0);
        let small_control = (4.0 + small_control) / 5.0;
        let small_velocity = data.qvel()[1..]
            .iter()
            .map(|&w| tolerance(w, (0.0, 0.0), 5.0, Sigmoid::Gaussian, DEFAULT_VALUE_AT_MARGIN))
            .fold(f64::INFINITY, f64::min);
        let small_velocity = (1.0 + small_velocity) / 2.0;
        upright * small_control * small_velocity * centered
    }

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>) {
        let data = sim.data();
        let xmat = data.xmat();
        out.put(&[data.qpos()[self.slider], xmat[self.pole][ZZ], xmat[self.pole][XZ]]);
        out.put(data.qvel());
    }
}
