//! The DreamerV3 agent: its networks, their optimisers and the return
//! scale; one training update from a replayed batch ([`Agent::update`]);
//! and acting for a batch of environments ([`policy::Policy`]).
//!
//! An update computes every loss and gradient first and checks them all
//! before any parameter moves, so a non-finite number leaves the agent as
//! it was (the last good state) and names what went wrong.

pub mod behavior;
pub mod imagine;
pub mod nets;
pub mod policy;
pub mod probe;
mod starts;

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::SeedableRng;
use serde::Serialize;

use crate::env::{FrameShape, TaskRng, stream_seed};
use crate::model::ModelConfig;
use crate::model::dist::ReturnScale;
use crate::model::optim::{clip_global_norm, ema_update};
use crate::model::world_model::{ObserveNoise, SequenceBatch, WorldModel};
use crate::replay::Batch;
use crate::strategy::Strategy;
use behavior::{BehaviorNets, behavior_update, behavior_update_with};
use imagine::ImaginationNoise;
use nets::{Actor, ActorInput, Critic};

/// The sub-stream of the run's seed that picks imagination starts.
const IMAGINATION_STREAM: u64 = 7;

/// All the agent's networks: what a checkpoint's model file holds.
#[derive(Module, Debug)]
pub struct AgentNets {
    pub world_model: WorldModel,
    pub actor: Actor,
    pub critic: Critic,
    /// The slow (EMA) copy of the critic that regularises it.
    pub slow_critic: Critic,
}

/// What a policy and the latent probe act with: copies of the world model
/// and the actor without autodiff, on the inference device, with what
/// they are built for and the strategy they act by.
pub struct ActingNets {
    pub world_model: WorldModel,
    pub actor: Actor,
    pub device: Device,
    pub shape: Shape,
    /// The strategy acted by (Agnostic acts as Latent does).
    pub strategy: Strategy,
}

impl ActingNets {
    /// Copies of `nets` (on `device`, with or without autodiff) acting by
    /// `strategy`.
    pub fn new(nets: &AgentNets, shape: Shape, strategy: Strategy, device: &Device) -> Self {
        Self {
            world_model: nets.world_model.valid(),
            actor: nets.actor.valid(),
            device: device.clone().inner(),
            shape,
            strategy,
        }
    }

    /// Takes newer networks.
    pub fn refresh(&mut self, nets: &AgentNets) {
        self.world_model = nets.world_model.valid();
        self.actor = nets.actor.valid();
    }
}

/// What the networks are built for: the spaces, and the strategy with the
/// largest delay it handles (Extended's actor reads that many pending
/// actions besides the latent state).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Shape {
    pub obs_dim: usize,
    /// The picture's size, for pixel observations (then `obs_dim` is 0).
    pub frame: Option<FrameShape>,
    pub action_dim: usize,
    pub strategy: Strategy,
    pub max_delay: usize,
}

impl Shape {
    /// Numbers in the agent's input: the vector's or the picture's.
    pub fn input_dim(&self) -> usize {
        self.obs_dim + self.frame.map_or(0, |f| f.len())
    }

    /// The pending actions the actor reads: max_delay x action_dim for a
    /// strategy whose actor reads them, none for the others.
    pub fn actor_action_inputs(&self) -> usize {
        self.strategy.actor_action_inputs(self.max_delay, self.action_dim)
    }

    /// What the actor's network reads besides the latent.
    pub fn actor_input(&self) -> ActorInput {
        ActorInput {
            pending_width: self.actor_action_inputs(),
        }
    }
}

impl AgentNets {
    /// Fresh networks, initialised from `seed` (the same seed gives the
    /// same weights).
    pub fn new(config: &ModelConfig, shape: Shape, seed: u64, device: &Device) -> Self {
        let Shape {
            obs_dim,
            frame,
            action_dim,
            ..
        } = shape;
        let mut rng = TaskRng::seed_from_u64(seed);
        let world_model = WorldModel::new(config, obs_dim, frame, action_dim, &mut rng, device);
        let features = world_model.rssm.feature_size();
        let actor = Actor::new(
            config,
            features + shape.actor_action_inputs(),
            action_dim,
            &mut rng,
            device,
        );
        let critic = Critic::new(config, features, &mut rng, device);
        Self {
            slow_critic: critic.clone(),
            world_model,
            actor,
            critic,
        }
    }
}

/// The three Adam optimisers (world model; actor; critic).
pub struct Optimizers {
    pub world_model: ModuleOptimizer,
    pub actor: ModuleOptimizer,
    pub critic: ModuleOptimizer,
}

impl Optimizers {
    pub fn new(config: &ModelConfig) -> Self {
        let adam = |eps: f64| AdamConfig::new().with_epsilon(eps as f32).init();
        Self {
            world_model: adam(config.model_eps),
            actor: adam(config.actor_critic_eps),
            critic: adam(config.actor_critic_eps),
        }
    }
}

/// A loss or gradient that is NaN or infinite.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{quantity} is {value} at update {update}: the update was not applied")]
pub struct NonFinite {
    /// What was not finite, e.g. "world-model loss" or "actor gradient norm".
    pub quantity: &'static str,
    pub value: f32,
    /// The number of the update that failed (from 1).
    pub update: u64,
}

impl NonFinite {
    /// `value` when finite; else the error naming `quantity` at update
    /// number `update`.
    pub fn check(quantity: &'static str, value: f32, update: u64) -> Result<f32, NonFinite> {
        if value.is_finite() {
            Ok(value)
        } else {
            Err(NonFinite {
                quantity,
                value,
                update,
            })
        }
    }
}

/// What one update measured (losses are batch means; gradient norms are
/// before clipping).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct UpdateMetrics {
    pub world_model_loss: f32,
    pub decoder_loss: f32,
    pub reward_loss: f32,
    pub continue_loss: f32,
    pub dynamics_loss: f32,
    pub representation_loss: f32,
    /// KL[posterior || prior], summed over the latents.
    pub kl: f32,
    pub posterior_entropy: f32,
    pub prior_entropy: f32,
    pub actor_loss: f32,
    pub critic_loss: f32,
    pub actor_entropy: f32,
    /// Mean lambda return of the imagined trajectories.
    pub imagined_return: f32,
    /// max(1, EMA of the 95th minus the 5th percentile of returns).
    pub return_scale: f32,
    pub world_model_grad_norm: f32,
    pub actor_grad_norm: f32,
    pub critic_grad_norm: f32,
}

impl UpdateMetrics {
    /// The metrics' names and values, in a fixed order (CSV columns).
    pub fn fields(&self) -> [(&'static str, f32); 17] {
        [
            ("world_model_loss", self.world_model_loss),
            ("decoder_loss", self.decoder_loss),
            ("reward_loss", self.reward_loss),
            ("continue_loss", self.continue_loss),
            ("dynamics_loss", self.dynamics_loss),
            ("representation_loss", self.representation_loss),
            ("kl", self.kl),
            ("posterior_entropy", self.posterior_entropy),
            ("prior_entropy", self.prior_entropy),
            ("actor_loss", self.actor_loss),
            ("critic_loss", self.critic_loss),
            ("actor_entropy", self.actor_entropy),
            ("imagined_return", self.imagined_return),
            ("return_scale", self.return_scale),
            ("world_model_grad_norm", self.world_model_grad_norm),
            ("actor_grad_norm", self.actor_grad_norm),
            ("critic_grad_norm", self.critic_grad_norm),
        ]
    }
}

/// How many parts an update on `device` splits its work into, each
/// computed and differentiated on its own thread. On the CPU backends one
/// per thread of rayon's pool: their element-wise kernels run on the
/// calling thread only, so a single part leaves all cores but one idle
/// outside the matrix products. A GPU backend runs one part.
pub fn update_parts(device: &Device) -> usize {
    let device = device.clone().inner();
    #[cfg(feature = "ndarray")]
    #[allow(deprecated)] // the ndarray backend is deprecated upstream but offered
    let cpu = device == Device::flex() || device == Device::ndarray();
    #[cfg(not(feature = "ndarray"))]
    let cpu = device == Device::flex();
    if cpu { rayon::current_num_threads() } else { 1 }
}

/// Random draws for one update, for tests that feed another
/// implementation's (the golden tests): what is `None` is drawn.
#[derive(Clone, Debug, Default)]
pub struct UpdateNoise {
    /// The world model's latents, [T, B, 2 stoch].
    pub observe: Option<ObserveNoise>,
    /// The latents of Latent's roll of the starts to the present, one
    /// [N, stoch] per step (time-major starts, as the posteriors).
    pub roll: Option<Vec<Tensor<2>>>,
    /// The imagination's actions and latents.
    pub imagination: Option<ImaginationNoise>,
}

/// A DreamerV3 agent being trained.
pub struct Agent {
    pub config: ModelConfig,
    pub shape: Shape,
    /// The delay Extended and Memoryless imagine ahead by (their training
    /// delay: the constant delay, or the largest of a random one).
    pub train_delay: usize,
    pub nets: AgentNets,
    pub optimizers: Optimizers,
    pub return_scale: ReturnScale,
    /// Updates applied so far.
    pub updates: u64,
    /// How many parts an update splits its work into, each on its own
    /// thread: the world model's sequences and the behaviour's imagination
    /// starts ([`update_parts`] of the device by default). Only the order
    /// of floating-point sums depends on it.
    pub update_parts: usize,
    device: Device,
    /// Picks the imagination starts when only some are used.
    rng: TaskRng,
}

impl Agent {
    /// A fresh agent on `device` (an autodiff device).
    pub fn new(config: ModelConfig, shape: Shape, train_delay: usize, seed: u64, device: &Device) -> Self {
        let nets = AgentNets::new(&config, shape, seed, device);
        Self::from_parts(config, shape, train_delay, nets, seed, device)
    }

    /// An agent around existing networks, with fresh optimisers.
    pub fn from_parts(
        config: ModelConfig,
        shape: Shape,
        train_delay: usize,
        nets: AgentNets,
        seed: u64,
        device: &Device,
    ) -> Self {
        Self {
            optimizers: Optimizers::new(&config),
            return_scale: ReturnScale {
                decay: config.return_ema_decay,
                ..ReturnScale::default()
            },
            config,
            shape,
            train_delay,
            nets,
            updates: 0,
            update_parts: update_parts(device),
            device: device.clone(),
            rng: TaskRng::seed_from_u64(stream_seed(seed, IMAGINATION_STREAM)),
        }
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    /// Restarts the stream that picks imagination starts (on resume: the
    /// stream is not saved, so it continues from the seed and update count).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = TaskRng::seed_from_u64(stream_seed(stream_seed(seed, IMAGINATION_STREAM), self.updates));
    }

    /// The replayed batch as tensors on the training device.
    pub fn sequence_batch(&self, batch: &Batch) -> SequenceBatch {
        let (b, t) = (batch.batch, batch.seq_len);
        let d = &self.device;
        let tensor3 =
            |values: &[f32], width: usize| Tensor::from_data(TensorData::new(values.to_vec(), [b, t, width]), d);
        let tensor2 = |values: &[f32]| Tensor::from_data(TensorData::new(values.to_vec(), [b, t]), d);
        let (inputs, input_dim) = batch.inputs();
        SequenceBatch {
            obs: tensor3(&inputs, input_dim),
            action: tensor3(&batch.action, batch.action_dim),
            reward: tensor2(&batch.reward),
            is_first: tensor2(&batch.is_first),
            is_terminal: tensor2(&batch.is_terminal),
        }
    }

    /// One update on a replayed batch: the world model on the sequences,
    /// then the actor and the critic on imagination from the posteriors
    /// (all of them, or `imagination_starts` of them drawn at random),
    /// imagined with the world model after its step (as in the reference).
    /// Nothing moves unless every loss and gradient norm is finite.
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateMetrics, NonFinite> {
        self.update_with(batch, UpdateNoise::default())
    }

    /// [`Agent::update`] with given random draws where `noise` has them
    /// (the golden tests feed the reference's).
    ///
    /// As in the reference, the world model is stepped first and the
    /// behaviour imagines with the stepped model, from the posteriors of
    /// the model before the step; the stepped model and its optimiser are
    /// kept aside until every check has passed.
    pub fn update_with(&mut self, batch: &Batch, noise: UpdateNoise) -> Result<UpdateMetrics, NonFinite> {
        let update = self.updates + 1;
        let check = |quantity: &'static str, value: f32| NonFinite::check(quantity, value, update);
        let config = self.config.clone();
        let config = &config;
        let data = self.sequence_batch(batch);
        let observe = noise
            .observe
            .unwrap_or_else(|| ObserveNoise::draw(&self.nets.world_model, &data));
        let (loss, grads, posts) = self
            .nets
            .world_model
            .loss_and_gradients_with(&data, self.update_parts, &observe);
        let scalar = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        let mut metrics = UpdateMetrics {
            world_model_loss: check("world-model loss", scalar(&loss.total))?,
            decoder_loss: check("decoder loss", scalar(&loss.decoder))?,
            reward_loss: check("reward loss", scalar(&loss.reward))?,
            continue_loss: check("continue loss", scalar(&loss.cont))?,
            dynamics_loss: check("dynamics loss", scalar(&loss.dynamics))?,
            representation_loss: check("representation loss", scalar(&loss.representation))?,
            kl: scalar(&loss.kl),
            posterior_entropy: scalar(&loss.posterior_entropy),
            prior_entropy: scalar(&loss.prior_entropy),
            ..UpdateMetrics::default()
        };
        let (wm_grads, norm) = clip_global_norm(&self.nets.world_model, grads, config.model_clip as f32);
        metrics.world_model_grad_norm = check("world-model gradient norm", norm)?;

        let mut world_model_optimizer = self.optimizers.world_model.clone();
        let world_model = world_model_optimizer.step(config.model_lr, self.nets.world_model.clone(), wm_grads);

        let (imagination, first_continue) = self.imagination(&world_model, &posts, &data, batch, noise.roll);
        let nets = BehaviorNets {
            world_model: &world_model,
            actor: &self.nets.actor,
            critic: &self.nets.critic,
            slow_critic: &self.nets.slow_critic,
        };
        let mut return_scale = self.return_scale;
        let (scale, parts) = (&mut return_scale, self.update_parts);
        let behavior = match noise.imagination {
            Some(given) => behavior_update_with(config, nets, imagination, first_continue, scale, parts, given),
            None => behavior_update(config, nets, imagination, first_continue, scale, parts),
        };
        metrics.actor_loss = check("actor loss", behavior.actor)?;
        metrics.critic_loss = check("critic loss", behavior.critic)?;
        metrics.actor_entropy = check("actor entropy", behavior.entropy)?;
        metrics.imagined_return = check("imagined return", behavior.mean_return)?;
        metrics.return_scale = check("return scale", behavior.return_scale)?;
        let actor_clip = config.actor_critic_clip as f32;
        let (actor_grads, norm) = clip_global_norm(&self.nets.actor, behavior.actor_grads, actor_clip);
        metrics.actor_grad_norm = check("actor gradient norm", norm)?;
        let (critic_grads, norm) = clip_global_norm(&self.nets.critic, behavior.critic_grads, actor_clip);
        metrics.critic_grad_norm = check("critic gradient norm", norm)?;

        // Everything is finite: apply.
        self.nets.world_model = world_model;
        self.optimizers.world_model = world_model_optimizer;
        self.return_scale = return_scale;
        let nets = &mut self.nets;
        let opt = &mut self.optimizers;
        nets.actor = opt.actor.step(config.actor_critic_lr, nets.actor.clone(), actor_grads);
        nets.critic = opt.critic.step(config.critic_lr(), nets.critic.clone(), critic_grads);
        // The reference's slow critic is a full copy after the first update
        // (its initial weights never count), then an EMA.
        let mix = if self.updates == 0 {
            1.0
        } else {
            config.slow_critic_mix as f32
        };
        nets.slow_critic = ema_update(nets.slow_critic.clone(), &nets.critic, mix);
        self.updates = update;
        Ok(metrics)
    }
}

#[cfg(test)]
mod tests;
