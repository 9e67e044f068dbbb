//! Partial observability for the paper's study: an observation wrapper
//! that removes a fraction of the velocity components.

use rand::SeedableRng;
use rand::seq::SliceRandom;

use serde::{Deserialize, Serialize};

use super::{Env, EnvError, EnvSpec, ObsField, PhysicsState, Step, TaskRng};

/// What a mask does with the components it masks.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum MaskMode {
    /// Remove the components: the observation gets shorter.
    #[default]
    Drop,
    /// Set the components to zero: the observation keeps its length.
    Zero,
}

#[derive(Debug, thiserror::Error)]
pub enum MaskError {
    #[error("task `{0}` does not say which of its observation components are velocities, so it cannot mask them")]
    NoVelocities(String),
    #[error("the masked fraction rho = {0} must lie in [0, 1]")]
    Rho(f64),
}

/// Masks k = round(rho * n) of a task's n velocity components (rounding
/// half away from zero), chosen by a permutation seeded with `seed`: drops
/// them (the observation gets shorter) or zeroes them.
pub struct VelocityMask<E: Env> {
    inner: E,
    spec: EnvSpec,
    /// Per component of the inner observation: kept or masked.
    masked: Vec<bool>,
    mode: MaskMode,
    obs: Vec<f64>,
}

impl<E: Env> VelocityMask<E> {
    pub fn new(inner: E, rho: f64, mode: MaskMode, seed: u64) -> Result<Self, MaskError> {
        if !(0.0..=1.0).contains(&rho) {
            return Err(MaskError::Rho(rho));
        }
        let inner_spec = inner.spec().clone();
        let mut velocities = inner_spec.velocity_indices();
        if velocities.is_empty() {
            return Err(MaskError::NoVelocities(inner_spec.name.clone()));
        }
        let count = (rho * velocities.len() as f64).round() as usize;
        velocities.shuffle(&mut TaskRng::seed_from_u64(seed));
        let mut masked = vec![false; inner_spec.obs_dim()];
        for &i in &velocities[..count] {
            masked[i] = true;
        }
        let mut spec = inner_spec;
        if mode == MaskMode::Drop {
            let mut start = 0;
            let mut fields = Vec::new();
            for field in &spec.obs_fields {
                let kept = masked[start..start + field.size].iter().filter(|m| !**m).count();
                start += field.size;
                if kept > 0 {
                    fields.push(ObsField {
                        size: kept,
                        ..field.clone()
                    });
                }
            }
            spec.obs_fields = fields;
        }
        let obs = vec![0.0; spec.obs_dim()];
        let mut env = Self {
            inner,
            spec,
            masked,
            mode,
            obs,
        };
        env.refresh();
        Ok(env)
    }

    /// The inner observation's indices that are masked.
    pub fn masked_indices(&self) -> Vec<usize> {
        (0..self.masked.len()).filter(|&i| self.masked[i]).collect()
    }

    fn refresh(&mut self) {
        let source = self.inner.observation();
        match self.mode {
            MaskMode::Drop => {
                let mut at = 0;
                for (value, masked) in source.iter().zip(&self.masked) {
                    if !masked {
                        self.obs[at] = *value;
                        at += 1;
                    }
                }
            }
            MaskMode::Zero => {
                for ((out, value), masked) in self.obs.iter_mut().zip(source).zip(&self.masked) {
                    *out = if *masked { 0.0 } else { *value };
                }
            }
        }
    }
}

impl<E: Env> super::wrappers::Wrapper for VelocityMask<E> {
    super::wrappers::inner_and_spec!(E);

    fn reset(&mut self, seed: Option<u64>) {
        self.inner.reset(seed);
        self.refresh();
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let step = self.inner.step(action)?;
        self.refresh();
        Ok(step)
    }

    fn observation(&self) -> &[f64] {
        &self.obs
    }

    fn set_physics_state(&mut self, state: &PhysicsState) -> Result<(), EnvError> {
        self.inner.set_physics_state(state)?;
        self.refresh();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make;

    #[test]
    fn masks_round_rho_times_the_velocities() {
        for (rho, masked) in [(0.0, 0), (0.2, 2), (0.5, 5), (0.6, 5), (1.0, 9)] {
            let env = VelocityMask::new(make("gym/HalfCheetah-v4").unwrap(), rho, MaskMode::Drop, 1).unwrap();
            assert_eq!(env.masked_indices().len(), masked, "rho {rho}");
            assert!(env.masked_indices().iter().all(|i| (8..17).contains(i)));
            assert_eq!(env.spec().obs_dim(), 17 - masked);
            assert_eq!(env.spec().velocity_indices().len(), 9 - masked);
        }
    }

    #[test]
    fn drop_removes_and_zero_blanks_the_same_components() {
        let mut dropped = VelocityMask::new(make("gym/HalfCheetah-v4").unwrap(), 0.4, MaskMode::Drop, 7).unwrap();
        let mut zeroed = VelocityMask::new(make("gym/HalfCheetah-v4").unwrap(), 0.4, MaskMode::Zero, 7).unwrap();
        let mut truth = make("gym/HalfCheetah-v4").unwrap();
        for env in [&mut dropped as &mut dyn Env, &mut zeroed, &mut *truth] {
            env.reset(Some(3));
            env.step(&[0.5; 6]).unwrap();
        }
        let masked = zeroed.masked_indices();
        assert_eq!(masked, dropped.masked_indices());
        let kept: Vec<f64> = (0..17)
            .filter(|i| !masked.contains(i))
            .map(|i| truth.observation()[i])
            .collect();
        assert_eq!(dropped.observation(), &kept[..]);
        for i in 0..17 {
            let want = if masked.contains(&i) {
                0.0
            } else {
                truth.observation()[i]
            };
            assert_eq!(zeroed.observation()[i], want);
        }
    }

    #[test]
    fn the_seed_chooses_the_components() {
        let a = VelocityMask::new(make("gym/HalfCheetah-v4").unwrap(), 0.4, MaskMode::Drop, 1).unwrap();
        let b = VelocityMask::new(make("gym/HalfCheetah-v4").unwrap(), 0.4, MaskMode::Drop, 2).unwrap();
        let c = VelocityMask::new(make("gym/HalfCheetah-v4").unwrap(), 0.4, MaskMode::Drop, 1).unwrap();
        assert_eq!(a.masked_indices(), c.masked_indices());
        assert_ne!(a.masked_indices(), b.masked_indices());
    }

    #[test]
    fn tasks_without_velocities_and_bad_rho_are_refused() {
        let err = VelocityMask::new(make("toy/hardness-mdp").unwrap(), 0.5, MaskMode::Drop, 0)
            .err()
            .unwrap();
        assert!(err.to_string().contains("does not say which"), "{err}");
        assert!(VelocityMask::new(make("gym/Swimmer-v4").unwrap(), 1.5, MaskMode::Drop, 0).is_err());
    }
}
