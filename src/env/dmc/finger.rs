//! Finger (`suite/finger.py`), task spin: a two-link finger that spins a
//! hinged body.

use super::{Domain, Info, Physics};
use crate::env::{EnvError, FieldKind, MjSim, ObsField, ObsWriter, TaskRng};

/// Attempts at a collision-free initial state before giving up (dm_control
/// raises an error then; here the last attempt is kept).
const MAX_ATTEMPTS: usize = 1000;
/// The hinge velocity at or below which the reward is 1.
const SPIN_VELOCITY: f64 = 15.0;
/// The hinge damping, set on every reset.
const HINGE_DAMPING: f64 = 0.03;

pub(super) const INFO: Info = Info {
    name: "dmc/finger-spin",
    xml: include_str!("../../../assets/dmc/finger.xml"),
    time_limit: 20.0,
    control_timestep: Some(0.02),
    obs_fields: || {
        vec![
            ObsField::new("position", 4, FieldKind::Position),
            ObsField::new("velocity", 3, FieldKind::Velocity),
            ObsField::new("touch", 2, FieldKind::Other),
        ]
    },
    make: |sim, task| Ok(Box::new(Finger::new(sim, task)?)),
};

struct Finger {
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
}

impl Finger {
    fn new(sim: &MjSim, task: &str) -> Result<Self, EnvError> {
        Ok(Self {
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
        })
    }
}

impl Domain for Finger {
    fn edit_model(&self, sim: &mut MjSim) {
        let model = sim.model_mut();
        model.site_rgba_mut()[self.target_site][3] = 0.0;
        model.site_rgba_mut()[self.tip_site][3] = 0.0;
        model.dof_damping_mut()[self.hinge_dof] = HINGE_DAMPING;
    }

    fn initialize_episode(&self, physics: &mut Physics, rng: &mut TaskRng) {
        for _ in 0..MAX_ATTEMPTS {
            physics.randomize_joints(rng);
            physics.forward_without_actuation();
            if physics.sim.ncon() == 0 {
                break;
            }
        }
    }

    fn reward(&self, sim: &MjSim) -> f64 {
        let sensors = sim.data().sensordata();
        f64::from(u8::from(sensors[self.hinge_velocity] <= -SPIN_VELOCITY))
    }

    fn observe(&self, sim: &MjSim, out: &mut ObsWriter<'_>) {
        let sensors = sim.data().sensordata();
        out.put(&[
            sensors[self.proximal],
            sensors[self.distal],
            sensors[self.tip] - sensors[self.spinner],
            sensors[self.tip + 2] - sensors[self.spinner + 2],
        ]);
        out.put(&[
            sensors[self.proximal_velocity],
            sensors[self.distal_velocity],
            sensors[self.hinge_velocity],
        ]);
        out.put(&[sensors[self.touchtop].ln_1p(), sensors[self.touchbottom].ln_1p()]);
    }
}
