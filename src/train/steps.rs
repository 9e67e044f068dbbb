//! The parts of a training step: collecting experience, updating, evaluating,
//! logging and checkpointing (the loop itself is `Trainer::run`).

use crate::agent::UpdateMetrics;
use crate::agent::nets::to_agent_action;
use crate::agent::policy::ActMode;
use crate::agent::policy::Policy;
use crate::checkpoint::{self, CheckpointMeta, EvalRecord};
use crate::delay::Transition;
use crate::env::stream_seed;
use crate::episode::{AgentEnv, Chooser, mean_std, run_episodes, step_all};
use crate::replay::{Replay, ReplayConfig, ReplayError};
use metrics::Row;

use super::*;

/// Sums of update metrics over a logging interval.
#[derive(Default)]
pub(super) struct MetricSums {
    sums: Vec<f64>,
    count: usize,
    pub(super) last: Option<UpdateMetrics>,
}

impl MetricSums {
    pub(super) fn add(&mut self, m: &UpdateMetrics) {
        let fields = m.fields();
        if self.sums.is_empty() {
            self.sums = vec![0.0; fields.len()];
        }
        for (sum, (_, v)) in self.sums.iter_mut().zip(fields) {
            *sum += f64::from(v);
        }
        self.count += 1;
        self.last = Some(*m);
    }

    pub(super) fn take_means(&mut self) -> Vec<(&'static str, Option<f64>)> {
        let names = UpdateMetrics::default().fields();
        let out = names
            .iter()
            .enumerate()
            .map(|(i, (name, _))| (*name, (self.count > 0).then(|| self.sums[i] / self.count as f64)))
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
            let n = self.envs.len();
            let (shape, strategy) = (self.meta.shape(), self.meta.strategy);
            let policy = self
                .policy
                .get_or_insert_with(|| Policy::new(&self.agent.nets, shape, strategy, self.agent.device(), n));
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
        let (low, high) = (&self.meta.action_low, &self.meta.action_high);
        for (i, (env, step)) in self.envs.iter_mut().zip(steps).enumerate() {
            let step = step.expect("every environment is active");
            self.episode_returns[i] += step.reward;
            store_transitions(env, &mut self.replay, i, low, high)?;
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
        let (batch, seq_len) = (self.meta.train.batch, self.meta.train.seq_len);
        let data = self
            .replay
            .sample(batch, seq_len)
            .expect("checked that the replay can sample");
        match self.agent.update(&data) {
            Ok(metrics) => {
                self.sums.add(&metrics);
                self.meta.updates = self.agent.updates;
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
        let mut policy = Policy::new(
            &self.agent.nets,
            self.meta.shape(),
            self.meta.strategy,
            self.agent.device(),
            episodes,
        );
        let chooser = Chooser::Policy {
            policy: &mut policy,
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
            ("updates", Some(self.agent.updates as f64)),
            ("episodes", Some(self.meta.episodes as f64)),
            ("wall_seconds", Some(wall)),
            ("env_steps_per_second", Some((self.meta.env_steps - steps0) as f64 / dt)),
            ("updates_per_second", Some((self.agent.updates - updates0) as f64 / dt)),
            ("train_return", train_return),
            ("eval_return", eval.map(|e| e.mean_return)),
            ("eval_return_std", eval.map(|e| e.std_return)),
            ("replay_steps", Some(self.replay.len() as f64)),
        ];
        row.extend(self.sums.take_means());
        self.last_log = (self.meta.env_steps, self.agent.updates, wall);
        self.log.write(&row).map_err(|source| TrainError::Io {
            path: self.log.dir().to_path_buf(),
            source,
        })
    }

    pub(super) fn save_checkpoint(&mut self, observer: &mut dyn TrainObserver) -> Result<(), TrainError> {
        self.meta.wall_seconds = self.wall_seconds();
        self.meta.updates = self.agent.updates;
        self.meta.return_scale = self.agent.return_scale;
        let dir = self.checkpoint_dir();
        let replay = self.options.save_replay.then_some(&self.replay);
        checkpoint::save(&dir, &self.meta, &self.agent, replay)?;
        self.last_checkpoint = Some(dir.clone());
        observer.event(TrainEvent::Checkpointed(&dir));
        Ok(())
    }
}

/// Stores the transitions `env` has completed in stream `stream` of
/// `replay`, with their actions (the one taken at each observation and the
/// executed ones after it, `action_next`) in the agent's [-1, 1] space.
pub fn store_transitions(
    env: &mut AgentEnv,
    replay: &mut Replay,
    stream: usize,
    low: &[f64],
    high: &[f64],
) -> Result<(), ReplayError> {
    let action_dim = low.len();
    let mut action = vec![0.0f64; action_dim];
    let mut next = Vec::new();
    let mut scratch = vec![0.0f32; action_dim];
    let mut failure = None;
    env.drain_transitions(|t: &Transition<'_>| {
        to_agent_action(t.action, low, high, &mut scratch);
        action.iter_mut().zip(&scratch).for_each(|(a, s)| *a = f64::from(*s));
        if t.is_last {
            // Nothing is executed after the end.
            action.fill(0.0);
        }
        next.clear();
        for executed in t.action_next.chunks(action_dim.max(1)) {
            to_agent_action(executed, low, high, &mut scratch);
            next.extend(scratch.iter().map(|&s| f64::from(s)));
        }
        // The padding after the executed actions stays zero.
        let executed = (t.delay * action_dim).min(next.len());
        next[executed..].iter_mut().for_each(|v| *v = 0.0);
        let stored = Transition {
            action: &action,
            action_next: &next,
            ..*t
        };
        if let Err(e) = replay.insert(stream, &stored)
            && failure.is_none()
        {
            failure = Some(e);
        }
    });
    failure.map_or(Ok(()), Err)
}

/// The replay's sizes for a run.
pub(super) fn replay_config(meta: &CheckpointMeta) -> ReplayConfig {
    let needed = meta.train.env_steps.max((meta.train.batch * meta.train.seq_len) as u64);
    ReplayConfig {
        capacity: needed.min(MAX_REPLAY_STEPS) as usize,
        obs_dim: meta.obs_dim,
        action_dim: meta.action_dim,
        max_delay: meta.train.max_delay,
        streams: meta.train.envs,
        frame_len: meta.frame.map_or(0, |f| f.len()),
    }
}

/// The first multiple of `every` above `now` (`u64::MAX` when `every` is 0).
pub(super) fn next_multiple(now: u64, every: u64) -> u64 {
    now.checked_div(every).map_or(u64::MAX, |k| (k + 1) * every)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::delay::Observability;

    #[test]
    fn stored_action_next_is_what_was_executed_under_delay() {
        let d = 3;
        let mut env = agent_env(
            "toy/pendulum",
            TaskParams::default(),
            1,
            &Observability::Full,
            None,
            &DelaySpec::Constant(d),
            5,
        )
        .unwrap();
        let mut replay = Replay::new(
            ReplayConfig {
                capacity: 100,
                obs_dim: 3,
                action_dim: 1,
                max_delay: 5,
                streams: 1,
                frame_len: 0,
            },
            0,
        )
        .unwrap();
        env.reset(Some(4));
        let (low, high) = ([-2.0], [2.0]);
        let mut executed = Vec::new();
        for t in 0..30 {
            // Torques in [-2, 2]; the agent's view is torque / 2.
            let torque = ((t as f64) * 0.7).sin() * 2.0;
            let step = env.step(&[torque]).unwrap();
            // Before o_0 arrives the wrapper acts at random: read back what ran.
            let ran = env.history().pending.last().copied().unwrap_or(torque);
            assert!(step.random_action || (ran - torque).abs() < 1e-12);
            executed.push(ran / 2.0);
            store_transitions(&mut env, &mut replay, 0, &low, &high).unwrap();
        }
        // Every stored step k has a_k and a_k .. a_{k+d-1} in action_next.
        let batch = replay.sample(1, 20).unwrap();
        for step in 0..20 {
            let k = batch.time[step] as usize;
            assert!((f64::from(batch.action[step]) - executed[k]).abs() < 1e-6);
            let next = batch.action_next_at(0, step);
            for (j, a) in next.iter().enumerate() {
                let want = if j < d { executed[k + j] } else { 0.0 };
                assert!((f64::from(*a) - want).abs() < 1e-6, "k={k} j={j}: {a} vs {want}");
            }
            assert_eq!(batch.delay[step], d as u32);
        }
    }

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
