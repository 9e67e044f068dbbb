//! The classic pendulum swing-up (Gymnasium's `Pendulum-v1` dynamics and
//! reward): a dense reward, one continuous torque.

use rand::RngExt;

use crate::env::{ActionSpace, EnvSpec, FieldKind, ObsField, Task, TaskRng};

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const GRAVITY: f64 = 10.0;
const MASS: f64 = 1.0;
const LENGTH: f64 = 1.0;

/// Angle in [-pi, pi).
fn normalize_angle(x: f64) -> f64 {
    use std::f64::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

pub struct Pendulum {
    spec: EnvSpec,
    theta: f64,
    theta_dot: f64,
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    pub const NAME: &'static str = "toy/pendulum";

    pub fn new() -> Self {
        Self {
            spec: EnvSpec {
                name: Self::NAME.to_string(),
                obs_fields: vec![
                    ObsField::new("cos(theta)", 1, FieldKind::Position),
                    ObsField::new("sin(theta)", 1, FieldKind::Position),
                    ObsField::new("theta_dot", 1, FieldKind::Velocity),
                ],
                action: ActionSpace::Continuous {
                    low: vec![-MAX_TORQUE],
                    high: vec![MAX_TORQUE],
                },
                dt: DT,
                episode_limit: 200,
                frame: None,
            },
            theta: 0.0,
            theta_dot: 0.0,
        }
    }

    /// The angle from upright (0) and the angular velocity.
    pub fn angle_and_velocity(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }
}

impl Task for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, rng: &mut TaskRng) {
        use std::f64::consts::PI;
        self.theta = rng.random_range(-PI..PI);
        self.theta_dot = rng.random_range(-1.0..1.0);
    }

    fn step(&mut self, action: &[f64], _rng: &mut TaskRng) -> (f64, bool) {
        // As the reference, the torque is clipped to the bounds.
        let u = action[0].clamp(-MAX_TORQUE, MAX_TORQUE);
        let (th, thdot) = (self.theta, self.theta_dot);
        let cost = normalize_angle(th).powi(2) + 0.1 * thdot * thdot + 0.001 * u * u;
        let thdot = (thdot + (3.0 * GRAVITY / (2.0 * LENGTH) * th.sin() + 3.0 / (MASS * LENGTH * LENGTH) * u) * DT)
            .clamp(-MAX_SPEED, MAX_SPEED);
        self.theta = th + thdot * DT;
        self.theta_dot = thdot;
        (-cost, false)
    }

    fn observe(&self, obs: &mut [f64]) {
        obs[0] = self.theta.cos();
        obs[1] = self.theta.sin();
        obs[2] = self.theta_dot;
    }

    /// The rod from the pivot; theta = 0 points up.
    fn sketch(&self) -> Vec<crate::env::Segment> {
        vec![[[0.0, 0.0], [LENGTH * self.theta.sin(), LENGTH * self.theta.cos()]]]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::{Env, TaskEnv};
    use rand::SeedableRng;

    fn rng() -> TaskRng {
        TaskRng::seed_from_u64(0)
    }

    #[test]
    fn upright_and_still_is_the_best_state() {
        let mut p = Pendulum::new();
        p.theta = 0.0;
        p.theta_dot = 0.0;
        let (reward, terminated) = p.step(&[0.0], &mut rng());
        assert_eq!(reward, 0.0);
        assert!(!terminated);
        // Upright is an unstable equilibrium: it stays there without torque.
        assert_eq!(p.angle_and_velocity(), (0.0, 0.0));
    }

    #[test]
    fn the_sketch_is_the_rod_from_the_pivot() {
        let mut p = Pendulum::new();
        p.theta = std::f64::consts::FRAC_PI_2;
        let [from, to] = p.sketch()[0];
        assert_eq!(from, [0.0, 0.0]);
        assert!((to[0] - 1.0).abs() < 1e-12 && to[1].abs() < 1e-12);
    }

    #[test]
    fn hanging_down_costs_pi_squared() {
        let mut p = Pendulum::new();
        p.theta = std::f64::consts::PI;
        let (reward, _) = p.step(&[0.0], &mut rng());
        assert!((reward + std::f64::consts::PI.powi(2)).abs() < 1e-12);
    }

    #[test]
    fn speed_is_limited_and_torque_clipped() {
        let mut p = Pendulum::new();
        p.theta = 1.0;
        for _ in 0..100 {
            p.step(&[1e6], &mut rng());
            assert!(p.theta_dot.abs() <= MAX_SPEED);
        }
        let mut a = Pendulum::new();
        let mut b = Pendulum::new();
        a.theta = 0.5;
        b.theta = 0.5;
        a.step(&[2.0], &mut rng());
        b.step(&[50.0], &mut rng());
        assert_eq!(a.angle_and_velocity(), b.angle_and_velocity());
    }

    #[test]
    fn episodes_truncate_at_200_steps() {
        let mut env = TaskEnv::new(Pendulum::new());
        env.reset(Some(3));
        for t in 1..=200 {
            let step = env.step(&[0.0]).unwrap();
            assert_eq!(step.truncated, t == 200);
        }
    }
}
