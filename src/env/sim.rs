//! One MuJoCo simulation (model + data) with the few operations every
//! MuJoCo task needs: loading embedded model files, name lookups, and
//! state get/set.

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::MjVfs;
use mujoco_rs::wrappers::mj_model::MjtObjBase;
use serde::{Deserialize, Serialize};

use super::EnvError;

/// The state that determines a MuJoCo task's future: generalised positions
/// and velocities.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhysicsState {
    pub qpos: Vec<f64>,
    pub qvel: Vec<f64>,
}

/// Sends MuJoCo's messages to stderr (never stdout, which carries JSON
/// Lines output), without the compiler's deprecation notices about
/// attributes in the reference model files that we ship unmodified.
fn route_mujoco_messages() {
    static ROUTED: std::sync::Once = std::sync::Once::new();
    ROUTED.call_once(|| {
        // SAFETY: every use of MuJoCo in this crate starts with loading a
        // model through `MjSim::from_xml`, which passes through this `Once`
        // first, so no other thread uses MuJoCo while the handler is set.
        unsafe { mujoco_rs::prelude::set_log_handler(print_mujoco_message) };
    });
}

fn print_mujoco_message(message: &MjLogMessage) {
    let subject = message.subject();
    match message.level() {
        MjtLogLevel::mjLOG_ERROR => eprintln!("MuJoCo error: {subject}"),
        MjtLogLevel::mjLOG_WARNING if !subject.contains("is deprecated") => {
            eprintln!("MuJoCo warning: {subject}")
        }
        _ => {}
    }
}

/// A line segment in the side view (world x horizontal, z up), metres.
pub type Segment = [[f64; 2]; 2];

/// A model with its own data. Each environment owns one, so tasks may edit
/// their model (dm_control's finger changes a damping on reset) and
/// environments can live on different threads.
pub struct MjSim {
    data: MjData<Box<MjModel>>,
}

impl MjSim {
    /// Loads a model from MJCF text. `includes` are the files the model
    /// includes, by the name it uses for them.
    pub fn from_xml(task: &str, xml: &str, includes: &[(&str, &str)]) -> Result<Self, EnvError> {
        route_mujoco_messages();
        let model_error = |message: String| EnvError::Model {
            task: task.to_string(),
            message,
        };
        let model = if includes.is_empty() {
            MjModel::from_xml_string(xml)
        } else {
            let mut vfs = MjVfs::new();
            let main = "model.xml";
            vfs.add_from_buffer(main, xml.as_bytes())
                .map_err(|e| model_error(e.to_string()))?;
            for (name, text) in includes {
                vfs.add_from_buffer(name, text.as_bytes())
                    .map_err(|e| model_error(e.to_string()))?;
            }
            MjModel::from_xml_vfs(main, &vfs)
        }
        .map_err(|e| model_error(e.to_string()))?;
        Ok(Self {
            data: MjData::new(Box::new(model)),
        })
    }

    pub fn model(&self) -> &MjModel {
        self.data.model()
    }

    /// The model, for the few task-defined edits (damping, colours) made on
    /// reset. Only fields that MuJoCo allows to change between steps may be
    /// written.
    pub fn model_mut(&mut self) -> &mut MjModel {
        // SAFETY: the model stays the same allocation and its sizes are not
        // changed; tasks only edit run-time parameters.
        unsafe { self.data.model_mut() }
    }

    pub fn data(&self) -> &MjData<Box<MjModel>> {
        &self.data
    }

    pub fn data_mut(&mut self) -> &mut MjData<Box<MjModel>> {
        &mut self.data
    }

    pub fn nq(&self) -> usize {
        self.model().ffi().nq as usize
    }

    pub fn nv(&self) -> usize {
        self.model().ffi().nv as usize
    }

    pub fn nu(&self) -> usize {
        self.model().ffi().nu as usize
    }

    /// The physics time step in seconds.
    pub fn timestep(&self) -> f64 {
        self.model().ffi().opt.timestep
    }

    pub fn time(&self) -> f64 {
        self.data.ffi().time
    }

    pub fn set_time(&mut self, time: f64) {
        // SAFETY: time is a plain number that MuJoCo only reads and advances.
        unsafe { self.data.ffi_mut().time = time };
    }

    /// Number of active contacts.
    pub fn ncon(&self) -> usize {
        self.data.ffi().ncon as usize
    }

    /// The actuators' control ranges as (low, high).
    pub fn ctrl_range(&self) -> (Vec<f64>, Vec<f64>) {
        self.model().actuator_ctrlrange().iter().map(|r| (r[0], r[1])).unzip()
    }

    fn id(&self, task: &str, kind: MjtObjBase, label: &'static str, name: &str) -> Result<usize, EnvError> {
        self.model()
            .name_to_id(kind, name)
            .ok_or_else(|| EnvError::MissingElement {
                task: task.to_string(),
                kind: label,
                name: name.to_string(),
            })
    }

    pub fn body_id(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        self.id(task, MjtObjBase::mjOBJ_BODY, "body", name)
    }

    pub fn joint_id(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        self.id(task, MjtObjBase::mjOBJ_JOINT, "joint", name)
    }

    pub fn geom_id(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        self.id(task, MjtObjBase::mjOBJ_GEOM, "geom", name)
    }

    pub fn site_id(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        self.id(task, MjtObjBase::mjOBJ_SITE, "site", name)
    }

    /// The index of a sensor's first value in `sensordata`.
    pub fn sensor_adr(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        let id = self.id(task, MjtObjBase::mjOBJ_SENSOR, "sensor", name)?;
        Ok(self.model().sensor_adr()[id] as usize)
    }

    /// The index of a joint's first coordinate in `qpos`.
    pub fn joint_qpos_adr(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        let id = self.joint_id(task, name)?;
        Ok(self.model().jnt_qposadr()[id] as usize)
    }

    /// The index of a joint's first degree of freedom in `qvel`.
    pub fn joint_dof_adr(&self, task: &str, name: &str) -> Result<usize, EnvError> {
        let id = self.joint_id(task, name)?;
        Ok(self.model().jnt_dofadr()[id] as usize)
    }

    /// Resets the data to the model's defaults (`mj_resetData`).
    pub fn reset_data(&mut self) {
        self.data.reset();
    }

    /// Writes the control and advances `substeps` physics steps.
    pub fn step_with_ctrl(&mut self, ctrl: &[f64], substeps: usize) {
        self.data.ctrl_mut().copy_from_slice(ctrl);
        for _ in 0..substeps {
            self.data.step();
        }
    }

    pub fn state(&self) -> PhysicsState {
        PhysicsState {
            qpos: self.data.qpos().to_vec(),
            qvel: self.data.qvel().to_vec(),
        }
    }

    /// Writes qpos and qvel, clears the solver warm start and the controls,
    /// and runs `mj_forward`. Checked: lengths and finiteness.
    pub fn set_state(&mut self, task: &str, state: &PhysicsState) -> Result<(), EnvError> {
        for (field, values, expected) in [("qpos", &state.qpos, self.nq()), ("qvel", &state.qvel, self.nv())] {
            if values.len() != expected {
                return Err(EnvError::StateShape {
                    task: task.to_string(),
                    field,
                    expected,
                    got: values.len(),
                });
            }
            if let Some(index) = values.iter().position(|v| !v.is_finite()) {
                return Err(EnvError::NonFiniteState {
                    field,
                    index,
                    value: values[index],
                });
            }
        }
        self.data.qpos_mut().copy_from_slice(&state.qpos);
        self.data.qvel_mut().copy_from_slice(&state.qvel);
        // Neither the warm start nor the last control may leak into what
        // follows: acceleration-level observations (touch sensors) depend on
        // the control, so it is zero until the next step, as after a reset.
        self.data.qacc_warmstart_mut().fill(0.0);
        self.data.ctrl_mut().fill(0.0);
        self.data.forward();
        Ok(())
    }
}

impl MjSim {
    /// A second simulation of the same model (with any edits made to it so
    /// far) and fresh data.
    /// The bodies seen from the side (the x-z plane), drawn from their
    /// geoms: capsules and cylinders as their axes, boxes as outlines,
    /// spheres as short crosses, planes as the ground line. Invisible
    /// geoms (alpha 0) are left out.
    pub fn side_view(&self) -> Vec<Segment> {
        let (model, data) = (self.model(), self.data());
        let (types, sizes, rgba) = (model.geom_type(), model.geom_size(), model.geom_rgba());
        let (positions, frames) = (data.geom_xpos(), data.geom_xmat());
        let mut out = Vec::new();
        for g in 0..types.len() {
            if rgba[g][3] == 0.0 {
                continue;
            }
            let (p, m, size) = (positions[g], frames[g], sizes[g]);
            let at = |u: f64, w: f64, axis_u: usize, axis_w: usize| {
                // Local axes are the columns of the row-major rotation.
                [
                    p[0] + u * m[axis_u] + w * m[axis_w],
                    p[2] + u * m[6 + axis_u] + w * m[6 + axis_w],
                ]
            };
            match types[g] {
                MjtGeomBase::mjGEOM_CAPSULE | MjtGeomBase::mjGEOM_CYLINDER => {
                    out.push([at(0.0, -size[1], 0, 2), at(0.0, size[1], 0, 2)]);
                }
                MjtGeomBase::mjGEOM_BOX => {
                    let corners = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                        .map(|(u, w)| at(u * size[0], w * size[2], 0, 2));
                    for i in 0..4 {
                        out.push([corners[i], corners[(i + 1) % 4]]);
                    }
                }
                MjtGeomBase::mjGEOM_SPHERE | MjtGeomBase::mjGEOM_ELLIPSOID => {
                    let r = size[0];
                    out.push([[p[0] - r, p[2]], [p[0] + r, p[2]]]);
                    out.push([[p[0], p[2] - r], [p[0], p[2] + r]]);
                }
                MjtGeomBase::mjGEOM_PLANE => {
                    // An infinite plane (size 0) is drawn 4 m wide.
                    let half = if size[0] > 0.0 { size[0].min(20.0) } else { 2.0 };
                    out.push([[p[0] - half, p[2]], [p[0] + half, p[2]]]);
                }
                _ => {}
            }
        }
        out
    }

    pub fn duplicate(&self) -> MjSim {
        Self {
            data: MjData::new(Box::new(self.model().clone())),
        }
    }

    /// Physics steps per control step of a task with control period `dt`.
    pub fn substeps(&self, dt: f64) -> usize {
        (dt / self.timestep()).round() as usize
    }
}
