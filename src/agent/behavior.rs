//! The behaviour losses of DreamerV3 (2023) on imagined trajectories: the
//! actor by backpropagation through the learned dynamics with return
//! normalisation and an entropy bonus, the critic on two-hot lambda returns
//! regularised towards a slow copy of itself.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

use super::imagine::{Imagination, ImaginationNoise, Imagined};
use super::nets::{Actor, Critic};
use crate::model::ModelConfig;
use crate::model::dist::{ReturnScale, lambda_returns};
use crate::model::optim::{split_rows, sum_gradients};
use crate::model::world_model::WorldModel;
use rayon::prelude::*;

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
pub fn behavior_update_with(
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
    /// The features of all L + 1 states, time-major [(L + 1) N, F].
    features: Tensor<2>,
    values: Tensor<2>,
    /// The critic's logits of the first L states [L N, bins], for its own
    /// loss (from the forward pass that gave `values`; gradients to the
    /// critic only).
    critic_logits: Tensor<2>,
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

/// What a behaviour update reads off an imagined trajectory, time-major
/// over its L + 1 states: the reward head's predictions r_t (row 0 unused),
/// the continues c_t (c_0 = the start's, given; the continue head's mode
/// after), the critic's values V(s_t), the lambda returns R_t [L, N] and
/// the weights w_t = prod_{i <= t} (gamma c_i) / gamma [L + 1, N] (how much
/// state t still counts; detached); and the states' features they read,
/// time-major [(L + 1) N, F].
pub struct Scores {
    pub features: Tensor<2>,
    pub rewards: Tensor<2>,
    pub continues: Tensor<2>,
    pub values: Tensor<2>,
    pub returns: Tensor<2>,
    pub weight: Tensor<2>,
}

/// Scores `imagined` with the world model's heads and `critic`, as the
/// reference's `VFunction.score` does. Gradients flow through the rewards,
/// the values and the returns to the imagined states (not through the
/// continues' mode).
pub fn score(
    config: &ModelConfig,
    world_model: &WorldModel,
    critic: &Critic,
    imagined: &Imagined,
    first_continue: Tensor<1>,
) -> Scores {
    let (scores, ()) = score_with(config, world_model, imagined, first_continue, |all| {
        (critic.value(all), ())
    });
    scores
}

/// [`score`] with the values V(s_t) [(L + 1) N] of the states' features
/// [(L + 1) N, F] given by `value`, and whatever else `value` returns.
fn score_with<T>(
    config: &ModelConfig,
    world_model: &WorldModel,
    imagined: &Imagined,
    first_continue: Tensor<1>,
    value: impl FnOnce(Tensor<2>) -> (Tensor<1>, T),
) -> (Scores, T) {
    let horizon = imagined.states.len() - 1;
    let n = imagined.states[0].batch();
    let all = Tensor::cat(imagined.features.clone(), 0); // [(L + 1) N, F]
    let rewards = world_model.predict_reward(all.clone()).reshape([horizon + 1, n]);
    let continues = world_model
        .predict_continue(all.clone().detach())
        .reshape([horizon + 1, n])
        .greater_elem(0.5)
        .float();
    // The start state's continue is given (from the data, or the head).
    let continues = Tensor::cat(
        vec![first_continue.reshape([1, n]), continues.slice([1..horizon + 1, 0..n])],
        0,
    );
    let (values, other) = value(all.clone());
    let values = values.reshape([horizon + 1, n]);
    let returns = lambda_returns(
        rewards.clone().slice([1..horizon + 1, 0..n]),
        continues.clone().slice([1..horizon + 1, 0..n]),
        values.clone(),
        config.gamma,
        config.lambda,
    ); // [L, N]
    let discounts = continues.clone().mul_scalar(config.gamma);
    let weight = discounts.cumprod(0).div_scalar(config.gamma).detach();
    let scores = Scores {
        features: all,
        rewards,
        continues,
        values,
        returns,
        weight,
    };
    (scores, other)
}

impl Part {
    /// Imagines from the part's starts and computes their lambda returns.
    fn roll_out(self, config: &ModelConfig, shared: &SharedNets) -> Rollout {
        let imagined = self.imagination.imagine(&shared.world_model, &self.actor, &self.noise);
        // The critic's values for the actor's loss and its logits for its
        // own, from one forward pass over the L + 1 states (its loss reads
        // the first L).
        let loss_rows = (imagined.states.len() - 1) * imagined.states[0].batch();
        let (
            Scores {
                features,
                values,
                returns,
                weight,
                ..
            },
            critic_logits,
        ) = score_with(
            config,
            &shared.world_model,
            &imagined,
            self.first_continue.clone(),
            |all| {
                let twice = self.critic.logits_twice(all, loss_rows);
                (self.critic.two_hot().mean(twice.inputs), twice.params)
            },
        );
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
            critic_logits,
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
            critic_logits,
            returns,
            weight,
            ..
        } = self;
        let horizon = imagined.states.len() - 1;
        let first = imagined.first_action;
        let n = imagined.states[0].batch();
        let weight_h = weight.slice([0..horizon, 0..n]);
        // The advantage of the state in which each imagined action executes.
        // As in the reference, the baseline is not detached: the actor's
        // gradient is that of R_t - V(s_t), both through the dynamics.
        let baseline = values.slice([first..horizon, 0..n]);
        let advantage = (returns.clone().slice([first..horizon, 0..n]) - baseline).div_scalar(divisor);
        let decisions = imagined.entropies.len();
        let entropy = Tensor::cat(imagined.entropies, 0).reshape([decisions, n]); // [L - first, N]
        let actor_weight = weight_h.clone().slice([first..horizon, 0..n]);
        let actor_loss = (actor_weight * (advantage + entropy.clone().mul_scalar(config.actor_entropy)))
            .neg()
            .mean()
            .mul_scalar(part.share);

        // Critic: two-hot log-likelihood of the returns and of the slow critic's values.
        let width = features.dims()[1];
        let critic_features = features.slice([0..horizon * n, 0..width]).detach(); // [L N, F]
        let two_hot = part.critic.two_hot();
        let target = returns.detach().reshape([horizon * n]);
        let slow_target = shared.slow_critic.value(critic_features).detach();
        let w = weight_h.reshape([horizon * n]);
        let critic_loss = (w * two_hot.log_prob_of_both(critic_logits, target, slow_target).neg())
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
    use crate::agent::nets::ActorInput;
    use crate::env::TaskRng;
    use crate::model::optim::{flat, global_norm};
    use burn::tensor::{Device, Distribution};
    use rand::SeedableRng;

    /// A test configuration with imagination `horizon`, on an autodiff
    /// device, and behaviour nets for it: world model, actor, critic, slow
    /// critic. The actor reads `extra_inputs` numbers besides the features.
    fn behavior_nets(horizon: usize, extra_inputs: usize) -> (ModelConfig, Device, WorldModel, Actor, Critic, Critic) {
        let device = Device::flex().autodiff();
        let config = ModelConfig {
            horizon,
            ..ModelConfig::for_tests()
        };
        let mut rng = TaskRng::seed_from_u64(3);
        let world_model = WorldModel::new(&config, 5, None, 2, &mut rng, &device);
        let features = world_model.rssm.feature_size();
        let actor = Actor::new(&config, features + extra_inputs, 2, &mut rng, &device);
        let critic = Critic::new(&config, features, &mut rng, &device);
        let slow = critic.clone();
        (config, device, world_model, actor, critic, slow)
    }

    #[test]
    fn behavior_losses_are_finite_and_train_actor_and_critic() {
        let (config, device, world_model, actor, critic, slow) = behavior_nets(5, 0);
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
            Imagination::from_states(start, ActorInput { pending_width: 0 }),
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
        let (config, device, world_model, actor, critic, slow) = behavior_nets(4, 2);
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
            let imagination = Imagination {
                start: start.clone(),
                pending: pending.clone(),
                actor_input: ActorInput { pending_width: 2 },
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
        let flat = |grads: &GradientsParams| flat::gradients(&actor, grads).concat();
        let (a, b) = (flat(&one.actor_grads), flat(&three.actor_grads));
        assert_eq!(a.len(), b.len());
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        let largest = a.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
        assert!(
            worst <= 1e-4 * largest.max(1e-6),
            "largest difference {worst} of {largest}"
        );
    }
}
