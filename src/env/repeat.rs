//! Action repeat: each agent action held for several control steps.

use super::{Env, EnvError, EnvSpec, Step};

/// Repeats each action `repeat` control steps and sums the rewards, stopping
/// early at the end of an episode (as Dreamer's wrapper; DMC training uses
/// 2). Its spec reports the agent's view: dt and the episode limit in agent
/// steps.
pub struct ActionRepeat<E: Env> {
    inner: E,
    repeat: usize,
    spec: EnvSpec,
    elapsed: usize,
}

impl<E: Env> ActionRepeat<E> {
    pub fn new(inner: E, repeat: usize) -> Result<Self, EnvError> {
        if repeat == 0 {
            return Err(EnvError::ActionRepeat(repeat));
        }
        let mut spec = inner.spec().clone();
        spec.dt *= repeat as f64;
        spec.episode_limit = spec.episode_limit.div_ceil(repeat);
        Ok(Self {
            inner,
            repeat,
            spec,
            elapsed: 0,
        })
    }

    pub fn into_inner(self) -> E {
        self.inner
    }
}

impl<E: Env> super::wrappers::Wrapper for ActionRepeat<E> {
    super::wrappers::inner_and_spec!(E);

    fn reset(&mut self, seed: Option<u64>) {
        self.inner.reset(seed);
        self.elapsed = 0;
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, EnvError> {
        let mut total = Step {
            reward: 0.0,
            terminated: false,
            truncated: false,
        };
        for _ in 0..self.repeat {
            let step = self.inner.step(action)?;
            total.reward += step.reward;
            total.terminated = step.terminated;
            total.truncated = step.truncated;
            if step.is_last() {
                break;
            }
        }
        self.elapsed += 1;
        Ok(total)
    }

    fn elapsed_steps(&self) -> usize {
        self.elapsed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::make;

    #[test]
    fn rewards_are_summed_over_the_repeats() {
        let mut plain = make("toy/pendulum").unwrap();
        let mut repeated = ActionRepeat::new(make("toy/pendulum").unwrap(), 3).unwrap();
        plain.reset(Some(7));
        repeated.reset(Some(7));
        let mut expected = 0.0;
        for _ in 0..3 {
            expected += plain.step(&[0.5]).unwrap().reward;
        }
        let got = repeated.step(&[0.5]).unwrap();
        assert_eq!(got.reward, expected);
        assert_eq!(repeated.observation(), plain.observation());
        assert_eq!(repeated.spec().episode_limit, 67);
        assert!((repeated.spec().dt - 0.15).abs() < 1e-12);
    }

    #[test]
    fn the_repeat_stops_at_the_episode_end() {
        let mut env = ActionRepeat::new(make("toy/pendulum").unwrap(), 3).unwrap();
        env.reset(Some(1));
        let mut steps = 0;
        loop {
            steps += 1;
            if env.step(&[0.0]).unwrap().truncated {
                break;
            }
        }
        assert_eq!(steps, 67);
        assert!(ActionRepeat::new(make("toy/pendulum").unwrap(), 0).is_err());
    }
}
