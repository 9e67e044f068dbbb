//! The parts of a training step: collecting experience, updating, evaluating,
//! logging and checkpointing (the loop itself is `Trainer::run`).

use crate::acting::ActMode;
use crate::checkpoint::{self, EvalRecord};
use crate::env::stream_seed;
use crate::episode::{Chooser, mean_std, run_episodes, step_all};
use crate::learner::Metrics;
use metrics::Row;

use super::*;

/// Sums of update metrics over a logging interval.
pub(super) struct MetricSums {
    names: Vec<&'static str>,
    sums: Vec<f64>,
    count: usize,
    pub(super) last: Option<Metrics>,
}

impl MetricSums {
    /// Sums of the metrics `names` (the learner's, in its order).
    pub(super) fn new(names: Vec<&'static str>) -> Self {
        Self {
            sums: vec![0.0; names.len()],
            names,
            count: 0,
            last: None,
        }
    }

    pub(super) fn add(&mut self, metrics: Metrics) {
        for (sum, (_, v)) in self.sums.iter_mut().zip(&metrics) {
            *sum += f64::from(*v);
        }
        self.count += 1;
        self.last = Some(metrics);
    }

    pub(super) fn take_means(&mut self) -> Vec<(&'static str, Option<f64>)> {
        let out = self
            .names
            .iter()
            .zip(&self.sums)
            .map(|(name, sum)| (*name, (self.count > 0).then(|| sum / self.count as f64)))
            .collect();
        self.sums.iter_mut().for_each(|s| *s = 0.0);
        self.count = 0;
        out
    }
}

impl Trainer {
    /// One step of every training environment, its experience stored.
    pub(super) fn collect(&mut self, random: bool) -> Result<(), TrainError> {
        let active = vec![true; self.envs.len()];
        let steps = if random {
            step_all(
                &mut self.envs,
                &active,
                &mut Chooser::Random {
                    rng: &mut self.prefill_rng,
                },
                &mut self.inputs,
            )?
        } else {
            let policy = self.learner.acting();
            step_all(
                &mut self.envs,
                &active,
                &mut Chooser::Policy {
                    policy,
                    mode: ActMode::Sample,
                },
                &mut self.inputs,
            )?
        };
        for (i, (env, step)) in self.envs.iter_mut().zip(steps).enumerate() {
            let step = step.expect("every environment is active");
            self.episode_returns[i] += step.reward;
            self.learner.store(env, i, &self.inputs.views[i], &step)?;
            if env.is_over() {
                self.finished_returns.push(self.episode_returns[i]);
                self.episode_returns[i] = 0.0;
                self.meta.episodes += 1;
                env.reset(None);
            }
        }
        self.meta.env_steps += self.envs.len() as u64;
        Ok(())
    }

    pub(super) fn update_once(&mut self) -> Result<(), TrainError> {
        match self.learner.update() {
            Ok(metrics) => {
                self.sums.add(metrics);
                self.meta.updates = self.learner.updates();
                Ok(())
            }
            Err(source) => Err(TrainError::NonFinite {
                source,
                env_steps: self.meta.env_steps,
                kept: self.last_checkpoint.clone(),
            }),
        }
    }

    /// Plays the evaluation episodes with the current policy.
    pub(super) fn evaluate(&mut self, observer: &mut dyn TrainObserver) -> Result<EvalRecord, TrainError> {
        let episodes = self.eval_envs.len();
        let seeds: Vec<u64> = (0..episodes as u64)
            .map(|j| stream_seed(self.meta.seed, EVAL_STREAM + j))
            .collect();
        let mut policy = self.learner.evaluation_policy(episodes);
        let chooser = Chooser::Policy {
            policy: policy.as_mut(),
            mode: self.meta.eval.mode,
        };
        let results = run_episodes(&mut self.eval_envs, &seeds, chooser)?;
        let returns: Vec<f64> = results.iter().map(|e| e.total_reward).collect();
        let (mean, std) = mean_std(&returns);
        let record = EvalRecord {
            env_steps: self.meta.env_steps,
            episodes,
            mean_return: mean,
            std_return: std,
        };
        self.meta.evaluations.push(record.clone());
        observer.event(TrainEvent::Evaluated(&record));
        Ok(record)
    }

    pub(super) fn write_row(&mut self, eval: Option<&EvalRecord>) -> Result<(), TrainError> {
        let wall = self.wall_seconds();
        let (steps0, updates0, wall0) = self.last_log;
        let dt = (wall - wall0).max(1e-9);
        let train_return = (!self.finished_returns.is_empty()).then(|| mean_std(&self.finished_returns).0);
        self.finished_returns.clear();
        let mut row: Row = vec![
            ("env_steps", Some(self.meta.env_steps as f64)),
            ("updates", Some(self.learner.updates() as f64)),
            ("episodes", Some(self.meta.episodes as f64)),
            ("wall_seconds", Some(wall)),
            ("env_steps_per_second", Some((self.meta.env_steps - steps0) as f64 / dt)),
            (
                "updates_per_second",
                Some((self.learner.updates() - updates0) as f64 / dt),
            ),
            ("train_return", train_return),
            ("eval_return", eval.map(|e| e.mean_return)),
            ("eval_return_std", eval.map(|e| e.std_return)),
            ("replay_steps", Some(self.learner.experience() as f64)),
        ];
        row.extend(self.sums.take_means());
        // All of the interval random prefill: no update, and no step past it.
        let prefill = self.learner.updates() == updates0 && self.meta.env_steps <= self.prefill_until;
        self.last_log = (self.meta.env_steps, self.learner.updates(), wall);
        self.log.write(&row, prefill).map_err(|source| TrainError::Io {
            path: self.log.dir().to_path_buf(),
            source,
        })
    }

    pub(super) fn save_checkpoint(&mut self, observer: &mut dyn TrainObserver) -> Result<(), TrainError> {
        self.meta.wall_seconds = self.wall_seconds();
        self.learner.record(&mut self.meta);
        let dir = self.checkpoint_dir();
        let (learner, with_experience) = (&self.learner, self.options.save_replay);
        checkpoint::save(&dir, &self.meta, |tmp| learner.write_checkpoint(tmp, with_experience))?;
        self.last_checkpoint = Some(dir.clone());
        observer.event(TrainEvent::Checkpointed(&dir));
        Ok(())
    }
}

/// The first multiple of `every` above `now` (`u64::MAX` when `every` is 0).
pub(super) fn next_multiple(now: u64, every: u64) -> u64 {
    now.checked_div(every).map_or(u64::MAX, |k| (k + 1) * every)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cadences_fall_on_multiples() {
        assert_eq!(next_multiple(0, 100), 100);
        assert_eq!(next_multiple(100, 100), 200);
        assert_eq!(next_multiple(150, 100), 200);
        assert_eq!(next_multiple(5, 0), u64::MAX);
        assert_eq!(log_interval(5_000), 100);
        assert_eq!(log_interval(10_000_000), 5_000);
    }
}
