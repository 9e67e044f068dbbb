//! Acting under delay: the agent's networks on the inference device (no
//! autodiff), with one model state per environment of a batch.
//!
//! Every strategy keeps the posterior at the newest delivered observation
//! o_k. When a newer one arrives, the posterior is brought up to it: the
//! prior through the actions executed in between (when several arrived at
//! once, as random delays allow), then the posterior step with o_k and
//! a_{k-1}. The action then depends on the strategy, given the pending
//! actions a_k .. a_{t-1}: it says how many of them to roll through the
//! prior and how many the actor reads ([`Strategy::pending_use`]; Latent and
//! Agnostic roll through all, Memoryless uses none, Extended reads up to the
//! largest delay it was built for and rolls through the excess), and the
//! actor's input is put together by [`super::nets::ActorInput`].

use burn::tensor::{Device, Tensor, TensorData};

use super::{ActingNets, AgentNets, Shape};
use crate::acting::{Act, ActMode, PolicyInput};
use crate::model::rssm::LatentState;
use crate::strategy::{PendingUse, Strategy};

/// A batch of environments' model states and the networks that act.
pub struct Policy {
    nets: ActingNets,
    /// One row per environment; `None` until the first step.
    state: Option<LatentState>,
    /// Per environment: the time of the observation in the posterior and
    /// the pending actions at the last step.
    folded: Vec<Option<usize>>,
    last_pending: Vec<Vec<f32>>,
}

impl Policy {
    /// A policy for `envs` environments acting with copies of `nets`
    /// (which live on `device`, with or without autodiff) by `strategy`.
    pub fn new(nets: &AgentNets, shape: Shape, strategy: Strategy, device: &Device, envs: usize) -> Self {
        Self {
            nets: ActingNets::new(nets, shape, strategy, device),
            state: None,
            folded: vec![None; envs],
            last_pending: vec![Vec::new(); envs],
        }
    }

    /// Acts with newer networks from now on, keeping the model states.
    pub fn refresh(&mut self, nets: &AgentNets) {
        self.nets.refresh(nets);
    }

    pub fn envs(&self) -> usize {
        self.folded.len()
    }

    pub fn strategy(&self) -> Strategy {
        self.nets.strategy
    }

    /// The model state of every environment (at its delivered observation).
    pub fn state(&self) -> Option<&LatentState> {
        self.state.as_ref()
    }

    fn rows(&self, values: Vec<f32>, width: usize) -> Tensor<2> {
        let n = self.envs();
        Tensor::from_data(TensorData::new(values, [n, width]), &self.nets.device)
    }

    fn mask(&self, flags: impl Iterator<Item = bool>) -> Tensor<2> {
        self.rows(flags.map(|f| f32::from(u8::from(f))).collect(), 1)
    }

    /// Rolls `state` through the prior: step r takes `actions(i, r)` for
    /// environment i while r < `steps[i]`.
    fn roll(&self, state: LatentState, steps: &[usize], action: impl Fn(usize, usize) -> Vec<f32>) -> LatentState {
        let adim = self.nets.shape.action_dim;
        self.nets.world_model.rssm.roll_prior(state, steps, |r| {
            let mut actions = Vec::with_capacity(self.envs() * adim);
            for (i, &n) in steps.iter().enumerate() {
                if r < n {
                    actions.extend(action(i, r));
                } else {
                    actions.extend(std::iter::repeat_n(0.0, adim));
                }
            }
            self.rows(actions, adim)
        })
    }

    /// One step for every environment; returns the actions
    /// [envs x action_dim], each component in [-1, 1].
    pub fn act(&mut self, views: &[PolicyInput], mode: ActMode) -> Vec<f32> {
        let n = self.envs();
        assert_eq!(views.len(), n, "one view per environment");
        let (input_dim, adim) = (self.nets.shape.input_dim(), self.nets.shape.action_dim);
        let slice = |v: &[f32], r: usize| v[r * adim..(r + 1) * adim].to_vec();

        // Bring each posterior up to its newest observation.
        let state = self
            .state
            .take()
            .unwrap_or_else(|| self.nets.world_model.rssm.initial(n));
        let mut between = vec![0usize; n];
        let mut fold = vec![false; n];
        for (i, v) in views.iter().enumerate() {
            if v.episode_start {
                fold[i] = true;
            } else if let Some(k) = self.folded[i]
                && v.obs_time > k
            {
                fold[i] = true;
                between[i] = v.obs_time - k - 1;
            }
        }
        let state = self.roll(state, &between, |i, r| slice(&self.last_pending[i], r));
        let obs: Vec<f32> = views.iter().flat_map(|v| v.obs.iter().copied()).collect();
        let previous: Vec<f32> = views.iter().flat_map(|v| v.previous.iter().copied()).collect();
        let first = self.mask(views.iter().map(|v| v.episode_start));
        let embed = self.nets.world_model.embed(self.rows(obs, input_dim));
        let (post, _) = self
            .nets
            .world_model
            .rssm
            .obs_step(&state, self.rows(previous, adim), embed, &first);
        let state = state.blend(&post, &self.mask(fold.iter().copied()));
        for (i, v) in views.iter().enumerate() {
            if fold[i] {
                self.folded[i] = Some(v.obs_time);
            }
            self.last_pending[i].clone_from(&v.pending);
        }

        // The strategy's action.
        let pending_len: Vec<usize> = views.iter().map(|v| v.pending.len() / adim.max(1)).collect();
        let uses: Vec<PendingUse> = pending_len
            .iter()
            .map(|&p| self.nets.strategy.pending_use(p, self.nets.shape.max_delay))
            .collect();
        let roll: Vec<usize> = uses.iter().map(|u| u.roll).collect();
        let rolled = self.roll(state.clone(), &roll, |i, r| slice(&views[i].pending, r));
        let read: Vec<&[f32]> = views
            .iter()
            .zip(&uses)
            .map(|(v, u)| &v.pending[u.roll * adim..(u.roll + u.read) * adim])
            .collect();
        let features = self.nets.shape.actor_input().build_rows(rolled.features(), &read);
        self.state = Some(state);
        let dist = self.nets.actor.forward(features);
        let chosen = match mode {
            ActMode::Sample => dist.sample(),
            ActMode::Mean => dist.mean,
        };
        chosen
            .clamp(-1.0, 1.0)
            .into_data()
            .try_to_vec::<f32>()
            .expect("actions are f32")
    }
}

impl Act for Policy {
    fn act(&mut self, inputs: &[PolicyInput], mode: ActMode) -> Vec<f32> {
        Policy::act(self, inputs, mode)
    }

    fn envs(&self) -> usize {
        Policy::envs(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ModelConfig;

    fn shape(strategy: Strategy) -> Shape {
        Shape {
            obs_dim: 3,
            frame: None,
            action_dim: 2,
            strategy,
            max_delay: 2,
        }
    }

    fn view(t: usize, d: usize) -> PolicyInput {
        let k = t.saturating_sub(d);
        PolicyInput {
            obs: vec![0.1 * k as f32; 3],
            obs_time: k,
            episode_start: t == 0,
            previous: vec![0.0; 2],
            pending: vec![0.25; 2 * (t - k)],
        }
    }

    #[test]
    fn every_strategy_acts_in_the_unit_box_at_any_delay() {
        let device = Device::flex().autodiff();
        for strategy in Strategy::WORLD_MODEL {
            let nets = AgentNets::new(&ModelConfig::for_tests(), shape(strategy), 0, &device);
            // Delays below, at and beyond the largest Extended was built for.
            for d in [0, 2, 5] {
                let mut policy = Policy::new(&nets, shape(strategy), strategy, &device, 3);
                for t in 0..8 {
                    let views = vec![view(t, d); 3];
                    for mode in [ActMode::Sample, ActMode::Mean] {
                        let mut p = Policy::new(&nets, shape(strategy), strategy, &device, 3);
                        let a = p.act(&views, mode);
                        assert!(a.iter().all(|x| (-1.0..=1.0).contains(x)), "{strategy:?} d={d}: {a:?}");
                    }
                    let a = policy.act(&views, ActMode::Sample);
                    assert_eq!(a.len(), 6);
                }
            }
        }
    }

    #[test]
    fn the_posterior_folds_each_observation_once() {
        let device = Device::flex().autodiff();
        let nets = AgentNets::new(&ModelConfig::for_tests(), shape(Strategy::Latent), 0, &device);
        let mut policy = Policy::new(&nets, shape(Strategy::Latent), Strategy::Latent, &device, 1);
        policy.act(&[view(0, 2)], ActMode::Mean);
        let after_reset = policy.state().unwrap().deter.clone().into_data();
        // o_0 again (not new): the posterior stays.
        policy.act(&[view(1, 2)], ActMode::Mean);
        assert_eq!(policy.state().unwrap().deter.clone().into_data(), after_reset);
        assert_eq!(policy.folded, vec![Some(0)]);
        // o_1 arrives at t = 3.
        policy.act(&[view(3, 2)], ActMode::Mean);
        assert_eq!(policy.folded, vec![Some(1)]);
        assert_ne!(policy.state().unwrap().deter.clone().into_data(), after_reset);
    }
}
