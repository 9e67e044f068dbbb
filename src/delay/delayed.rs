//! The delayed environment: what an agent sees when observations arrive
//! late, with the paper's semantics.
//!
//! Time t counts the actions taken since the reset. The wrapped environment
//! produces o_0 at the reset and o_{k+1} with reward r_{k+1} when action a_k
//! is taken. Each observation is given a delay when it is produced (drawn
//! from the delay distribution; a constant d gives every one the same) and
//! *arrives* at
//!
//! ```text
//! arrival_k = max(k + delay_k, arrival_{k-1})
//! ```
//!
//! so observations arrive in the order they were made, as through a FIFO
//! channel: one that would overtake an earlier one waits for it and both
//! arrive together. At time t the agent holds the newest arrived
//! observation o_{k_t}, and the reward it reports is the sum of the rewards
//! of the observations that arrived at t (so over an episode the agent is
//! paid the undelayed return). For a constant delay d this is exactly the
//! reference's rule o_{max(0, t - d)}.
//!
//! The reset observation o_0 is shown at once (t = 0, `is_new`), but it
//! counts as arriving at delay_0: until then the policy may not act and the
//! wrapper takes uniformly random actions (for a constant d: t < d), and
//! from t = 1 to delay_0 the agent is shown o_0 again, not new.
//!
//! The action history handed to the agent is [a_{k_t - 1}, a_{k_t}, ...,
//! a_{t-1}]: the action before the delivered observation (zeros for o_0; the
//! RSSM's posterior update needs it) and the t - k_t pending actions.
//!
//! The true end of an episode (the wrapped environment's terminal or
//! truncated step T) reaches the agent when o_T arrives. Actions taken in
//! between are recorded in the history but not executed: the wrapped
//! environment is not stepped after its end.
//!
//! [`DelayedEnv::set_delay`] changes the distribution while running: the
//! observations that have not arrived yet get new delays (drawn from the new
//! distribution, arriving no earlier than the next step). A longer delay
//! holds them back; a shorter one releases the backlog at the next step, and
//! the agent gets the newest.
//!
//! For the trainer, every observation becomes a [`Transition`] in undelayed
//! alignment once it has arrived and its own action has been taken, with the
//! actions really executed from it until it arrived (`action_next`, padded
//! to the maximum delay) and that delay.

use rand::SeedableRng;

use super::DelaySampler;
use crate::env::{Env, EnvError, EnvSpec, Step, TaskRng};

/// What one step of the delayed environment tells the agent (the
/// observation itself is read with [`DelayedEnv::observation`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DelayedStep {
    /// Sum of the rewards of the observations that arrived at this step.
    pub reward: f64,
    /// A new observation arrived.
    pub is_new: bool,
    /// The delivered observation ends the episode (terminal or truncated).
    pub is_last: bool,
    /// The delivered observation is terminal.
    pub is_terminal: bool,
    /// The action was replaced by a uniformly random one, because the
    /// policy may not act yet.
    pub random_action: bool,
}

/// The agent's action history: the action before the delivered
/// observation and the pending actions, flattened.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActionHistory<'a> {
    pub previous: &'a [f64],
    /// a_{k_t} .. a_{t-1}, `action_dim` values each.
    pub pending: &'a [f64],
}

/// One undelayed step for the replay buffer, in Dreamer's alignment: o_k
/// with the reward that led to it and the action taken at it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transition<'a> {
    /// k, the environment time of the observation.
    pub time: usize,
    pub obs: &'a [f64],
    /// The camera picture of o_k, for pixel observations (else empty).
    pub frame: &'a [u8],
    /// a_k (zeros for the last observation of an episode: nothing is
    /// executed after it).
    pub action: &'a [f64],
    /// r_k (0 at the reset).
    pub reward: f64,
    pub is_first: bool,
    pub is_last: bool,
    pub is_terminal: bool,
    /// a_k .. a_{k+delay-1}, the actions executed from o_k until it
    /// arrived, then zeros up to `max_delay` actions.
    pub action_next: &'a [f64],
    /// Steps o_k took to arrive.
    pub delay: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum DelayError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("delay {got} exceeds the maximum delay {max} this environment was made for")]
    TooLong { got: usize, max: usize },
    #[error("the episode is over (its end reached the agent): reset first")]
    EpisodeOver,
}

/// The numbers an agent reads from an observation: the vector, or for
/// pixel observations the frame's bytes (0 to 255). Clears `out` first.
pub fn agent_input(obs: &[f64], frame: &[u8], out: &mut Vec<f32>) {
    out.clear();
    out.extend(obs.iter().map(|&v| v as f32));
    out.extend(frame.iter().map(|&v| f32::from(v)));
}

/// An environment seen through observation delay.
pub struct DelayedEnv<E: Env> {
    env: E,
    spec: EnvSpec,
    sampler: DelaySampler,
    max_delay: usize,
    delay_rng: TaskRng,
    action_rng: TaskRng,
    /// o_0 .. o_n of this episode, flattened (n = observations produced).
    observations: Vec<f64>,
    /// The frames of o_0 .. o_n, for pixel observations (else empty).
    frames: Vec<u8>,
    rewards: Vec<f64>,
    arrivals: Vec<usize>,
    /// a_0 .. a_{t-1} as the agent took them, flattened.
    actions: Vec<f64>,
    /// (T, terminated) once the wrapped environment's episode has ended.
    end: Option<(usize, bool)>,
    t: usize,
    /// k_t: the delivered observation.
    delivered: usize,
    next_transition: usize,
    zeros: Vec<f64>,
    action_next: Vec<f64>,
    started: bool,
}

/// Seeds the random-action generator apart from the delays.
const ACTION_STREAM: u64 = 0x9e37_79b9_7f4a_7c15;

impl<E: Env> DelayedEnv<E> {
    /// Wraps `env`; `max_delay` bounds every delay this environment will be
    /// given (also through [`DelayedEnv::set_delay`]) and sets the padding of
    /// `action_next`.
    pub fn new(env: E, sampler: DelaySampler, max_delay: usize) -> Result<Self, DelayError> {
        if sampler.max() > max_delay {
            return Err(DelayError::TooLong {
                got: sampler.max(),
                max: max_delay,
            });
        }
        let spec = env.spec().clone();
        let (obs_dim, action_dim) = (spec.obs_dim(), spec.action_dim());
        let steps = spec.episode_limit + max_delay + 1;
        Ok(Self {
            env,
            sampler,
            max_delay,
            delay_rng: TaskRng::seed_from_u64(0),
            action_rng: TaskRng::seed_from_u64(ACTION_STREAM),
            observations: Vec::with_capacity((spec.episode_limit + 1) * obs_dim),
            frames: Vec::with_capacity((spec.episode_limit + 1) * spec.frame_len()),
            rewards: Vec::with_capacity(spec.episode_limit + 1),
            arrivals: Vec::with_capacity(spec.episode_limit + 1),
            actions: Vec::with_capacity(steps * action_dim),
            end: None,
            t: 0,
            delivered: 0,
            next_transition: 0,
            zeros: vec![0.0; action_dim],
            action_next: vec![0.0; max_delay * action_dim],
            started: false,
            spec,
        })
    }

    /// A constant delay `d`, which is also the maximum.
    pub fn constant(env: E, d: usize) -> Result<Self, DelayError> {
        Self::new(env, DelaySampler::constant(d), d)
    }

    /// The wrapped task's spec (what the agent observes and does).
    pub fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    pub fn max_delay(&self) -> usize {
        self.max_delay
    }

    pub fn sampler(&self) -> &DelaySampler {
        &self.sampler
    }

    /// Starts an episode. `Some(seed)` reseeds the task, the delays and the
    /// random actions (each its own stream); `None` continues them.
    pub fn reset(&mut self, seed: Option<u64>) {
        self.reset_with(seed, |_| Ok(()))
            .expect("a reset that prepares nothing cannot fail");
    }

    /// Starts an episode like [`DelayedEnv::reset`], letting `prepare` change
    /// the wrapped environment (e.g. set a physics state) before the first
    /// observation is taken.
    pub fn reset_with(
        &mut self,
        seed: Option<u64>,
        prepare: impl FnOnce(&mut E) -> Result<(), EnvError>,
    ) -> Result<(), EnvError> {
        if let Some(seed) = seed {
            self.delay_rng = TaskRng::seed_from_u64(seed.wrapping_add(1));
            self.action_rng = TaskRng::seed_from_u64(seed ^ ACTION_STREAM);
        }
        self.env.reset(seed);
        prepare(&mut self.env)?;
        self.observations.clear();
        self.frames.clear();
        self.rewards.clear();
        self.arrivals.clear();
        self.actions.clear();
        self.end = None;
        self.t = 0;
        self.delivered = 0;
        self.next_transition = 0;
        self.started = true;
        let delay = self.sampler.sample(&mut self.delay_rng);
        self.observations.extend_from_slice(self.env.observation());
        self.frames.extend_from_slice(self.env.frame());
        self.rewards.push(0.0);
        self.arrivals.push(delay);
        Ok(())
    }

    /// Takes one action. While the policy may not act ([`may_act`] is
    /// false) the action is replaced by a uniformly random one.
    ///
    /// [`may_act`]: DelayedEnv::may_act
    pub fn step(&mut self, action: &[f64]) -> Result<DelayedStep, DelayError> {
        if !self.started {
            return Err(EnvError::NotReset.into());
        }
        if self.is_over() {
            return Err(DelayError::EpisodeOver);
        }
        crate::env::validate_action(&self.spec, action)?;
        let random_action = !self.may_act();
        if random_action {
            let random = self.spec.action.sample(&mut self.action_rng);
            self.actions.extend_from_slice(&random);
        } else {
            self.actions.extend_from_slice(action);
        }
        if self.end.is_none() {
            let at = self.t * self.spec.action_dim();
            let executed = &self.actions[at..at + self.spec.action_dim()];
            let Step {
                reward,
                terminated,
                truncated,
            } = self.env.step(executed)?;
            let k = self.t + 1;
            let delay = self.sampler.sample(&mut self.delay_rng);
            let previous = *self.arrivals.last().expect("o_0 is there");
            self.observations.extend_from_slice(self.env.observation());
            self.frames.extend_from_slice(self.env.frame());
            self.rewards.push(reward);
            self.arrivals.push((k + delay).max(previous));
            if terminated || truncated {
                self.end = Some((k, terminated));
            }
        }
        self.t += 1;
        let before = self.delivered;
        while self.delivered + 1 < self.arrivals.len() && self.arrivals[self.delivered + 1] <= self.t {
            self.delivered += 1;
        }
        let reward = self.rewards[before + 1..=self.delivered]
            .iter()
            .fold(0.0, |total, r| total + r);
        Ok(DelayedStep {
            reward,
            is_new: self.delivered > before,
            is_last: self.delivered_is_last(),
            is_terminal: self
                .end
                .is_some_and(|(end, terminal)| terminal && end == self.delivered),
            random_action,
        })
    }

    fn delivered_is_last(&self) -> bool {
        self.end.is_some_and(|(end, _)| end == self.delivered)
    }

    /// The end of the episode has reached the agent.
    pub fn is_over(&self) -> bool {
        self.delivered_is_last()
    }

    /// Whether the policy may act now: o_0 has arrived.
    pub fn may_act(&self) -> bool {
        self.started && self.t >= self.arrivals[0]
    }

    /// What the agent sees: the newest arrived observation o_{k_t}.
    pub fn observation(&self) -> &[f64] {
        self.observation_at(self.delivered)
    }

    fn observation_at(&self, k: usize) -> &[f64] {
        let n = self.spec.obs_dim();
        &self.observations[k * n..(k + 1) * n]
    }

    /// The camera picture of the delivered observation (pixel
    /// observations; else empty).
    pub fn frame(&self) -> &[u8] {
        self.frame_at(self.delivered)
    }

    fn frame_at(&self, k: usize) -> &[u8] {
        let n = self.spec.frame_len();
        &self.frames[k * n..(k + 1) * n]
    }

    /// What the agent reads from the delivered observation, into `out`
    /// (see [`agent_input`]).
    pub fn write_input(&self, out: &mut Vec<f32>) {
        agent_input(self.observation(), self.frame(), out);
    }

    /// What the agent would read from the true current observation, for
    /// analysis (see [`agent_input`]).
    pub fn write_true_input(&self, out: &mut Vec<f32>) {
        agent_input(self.true_observation(), self.true_frame(), out);
    }

    /// k_t: the environment time of the delivered observation.
    pub fn obs_time(&self) -> usize {
        self.delivered
    }

    /// t: actions taken since the reset.
    pub fn time(&self) -> usize {
        self.t
    }

    /// The delay the agent is under now: t - k_t.
    pub fn current_delay(&self) -> usize {
        self.t - self.delivered
    }

    pub fn history(&self) -> ActionHistory<'_> {
        let n = self.spec.action_dim();
        let k = self.delivered;
        ActionHistory {
            previous: if k == 0 {
                &self.zeros
            } else {
                &self.actions[(k - 1) * n..k * n]
            },
            pending: &self.actions[k * n..self.t * n],
        }
    }

    /// The undelayed truth, for analysis and display (never for the agent):
    /// the current true observation o_t (after the end: the last one).
    pub fn true_observation(&self) -> &[f64] {
        self.env.observation()
    }

    /// The current true camera picture (pixel observations; else empty).
    pub fn true_frame(&self) -> &[u8] {
        self.env.frame()
    }

    /// The wrapped environment, with the true physics state.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// Changes the delay distribution from the next step on: observations
    /// not yet arrived are given delays from the new one.
    pub fn set_delay(&mut self, sampler: DelaySampler) -> Result<(), DelayError> {
        if sampler.max() > self.max_delay {
            return Err(DelayError::TooLong {
                got: sampler.max(),
                max: self.max_delay,
            });
        }
        self.sampler = sampler;
        if !self.started {
            return Ok(());
        }
        // o_0 has not arrived while the policy may not act yet; it may then
        // arrive now, at the step about to be taken. Later observations
        // arrive at the next step at the earliest: the present has been shown.
        let first = if self.may_act() { self.delivered + 1 } else { 0 };
        for k in first..self.arrivals.len() {
            let delay = self.sampler.sample(&mut self.delay_rng);
            self.arrivals[k] = if k == 0 {
                delay.max(self.t)
            } else {
                (k + delay).max(self.arrivals[k - 1]).max(self.t + 1)
            };
        }
        Ok(())
    }

    /// Hands every transition that has become complete to `sink`, oldest
    /// first, each once.
    pub fn drain_transitions(&mut self, mut sink: impl FnMut(&Transition<'_>)) {
        let n = self.spec.action_dim();
        while self.next_transition < self.arrivals.len() {
            let k = self.next_transition;
            let arrived = self.arrivals[k] <= self.t;
            let is_last = self.end.is_some_and(|(end, _)| end == k);
            if !(arrived && (k < self.t || is_last)) {
                break;
            }
            let executed_until = self.end.map_or(self.t, |(end, _)| end.min(self.t));
            let delay = self.arrivals[k] - k;
            self.action_next.fill(0.0);
            for j in 0..delay.min(self.max_delay) {
                if k + j < executed_until {
                    self.action_next[j * n..(j + 1) * n].copy_from_slice(&self.actions[(k + j) * n..(k + j + 1) * n]);
                }
            }
            let action = if k < executed_until {
                &self.actions[k * n..(k + 1) * n]
            } else {
                &self.zeros[..]
            };
            sink(&Transition {
                time: k,
                obs: &self.observations[k * self.spec.obs_dim()..(k + 1) * self.spec.obs_dim()],
                frame: self.frame_at(k),
                action,
                reward: self.rewards[k],
                is_first: k == 0,
                is_last,
                is_terminal: is_last && self.end.is_some_and(|(_, terminal)| terminal),
                action_next: &self.action_next,
                delay,
            });
            self.next_transition += 1;
        }
    }
}
