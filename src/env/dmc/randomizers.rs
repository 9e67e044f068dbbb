//! `dm_control/suite/utils/randomizers.py::randomize_limited_and_rotational_joints`,
//! with the joints classified once when the task is made.

use mujoco_rs::prelude::MjtJoint;
use rand::RngExt;
use rand_distr::{Distribution, StandardNormal};

use super::super::{MjSim, TaskRng};

/// numpy's `uniform(low, high)`: `low + (high - low) * U[0, 1)`.
pub(crate) fn uniform(rng: &mut TaskRng, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.random::<f64>()
}

pub(crate) fn normal(rng: &mut TaskRng) -> f64 {
    StandardNormal.sample(rng)
}

/// What the randomizer does with one joint.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Rule {
    /// A limited hinge or slide: uniform in its range.
    Range(f64, f64),
    /// An unlimited hinge: uniform in [-pi, pi).
    Angle,
    /// A limited ball: a rotation about a uniformly random axis by an angle
    /// uniform in [0, limit).
    LimitedBall(f64),
    /// An unlimited ball: uniform on the unit 3-sphere.
    Ball,
    /// A free joint: its quaternion from `rand(4)` normalised (as dm_control
    /// does, knowingly not uniform); its position is kept.
    Free,
}

/// One joint the randomizer writes, in joint id order (the order draws are
/// made in).
#[derive(Clone, Copy, Debug, PartialEq)]
struct JointRule {
    qpos_adr: usize,
    rule: Rule,
}

/// The randomizer for one model. Unlimited slides and limited free joints are
/// left alone, as in dm_control.
#[derive(Clone, Debug)]
pub(crate) struct JointRandomizer {
    joints: Vec<JointRule>,
}

impl JointRandomizer {
    pub(crate) fn new(sim: &MjSim) -> Self {
        let model = sim.model();
        let joints = (0..model.ffi().njnt as usize)
            .filter_map(|j| {
                let limited = model.jnt_limited()[j];
                let [low, high] = model.jnt_range()[j];
                let rule = match (model.jnt_type()[j], limited) {
                    (MjtJoint::mjJNT_HINGE | MjtJoint::mjJNT_SLIDE, true) => Rule::Range(low, high),
                    (MjtJoint::mjJNT_BALL, true) => Rule::LimitedBall(high),
                    (MjtJoint::mjJNT_HINGE, false) => Rule::Angle,
                    (MjtJoint::mjJNT_BALL, false) => Rule::Ball,
                    (MjtJoint::mjJNT_FREE, false) => Rule::Free,
                    _ => return None,
                };
                Some(JointRule {
                    qpos_adr: model.jnt_qposadr()[j] as usize,
                    rule,
                })
            })
            .collect();
        Self { joints }
    }

    /// Draws new positions for the joints into `qpos`.
    pub(crate) fn randomize(&self, rng: &mut TaskRng, qpos: &mut [f64]) {
        use std::f64::consts::PI;
        for joint in &self.joints {
            let at = joint.qpos_adr;
            match joint.rule {
                Rule::Range(low, high) => qpos[at] = uniform(rng, low, high),
                Rule::Angle => qpos[at] = uniform(rng, -PI, PI),
                Rule::LimitedBall(limit) => {
                    let mut axis = [normal(rng), normal(rng), normal(rng)];
                    normalize(&mut axis);
                    let angle = rng.random::<f64>() * limit;
                    qpos[at..at + 4].copy_from_slice(&axis_angle_quat(axis, angle));
                }
                Rule::Ball => {
                    let mut quat = [normal(rng), normal(rng), normal(rng), normal(rng)];
                    normalize(&mut quat);
                    qpos[at..at + 4].copy_from_slice(&quat);
                }
                Rule::Free => {
                    let mut quat: [f64; 4] = std::array::from_fn(|_| rng.random::<f64>());
                    normalize(&mut quat);
                    qpos[at + 3..at + 7].copy_from_slice(&quat);
                }
            }
        }
    }
}

fn normalize(v: &mut [f64]) {
    let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
    for x in v {
        *x /= norm;
    }
}

/// The unit quaternion of a rotation by `angle` about the unit `axis`
/// (MuJoCo's `mju_axisAngle2Quat`).
fn axis_angle_quat(axis: [f64; 3], angle: f64) -> [f64; 4] {
    if angle == 0.0 {
        return [1.0, 0.0, 0.0, 0.0];
    }
    let (s, c) = (angle / 2.0).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_angle_quaternions_are_unit_rotations() {
        assert_eq!(axis_angle_quat([0.0, 0.0, 1.0], 0.0), [1.0, 0.0, 0.0, 0.0]);
        let q = axis_angle_quat([0.0, 0.0, 1.0], std::f64::consts::PI);
        assert!(q[0].abs() < 1e-15 && (q[3] - 1.0).abs() < 1e-15);
        let q = axis_angle_quat([0.6, 0.0, 0.8], 1.0);
        let norm: f64 = q.iter().map(|x| x * x).sum();
        assert!((norm - 1.0).abs() < 1e-15);
    }

    #[test]
    fn uniform_draws_stay_in_range() {
        use rand::SeedableRng;
        let mut rng = TaskRng::seed_from_u64(3);
        for _ in 0..1000 {
            let u = uniform(&mut rng, -0.5, 2.0);
            assert!((-0.5..2.0).contains(&u));
        }
    }
}
