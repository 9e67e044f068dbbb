//! Actor and critic of DreamerV3 (2023) for continuous actions, trained on
//! imagined trajectories: the actor by backpropagation through the learned
//! dynamics with return normalisation and an entropy bonus, the critic on
//! two-hot lambda returns regularised towards a slow copy of itself.
//!
//! Actions live in [-1, 1] per component here; environments with other
//! bounds are reached through [`to_env_action`].

use std::ops::Range;

use crate::model::activation::{sigmoid, tanh};
use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::{Device, Distribution, Tensor};

use crate::env::TaskRng;
use crate::model::ModelConfig;
use crate::model::dist::{ReturnScale, TwoHot, lambda_returns};
use crate::model::optim::{split_rows, sum_gradients};
use crate::model::rssm::LatentState;
use crate::model::world_model::{Head, WorldModel};
use rayon::prelude::*;

/// Maps an agent action in [-1, 1] (clipped first) to the environment's
/// bounds [low, high].
pub fn to_env_action(action: &[f32], low: &[f64], high: &[f64]) -> Vec<f64> {
    action
        .iter()
        .zip(low.iter().zip(high))
        .map(|(a, (l, h))| l + (f64::from(a.clamp(-1.0, 1.0)) + 1.0) / 2.0 * (h - l))
        .collect()
}

/// The inverse of [`to_env_action`]: an environment action as the agent
/// sees it, in [-1, 1] for actions within the bounds, written into `out`.
pub fn to_agent_action(action: &[f64], low: &[f64], high: &[f64], out: &mut [f32]) {
    for (o, (a, (l, h))) in out.iter_mut().zip(action.iter().zip(low.iter().zip(high))) {
        *o = if h > l {
            (2.0 * (a - l) / (h - l) - 1.0) as f32
        } else {
            0.0
        };
    }
}

/// The policy: Normal(tanh(mu), sigma) per action component, with
/// sigma = 0.9 sigmoid(s + 2) + 0.1.
#[derive(Module, Debug)]
pub struct Actor {
    head: Head,
    pub action_dim: usize,
}

/// The policy's distribution for a batch: means and standard deviations
/// [B, action_dim].
#[derive(Clone, Debug)]
pub struct ActionDist {
    pub mean: Tensor<2>,
    pub std: Tensor<2>,
}

impl ActionDist {
    /// A reparameterised sample (gradients flow to mean and std).
    pub fn sample(&self) -> Tensor<2> {
        self.sample_with(Tensor::random(
            self.mean.dims(),
            Distribution::Normal(0.0, 1.0),
            &self.mean.device(),
        ))
    }

    /// The reparameterised sample for given standard normal `noise`.
    pub fn sample_with(&self, noise: Tensor<2>) -> Tensor<2> {
        self.mean.clone() + self.std.clone() * noise
    }

    /// Entropy summed over action components [B].
    pub fn entropy(&self) -> Tensor<1> {
        let [b, _] = self.std.dims();
        let half_log_two_pi_e = 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln();
        self.std
            .clone()
            .log()
            .add_scalar(half_log_two_pi_e)
            .sum_dim(1)
            .reshape([b])
    }
}

impl Actor {
    pub fn new(config: &ModelConfig, features: usize, action_dim: usize, rng: &mut TaskRng, device: &Device) -> Self {
        Self {
            head: Head::new(features, config.units, config.layers, 2 * action_dim, 1.0, rng, device),
            action_dim,
        }
    }

    pub fn forward(&self, features: Tensor<2>) -> ActionDist {
        let [b, _] = features.dims();
        let out = self.head.forward(features);
        let mean = tanh(out.clone().slice([0..b, 0..self.action_dim]));
        let raw_std = out.slice([0..b, self.action_dim..2 * self.action_dim]);
        let std = sigmoid(raw_std.add_scalar(2.0)).mul_scalar(0.9).add_scalar(0.1);
        ActionDist { mean, std }
    }
}

/// The critic: a two-hot distribution over symlog-spaced returns.
#[derive(Module, Debug)]
pub struct Critic {
    head: Head,
    bins: usize,
}

impl Critic {
    pub fn new(config: &ModelConfig, features: usize, rng: &mut TaskRng, device: &Device) -> Self {
        // The output layer starts at zero, as the reference's.
        Self {
            head: Head::new(features, config.units, config.layers, config.bins, 0.0, rng, device),
            bins: config.bins,
        }
    }

    pub fn two_hot(&self) -> TwoHot {
        TwoHot::new(self.bins, -20.0, 20.0)
    }

    pub fn logits(&self, features: Tensor<2>) -> Tensor<2> {
        self.head.forward(features)
    }

    /// Expected return [B].
    pub fn value(&self, features: Tensor<2>) -> Tensor<1> {
        self.two_hot().mean(self.logits(features))
    }
}

/// An imagined trajectory, time-major: states s_0 .. s_L and the
/// distributions of the imagined actions. `dists[i]` produced the action
/// executed in state s_{first_action + i}; the actions before
/// `first_action` were given (the real pending actions of Extended and
/// Memoryless), so the actor's loss covers steps [first_action, L) and the
/// critic's all of [0, L).
pub struct Imagined {
    pub states: Vec<LatentState>,
    pub dists: Vec<ActionDist>,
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
    fn action(&self, j: usize) -> Tensor<2> {
        Self::at(&self.actions, j)
    }

    /// The latent draws of prior step `j`, [N, stoch].
    fn latent(&self, j: usize) -> Tensor<2> {
        Self::at(&self.latents, j)
    }

    /// The draws of some rows of the batch.
    fn rows(&self, rows: Range<usize>) -> Self {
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

/// Rolls the world model's prior from `start` (detached), acting with
/// `actor` in each state, one step per decision in `noise`.
pub fn imagine(world_model: &WorldModel, actor: &Actor, start: LatentState, noise: &ImaginationNoise) -> Imagined {
    let horizon = noise.decisions();
    let mut states = vec![start.detach()];
    let mut dists = Vec::with_capacity(horizon);
    let mut actions = Vec::with_capacity(horizon);
    for j in 0..horizon {
        let state = states.last().expect("at least the start");
        let dist = actor.forward(state.features().detach());
        let action = dist.sample_with(noise.action(j));
        let next = world_model.rssm.img_step_with(state, action.clone(), noise.latent(j));
        dists.push(dist);
        actions.push(action);
        states.push(next);
    }
    Imagined {
        states,
        dists,
        actions,
        first_action: 0,
    }
}

/// Imagination for an actor that decides d steps ahead (Extended reads
/// the state and the d actions still to execute, Memoryless the state
/// only): from s_0 with the real pending actions a_0 .. a_{d-1}
/// (`pending`, d tensors [N, action_dim]), for j in 0..H + d,
/// s_{j+1} = img_step(s_j, a_j), and for j < H (the decisions in `noise`,
/// which needs H + d prior steps) the actor in s_j picks a_{j+d}. `extended_pad` is the actor's whole
/// action input (max_delay x action_dim): Extended's inputs are
/// zero-padded to it.
pub fn imagine_ahead(
    world_model: &WorldModel,
    actor: &Actor,
    start: LatentState,
    pending: Vec<Tensor<2>>,
    noise: &ImaginationNoise,
    extended_pad: Option<usize>,
) -> Imagined {
    let horizon = noise.decisions();
    let d = pending.len();
    let mut actions: Vec<Tensor<2>> = pending.into_iter().map(Tensor::detach).collect();
    let mut states = vec![start.detach()];
    let mut dists = Vec::with_capacity(horizon);
    for j in 0..horizon + d {
        let state = states.last().expect("at least the start");
        if j < horizon {
            let features = state.features().detach();
            let input = match extended_pad {
                None => features,
                Some(width) => {
                    let n = features.dims()[0];
                    let mut parts = vec![features];
                    parts.extend(actions[j..j + d].iter().map(|a| a.clone().detach()));
                    let used = d * actor.action_dim;
                    if width > used {
                        parts.push(Tensor::zeros([n, width - used], &parts[0].device()));
                    }
                    Tensor::cat(parts, 1)
                }
            };
            let dist = actor.forward(input);
            actions.push(dist.sample_with(noise.action(j)));
            dists.push(dist);
        }
        let next = world_model
            .rssm
            .img_step_with(state, actions[j].clone(), noise.latent(j));
        states.push(next);
    }
    actions.truncate(horizon + d);
    Imagined {
        states,
        dists,
        actions,
        first_action: d,
    }
}

/// The outcome of one behaviour update: the actor's and the critic's
/// gradients (not yet clipped) and the statistics of the update.
pub struct BehaviorUpdate {
    pub actor_grads: GradientsParams,
    pub critic_grads: GradientsParams,
    pub actor: f32,
    pub critic: f32,
    /// Mean lambda return, mean entropy and the return scale's divisor.
    pub mean_return: f32,
    pub entropy: f32,
    pub return_scale: f32,
}

/// The networks a behaviour update reads.
#[derive(Clone, Copy)]
pub struct BehaviorNets<'a> {
    pub world_model: &'a WorldModel,
    pub actor: &'a Actor,
    pub critic: &'a Critic,
    pub slow_critic: &'a Critic,
}

/// How imagination starts for a behaviour update.
#[derive(Clone, Debug)]
pub enum Imagination {
    /// The standard rollout from these states.
    From(LatentState),
    /// An actor deciding ahead (Extended when `extended_pad` is the
    /// actor's action input width, Memoryless when `None`), from these
    /// states with these pending actions.
    Ahead {
        start: LatentState,
        pending: Vec<Tensor<2>>,
        extended_pad: Option<usize>,
    },
}

impl Imagination {
    /// How many trajectories start.
    pub fn batch(&self) -> usize {
        match self {
            Imagination::From(start) | Imagination::Ahead { start, .. } => start.batch(),
        }
    }

    /// The actions executed before the actor's first decision does.
    pub fn delay(&self) -> usize {
        match self {
            Imagination::From(_) => 0,
            Imagination::Ahead { pending, .. } => pending.len(),
        }
    }

    /// The same imagination for some of the starts.
    fn rows(&self, rows: Range<usize>) -> Self {
        match self {
            Imagination::From(start) => Imagination::From(start.rows(rows)),
            Imagination::Ahead {
                start,
                pending,
                extended_pad,
            } => Imagination::Ahead {
                start: start.rows(rows.clone()),
                pending: pending
                    .iter()
                    .map(|a| {
                        let width = a.dims()[1];
                        a.clone().slice([rows.clone(), 0..width])
                    })
                    .collect(),
                extended_pad: *extended_pad,
            },
        }
    }
}

/// The fewest starts a part of a behaviour update gets: below this the
/// matrix products are too thin for the split to pay.
const MIN_STARTS_PER_PART: usize = 32;

/// DreamerV3's actor and critic losses on an imagined trajectory, and their
/// gradients. `first_continue` [N] is 1 - is_terminal of the start states.
///
/// The starts are split into up to `parts` contiguous parts, imagined,
/// scored and differentiated in parallel, each with its own copy of the
/// actor and the critic (its own autodiff graph); the parts meet once, for
/// the return scale's percentiles over all returns, and their gradients are
/// added, each loss weighted by its share of the starts, so the result is
/// the single-part update up to the order of floating-point sums. Every
/// random draw (actions, latents) is made for all starts first, so the
/// imagined trajectories do not depend on the split.
pub fn behavior_update(
    config: &ModelConfig,
    nets: BehaviorNets<'_>,
    imagination: Imagination,
    first_continue: Tensor<1>,
    scale: &mut ReturnScale,
    parts: usize,
) -> BehaviorUpdate {
    let noise = ImaginationNoise::draw(
        nets.world_model,
        config.horizon,
        config.horizon + imagination.delay(),
        imagination.batch(),
        nets.actor.action_dim,
        &first_continue.device(),
    );
    behavior_update_with(config, nets, imagination, first_continue, scale, parts, noise)
}

/// [`behavior_update`] with given draws for the actions and latents.
fn behavior_update_with(
    config: &ModelConfig,
    nets: BehaviorNets<'_>,
    imagination: Imagination,
    first_continue: Tensor<1>,
    scale: &mut ReturnScale,
    parts: usize,
    noise: ImaginationNoise,
) -> BehaviorUpdate {
    let n = imagination.batch();
    let device = first_continue.device();
    // The actor learns by backpropagation through the dynamics, the reward
    // head and the critic's values, but none of those is stepped by this
    // loss: without parameter gradients the backward pass skips their
    // weight gradients (most of its cost).
    let shared = SharedNets {
        world_model: nets.world_model.clone().no_grad(),
        critic_on_actor_path: nets.critic.clone().no_grad(),
        slow_critic: nets.slow_critic.clone().no_grad(),
    };
    let ranges = split_rows(n, parts.min(n / MIN_STARTS_PER_PART));
    let rollouts: Vec<Rollout> = ranges
        .par_iter()
        .map(|rows| {
            let part = Part {
                // `fork` gives the copy fresh autodiff leaves: each part's
                // graph is its own, so the parts never wait on each other.
                actor: nets.actor.clone().fork(&device),
                critic: nets.critic.clone().fork(&device),
                imagination: imagination.rows(rows.clone()),
                first_continue: first_continue.clone().slice([rows.clone()]),
                noise: noise.rows(rows.clone()),
                share: rows.len() as f32 / n as f32,
            };
            part.roll_out(config, &shared)
        })
        .collect();
    let all_returns: Vec<f32> = rollouts.iter().flat_map(|r| r.returns_cpu.iter().copied()).collect();
    let divisor = scale.update(&all_returns);
    let losses: Vec<PartLoss> = rollouts
        .into_par_iter()
        .map(|rollout| rollout.differentiate(config, &shared, divisor))
        .collect();
    let total = |value: fn(&PartLoss) -> f32| losses.iter().map(value).sum::<f32>();
    let (actor, critic, entropy) = (total(|l| l.actor), total(|l| l.critic), total(|l| l.entropy));
    let (actor_parts, critic_parts): (Vec<_>, Vec<_>) =
        losses.into_iter().map(|l| (l.actor_grads, l.critic_grads)).unzip();
    BehaviorUpdate {
        actor_grads: sum_gradients(nets.actor, actor_parts),
        critic_grads: sum_gradients(nets.critic, critic_parts),
        actor,
        critic,
        mean_return: all_returns.iter().sum::<f32>() / all_returns.len().max(1) as f32,
        entropy,
        return_scale: divisor,
    }
}

/// What every part of a behaviour update reads without training it.
struct SharedNets {
    world_model: WorldModel,
    critic_on_actor_path: Critic,
    slow_critic: Critic,
}

/// One part of a behaviour update: its starts and its own trained copies.
struct Part {
    actor: Actor,
    critic: Critic,
    imagination: Imagination,
    first_continue: Tensor<1>,
    noise: ImaginationNoise,
    /// Its starts as a fraction of all: the weight of its mean losses.
    share: f32,
}

/// A part's imagined trajectories with their returns, before the return
/// scale is known.
struct Rollout {
    part: Part,
    imagined: Imagined,
    features: Vec<Tensor<2>>,
    values: Tensor<2>,
    returns: Tensor<2>,
    returns_cpu: Vec<f32>,
    /// w_t [H + 1, N].
    weight: Tensor<2>,
}

/// A part's losses (already weighted by its share) and gradients.
struct PartLoss {
    actor_grads: GradientsParams,
    critic_grads: GradientsParams,
    actor: f32,
    critic: f32,
    entropy: f32,
}

impl Part {
    /// Imagines from the part's starts and computes their lambda returns.
    fn roll_out(self, config: &ModelConfig, shared: &SharedNets) -> Rollout {
        let world_model = &shared.world_model;
        let imagined = match &self.imagination {
            Imagination::From(start) => imagine(world_model, &self.actor, start.clone(), &self.noise),
            Imagination::Ahead {
                start,
                pending,
                extended_pad,
            } => imagine_ahead(
                world_model,
                &self.actor,
                start.clone(),
                pending.clone(),
                &self.noise,
                *extended_pad,
            ),
        };
        // L imagined steps.
        let horizon = imagined.states.len() - 1;
        let n = imagined.states[0].batch();
        let features: Vec<Tensor<2>> = imagined.states.iter().map(LatentState::features).collect();
        let all = Tensor::cat(features.clone(), 0); // [(L + 1) N, F]
        let rewards = world_model.predict_reward(all.clone()).reshape([horizon + 1, n]);
        // The continue head's mode carries no gradient.
        let continues = world_model
            .predict_continue(all.clone().detach())
            .reshape([horizon + 1, n])
            .greater_elem(0.5)
            .float();
        // The start state's continue is known from the data.
        let continues = Tensor::cat(
            vec![
                self.first_continue.clone().reshape([1, n]),
                continues.slice([1..horizon + 1, 0..n]),
            ],
            0,
        );
        let values = shared.critic_on_actor_path.value(all).reshape([horizon + 1, n]);
        let returns = lambda_returns(
            rewards.slice([1..horizon + 1, 0..n]),
            continues.clone().slice([1..horizon + 1, 0..n]),
            values.clone(),
            config.gamma,
            config.lambda,
        ); // [L, N]
        // w_t = prod_{i <= t} (gamma c_i) / gamma: how much state t still counts.
        let discounts = continues.mul_scalar(config.gamma);
        let weight = discounts.cumprod(0).div_scalar(config.gamma).detach();
        let returns_cpu: Vec<f32> = returns
            .clone()
            .detach()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        Rollout {
            part: self,
            imagined,
            features,
            values,
            returns,
            returns_cpu,
            weight,
        }
    }
}

impl Rollout {
    /// The part's actor and critic losses with the return scale's
    /// `divisor`, and their gradients (one backward pass: the losses read
    /// disjoint parameters, the actor's path sees the world model and the
    /// critic without parameter gradients, the critic's loss reads
    /// detached states).
    fn differentiate(self, config: &ModelConfig, shared: &SharedNets, divisor: f32) -> PartLoss {
        let Rollout {
            part,
            imagined,
            features,
            values,
            returns,
            weight,
            ..
        } = self;
        let horizon = imagined.states.len() - 1;
        let first = imagined.first_action;
        let n = imagined.states[0].batch();
        let weight_h = weight.slice([0..horizon, 0..n]);
        // The advantage of the state in which each imagined action executes.
        let baseline = values.slice([first..horizon, 0..n]).detach();
        let advantage = (returns.clone().slice([first..horizon, 0..n]) - baseline).div_scalar(divisor);
        let entropy = Tensor::stack::<2>(imagined.dists.iter().map(ActionDist::entropy).collect(), 0); // [L - first, N]
        let actor_weight = weight_h.clone().slice([first..horizon, 0..n]);
        let actor_loss = (actor_weight * (advantage + entropy.clone().mul_scalar(config.actor_entropy)))
            .neg()
            .mean()
            .mul_scalar(part.share);

        // Critic: two-hot log-likelihood of the returns and of the slow critic's values.
        let critic_features = Tensor::cat(features[..horizon].to_vec(), 0).detach(); // [L N, F]
        let logits = part.critic.logits(critic_features.clone());
        let two_hot = part.critic.two_hot();
        let target = returns.detach().reshape([horizon * n]);
        let slow_target = shared.slow_critic.value(critic_features).detach();
        let w = weight_h.reshape([horizon * n]);
        let critic_loss = (w
            * (two_hot.log_prob(logits.clone(), target).neg() + two_hot.log_prob(logits, slow_target).neg()))
        .mean()
        .mul_scalar(part.share);
        let actor_value = actor_loss.clone().into_scalar::<f32>();
        let critic_value = critic_loss.clone().into_scalar::<f32>();
        let entropy_value = entropy.detach().mean().into_scalar::<f32>() * part.share;
        let mut grads = (actor_loss + critic_loss).backward();
        PartLoss {
            actor_grads: GradientsParams::from_module(&mut grads, &part.actor),
            critic_grads: GradientsParams::from_module(&mut grads, &part.critic),
            actor: actor_value,
            critic: critic_value,
            entropy: entropy_value,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::optim::global_norm;
    use rand::SeedableRng;

    #[test]
    fn env_actions_are_mapped_from_the_unit_box() {
        assert_eq!(
            to_env_action(&[-1.0, 0.0, 1.0, 3.0], &[-0.4, 0.0, -2.0, 0.0], &[0.4, 1.0, 2.0, 1.0]),
            vec![-0.4, 0.5, 2.0, 1.0]
        );
    }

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
        let imagined = imagine_ahead(
            &world_model,
            &actor,
            start.clone(),
            pending.clone(),
            &ImaginationNoise::draw(&world_model, h, h + d, 4, 2, &device),
            Some(pad),
        );
        // H + d steps, H decisions, the loss from step d on.
        assert_eq!(imagined.states.len(), h + d + 1);
        assert_eq!(
            (imagined.dists.len(), imagined.actions.len(), imagined.first_action),
            (h, h + d, d)
        );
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
            let mean = actor.forward(Tensor::cat(input, 1)).mean;
            assert_eq!(
                mean.into_data(),
                imagined.dists[j].mean.clone().into_data(),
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
        let imagined = imagine_ahead(
            &world_model,
            &actor,
            start.clone(),
            pending,
            &ImaginationNoise::draw(&world_model, 4, 5, 2, 2, &device),
            None,
        );
        for j in 0..4 {
            let mean = actor.forward(imagined.states[j].features()).mean;
            assert_eq!(mean.into_data(), imagined.dists[j].mean.clone().into_data());
        }
        let plain = imagine_ahead(
            &world_model,
            &actor,
            start,
            Vec::new(),
            &ImaginationNoise::draw(&world_model, 4, 4, 2, 2, &device),
            None,
        );
        assert_eq!((plain.states.len(), plain.first_action), (5, 0));
    }

    #[test]
    fn agent_actions_invert_env_actions() {
        let (low, high) = ([-0.4, 0.0, -2.0], [0.4, 1.0, 2.0]);
        let mut back = [0.0f32; 3];
        to_agent_action(&to_env_action(&[-1.0, 0.25, 0.5], &low, &high), &low, &high, &mut back);
        assert_eq!(back, [-1.0, 0.25, 0.5]);
    }

    #[test]
    fn entropy_of_a_normal_by_hand() {
        let device = Device::flex();
        let dist = ActionDist {
            mean: Tensor::zeros([1, 2], &device),
            std: Tensor::ones([1, 2], &device).mul_scalar(0.5),
        };
        let want = 2.0 * (0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln() + 0.5f64.ln());
        let got = dist.entropy().into_scalar::<f32>();
        assert!((f64::from(got) - want).abs() < 1e-5, "{got} vs {want}");
    }

    /// Behaviour nets for tests: world model, actor, critic, slow critic.
    /// The actor reads `extra_inputs` numbers besides the features.
    fn behavior_nets(
        config: &ModelConfig,
        extra_inputs: usize,
        device: &Device,
    ) -> (WorldModel, Actor, Critic, Critic) {
        let mut rng = TaskRng::seed_from_u64(3);
        let world_model = WorldModel::new(config, 5, None, 2, &mut rng, device);
        let features = world_model.rssm.feature_size();
        let actor = Actor::new(config, features + extra_inputs, 2, &mut rng, device);
        let critic = Critic::new(config, features, &mut rng, device);
        let slow = critic.clone();
        (world_model, actor, critic, slow)
    }

    #[test]
    fn behavior_losses_are_finite_and_train_actor_and_critic() {
        let device = Device::flex().autodiff();
        let config = ModelConfig {
            horizon: 5,
            ..ModelConfig::for_tests()
        };
        let (world_model, actor, critic, slow) = behavior_nets(&config, 0, &device);
        let start = world_model.rssm.initial(6);
        let mut scale = ReturnScale::default();
        let nets = BehaviorNets {
            world_model: &world_model,
            actor: &actor,
            critic: &critic,
            slow_critic: &slow,
        };
        let update = behavior_update(
            &config,
            nets,
            Imagination::From(start),
            Tensor::ones([6], &device),
            &mut scale,
            1,
        );
        let (actor_loss, critic_loss) = (update.actor, update.critic);
        assert!(actor_loss.is_finite() && critic_loss.is_finite());
        // A zero-initialised critic has uniform logits: each of its two
        // log-likelihood terms is ln(255) per step, weighted by w_t in
        // [0, 1] with w_0 = 1; so the mean lies in [2 ln 255 / H, 2 ln 255].
        let per_step = 2.0 * 255f32.ln();
        assert!(
            critic_loss >= per_step / 5.0 - 1e-4 && critic_loss <= per_step + 1e-4,
            "{critic_loss}"
        );
        assert!(!update.actor_grads.is_empty());
        assert!(!update.critic_grads.is_empty());
        assert!(update.entropy.is_finite() && update.return_scale >= 1.0);
    }

    #[test]
    fn a_behavior_update_in_parts_equals_the_update_in_one() {
        let device = Device::flex().autodiff();
        let config = ModelConfig {
            horizon: 4,
            ..ModelConfig::for_tests()
        };
        let (world_model, actor, critic, slow) = behavior_nets(&config, 2, &device);
        let n = 3 * MIN_STARTS_PER_PART + 5;
        // Distinct starts: a few prior steps from the initial state.
        let mut start = world_model.rssm.initial(n);
        for _ in 0..3 {
            let action = Tensor::random([n, 2], Distribution::Uniform(-1.0, 1.0), &device);
            start = world_model.rssm.img_step(&start, action);
        }
        let pending = vec![Tensor::random([n, 2], Distribution::Uniform(-1.0, 1.0), &device)];
        let first_continue = Tensor::ones([n], &device);
        let nets = BehaviorNets {
            world_model: &world_model,
            actor: &actor,
            critic: &critic,
            slow_critic: &slow,
        };
        // One set of draws for both: burn's random stream is shared by the
        // tests running beside this one.
        let steps = config.horizon + pending.len();
        let noise = ImaginationNoise::draw(&world_model, config.horizon, steps, n, actor.action_dim, &device);
        let run = |parts: usize| {
            let mut scale = ReturnScale::default();
            let imagination = Imagination::Ahead {
                start: start.clone(),
                pending: pending.clone(),
                extended_pad: Some(2),
            };
            behavior_update_with(
                &config,
                nets,
                imagination,
                first_continue.clone(),
                &mut scale,
                parts,
                noise.clone(),
            )
        };
        let (one, three) = (run(1), run(3));
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-4 * a.abs().max(b.abs()).max(1.0);
        for (what, a, b) in [
            ("actor loss", one.actor, three.actor),
            ("critic loss", one.critic, three.critic),
            ("entropy", one.entropy, three.entropy),
            ("mean return", one.mean_return, three.mean_return),
            ("return scale", one.return_scale, three.return_scale),
            (
                "actor gradient norm",
                global_norm(&actor, &one.actor_grads),
                global_norm(&actor, &three.actor_grads),
            ),
            (
                "critic gradient norm",
                global_norm(&critic, &one.critic_grads),
                global_norm(&critic, &three.critic_grads),
            ),
        ] {
            assert!(close(a, b), "{what}: {a} in one part, {b} in three");
        }
        // Parameter by parameter, not only in norm.
        let flat = |grads: &GradientsParams| -> Vec<f32> {
            let mut values = Vec::new();
            actor.visit(&mut CollectGrads {
                grads,
                values: &mut values,
            });
            values
        };
        let (a, b) = (flat(&one.actor_grads), flat(&three.actor_grads));
        assert_eq!(a.len(), b.len());
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        let largest = a.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-4 * largest.max(1e-6),
            "largest difference {worst} of {largest}"
        );
    }

    /// Every gradient of a module, flattened in visiting order.
    struct CollectGrads<'a> {
        grads: &'a GradientsParams,
        values: &'a mut Vec<f32>,
    }

    impl burn::module::ModuleVisitor for CollectGrads<'_> {
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if let Some(grad) = self.grads.get::<D>(param.id) {
                self.values
                    .extend(grad.into_data().try_to_vec::<f32>().expect("f32 gradients"));
            }
        }
    }
}
