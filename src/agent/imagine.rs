//! Imagination: the world model's prior rolled forward from a batch of
//! start states, an actor choosing the actions. [`imagine`] takes the
//! policy as a closure, so it does not care what the actor reads;
//! [`Imagination`] says where a training update's imagination starts and
//! what its actor reads (the strategy's answer, `agent::starts`).

use std::ops::Range;

use burn::tensor::{Device, Distribution, Tensor};

use super::nets::{Actor, ActorInput, Decision};
use crate::model::rssm::LatentState;
use crate::model::world_model::WorldModel;

/// An imagined trajectory, time-major: states s_0 .. s_L, their features,
/// and the imagined decisions. Decision `i` chose the action executed in
/// state s_{first_action + i}; the actions before `first_action` were given
/// (the real pending actions of a strategy that imagines ahead), so the
/// actor's loss covers steps [first_action, L) and the critic's all of
/// [0, L).
pub struct Imagined {
    pub states: Vec<LatentState>,
    /// `states[t].features()` [N, F], computed once: the actor read them
    /// detached, the heads and the critic read them as they are.
    pub features: Vec<Tensor<2>>,
    /// The entropy of each decision's distribution [N, 1].
    pub entropies: Vec<Tensor<2>>,
    /// The action executed in each state s_0 .. s_{L-1}.
    pub actions: Vec<Tensor<2>>,
    pub first_action: usize,
}

/// The random numbers an imagination consumes, drawn before imagining, on
/// the calling thread, so that the parts of a behaviour update (running on
/// other threads) take the same numbers in whatever order they run: standard
/// normal draws for the actions, [decisions, N, action_dim], and uniform
/// draws for the latents of each prior step, [steps, N, stoch].
#[derive(Clone, Debug)]
pub struct ImaginationNoise {
    actions: Tensor<3>,
    latents: Tensor<3>,
}

impl ImaginationNoise {
    /// Given draws: standard normals for the actions [decisions, N,
    /// action_dim], uniforms for the latents [steps, N, stoch].
    pub fn new(actions: Tensor<3>, latents: Tensor<3>) -> Self {
        Self { actions, latents }
    }

    /// Noise for `decisions` actions and `steps` prior steps of `batch`
    /// trajectories.
    pub fn draw(
        world_model: &WorldModel,
        decisions: usize,
        steps: usize,
        batch: usize,
        action_dim: usize,
        device: &Device,
    ) -> Self {
        Self {
            actions: Tensor::random([decisions, batch, action_dim], Distribution::Normal(0.0, 1.0), device),
            latents: Tensor::random(
                [steps, batch, world_model.rssm.latent_shape().0],
                Distribution::Uniform(0.0, 1.0),
                device,
            ),
        }
    }

    /// How many decisions the noise covers.
    pub fn decisions(&self) -> usize {
        self.actions.dims()[0]
    }

    fn at(noise: &Tensor<3>, j: usize) -> Tensor<2> {
        let [_, n, width] = noise.dims();
        noise.clone().slice([j..j + 1, 0..n, 0..width]).reshape([n, width])
    }

    /// The action draws of decision `j`, [N, action_dim].
    pub(crate) fn action(&self, j: usize) -> Tensor<2> {
        Self::at(&self.actions, j)
    }

    /// The latent draws of prior step `j`, [N, stoch].
    pub(crate) fn latent(&self, j: usize) -> Tensor<2> {
        Self::at(&self.latents, j)
    }

    /// The draws of some rows of the batch.
    pub fn rows(&self, rows: Range<usize>) -> Self {
        let of = |noise: &Tensor<3>| {
            let [steps, _, width] = noise.dims();
            noise.clone().slice([0..steps, rows.clone(), 0..width])
        };
        Self {
            actions: of(&self.actions),
            latents: of(&self.latents),
        }
    }
}

/// Rolls the world model's prior from `start` (detached) for H + d steps,
/// where H is the number of decisions in `noise` and d the number of
/// `pending` actions (d tensors [N, action_dim], executed first, as they
/// are): for j in 0..H + d, s_{j+1} = img_step(s_j, a_j), and for j < H
/// `policy(features of s_j, [a_j .. a_{j+d-1}], draws)` (the first two
/// detached; the draws are decision j's standard normals) decides a_{j+d}.
/// With no pending actions this is the standard rollout: the actor chooses
/// the action of the state it is in.
pub fn imagine(
    world_model: &WorldModel,
    start: LatentState,
    pending: Vec<Tensor<2>>,
    noise: &ImaginationNoise,
    policy: impl Fn(Tensor<2>, &[Tensor<2>], Tensor<2>) -> Decision,
) -> Imagined {
    let horizon = noise.decisions();
    let d = pending.len();
    let mut actions: Vec<Tensor<2>> = pending.into_iter().map(Tensor::detach).collect();
    let start = start.detach();
    let mut features = vec![start.features()];
    let mut states = vec![start];
    let mut entropies = Vec::with_capacity(horizon);
    for j in 0..horizon + d {
        let state = states.last().expect("at least the start");
        if j < horizon {
            let upcoming: Vec<Tensor<2>> = actions[j..j + d].iter().map(|a| a.clone().detach()).collect();
            let decision = policy(features[j].clone().detach(), &upcoming, noise.action(j));
            actions.push(decision.action);
            entropies.push(decision.entropy);
        }
        let next = world_model
            .rssm
            .img_step_with(state, actions[j].clone(), noise.latent(j));
        features.push(next.features());
        states.push(next);
    }
    actions.truncate(horizon + d);
    Imagined {
        states,
        features,
        entropies,
        actions,
        first_action: d,
    }
}

/// Where a training update's imagination starts and what its actor reads.
#[derive(Clone, Debug)]
pub struct Imagination {
    pub start: LatentState,
    /// The executed actions the first d steps take before the actor's
    /// first decision is executed (an actor deciding d steps ahead); none
    /// for the standard rollout.
    pub pending: Vec<Tensor<2>>,
    pub actor_input: ActorInput,
}

impl Imagination {
    /// The standard rollout from `start`.
    pub fn from_states(start: LatentState, actor_input: ActorInput) -> Self {
        Self {
            start,
            pending: Vec::new(),
            actor_input,
        }
    }

    /// How many trajectories start.
    pub fn batch(&self) -> usize {
        self.start.batch()
    }

    /// The actions executed before the actor's first decision is.
    pub fn delay(&self) -> usize {
        self.pending.len()
    }

    /// The same imagination for some of the starts.
    pub fn rows(&self, rows: Range<usize>) -> Self {
        Self {
            start: self.start.rows(rows.clone()),
            pending: self
                .pending
                .iter()
                .map(|a| {
                    let width = a.dims()[1];
                    a.clone().slice([rows.clone(), 0..width])
                })
                .collect(),
            actor_input: self.actor_input,
        }
    }

    /// Imagines with `actor` and the draws in `noise`.
    pub fn imagine(&self, world_model: &WorldModel, actor: &Actor, noise: &ImaginationNoise) -> Imagined {
        imagine(
            world_model,
            self.start.clone(),
            self.pending.clone(),
            noise,
            |features, upcoming, draws| actor.decide(self.actor_input.build(features, upcoming), draws),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::TaskRng;
    use crate::model::ModelConfig;
    use rand::SeedableRng;

    fn nets(extra_inputs: usize) -> (WorldModel, Actor, Device) {
        let device = Device::flex().autodiff();
        let config = ModelConfig::for_tests();
        let mut rng = TaskRng::seed_from_u64(5);
        let world_model = WorldModel::new(&config, 3, None, 2, &mut rng, &device);
        let features = world_model.rssm.feature_size();
        let actor = Actor::new(&config, features + extra_inputs, 2, &mut rng, &device);
        (world_model, actor, device)
    }

    #[test]
    fn imagining_ahead_executes_the_pending_actions_first_and_aligns_the_actor() {
        let (d, h, pad) = (2, 3, 3 * 2);
        let (world_model, actor, device) = nets(pad);
        let start = world_model.rssm.initial(4);
        let pending: Vec<Tensor<2>> = (0..d)
            .map(|i| Tensor::ones([4, 2], &device).mul_scalar(0.5 - i as f64))
            .collect();
        let input = ActorInput { pending_width: pad };
        let noise = ImaginationNoise::draw(&world_model, h, h + d, 4, 2, &device);
        let imagined = imagine(
            &world_model,
            start.clone(),
            pending.clone(),
            &noise,
            |features, upcoming, draws| actor.decide(input.build(features, upcoming), draws),
        );
        // H + d steps, H decisions, the loss from step d on.
        assert_eq!(imagined.states.len(), h + d + 1);
        assert_eq!(
            (imagined.entropies.len(), imagined.actions.len(), imagined.first_action),
            (h, h + d, d)
        );
        for (state, features) in imagined.states.iter().zip(&imagined.features) {
            assert_eq!(state.features().into_data(), features.clone().into_data());
        }
        let deter = |s: &LatentState| s.deter.clone().into_data();
        // s_1 and s_2 follow from the real pending actions (the GRU state
        // is deterministic given the previous state and the action).
        for (j, action) in pending.iter().enumerate() {
            let want = world_model.rssm.img_step(&imagined.states[j], action.clone());
            assert_eq!(deter(&imagined.states[j + 1]), deter(&want), "step {j}");
        }
        // The decision made in s_j is executed d steps later, in s_{j+d};
        // it read s_j and the d actions a_j .. a_{j+d-1}, zero-padded.
        for j in 0..h {
            let mut input = vec![imagined.states[j].features()];
            input.extend(imagined.actions[j..j + d].iter().cloned());
            input.push(Tensor::zeros([4, pad - d * 2], &device));
            let action = actor.decide(Tensor::cat(input, 1), noise.action(j)).action;
            assert_eq!(
                action.into_data(),
                imagined.actions[j + d].clone().into_data(),
                "decision {j}"
            );
            let next = world_model
                .rssm
                .img_step(&imagined.states[j + d], imagined.actions[j + d].clone());
            assert_eq!(deter(&imagined.states[j + d + 1]), deter(&next));
        }
    }

    #[test]
    fn memoryless_reads_the_state_alone_and_no_delay_is_the_standard_rollout() {
        let (world_model, actor, device) = nets(0);
        let start = world_model.rssm.initial(2);
        let pending = vec![Tensor::zeros([2, 2], &device)];
        let alone = ActorInput { pending_width: 0 };
        let noise = ImaginationNoise::draw(&world_model, 4, 5, 2, 2, &device);
        let imagined = imagine(
            &world_model,
            start.clone(),
            pending,
            &noise,
            |features, upcoming, draws| actor.decide(alone.build(features, upcoming), draws),
        );
        for j in 0..4 {
            let action = actor.decide(imagined.states[j].features(), noise.action(j)).action;
            assert_eq!(action.into_data(), imagined.actions[j + 1].clone().into_data());
        }
        let plain = Imagination::from_states(start, alone).imagine(
            &world_model,
            &actor,
            &ImaginationNoise::draw(&world_model, 4, 4, 2, 2, &device),
        );
        assert_eq!((plain.states.len(), plain.first_action), (5, 0));
    }
}
