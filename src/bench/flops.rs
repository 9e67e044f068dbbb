//! The floating-point operations of one training update of a vector-input
//! DreamerV3 agent, counted from the model's shapes: every matrix product,
//! forward and backward (docs/performance.md, "Counting an update's
//! FLOPs", states the formula). Element-wise work (activations,
//! LayerNorm, the distributions) is left out: it is a few per cent of the
//! products for every preset, and it is not what a GEMM limit measures.
//!
//! A product of n rows through a layer of `fan_in` x `fan_out` costs
//! 2 n fan_in fan_out forward; its backward pass costs the same again for
//! the gradient of the weights and again for the gradient of its input,
//! each counted only where the update needs it.
//!
//! From pictures, the encoder and decoder are convolutions: a stage of
//! `positions` output positions per picture with a k x k kernel from `c`
//! to `o` channels is the product of `positions` rows through a
//! `k k c` x `o` layer (the patch matrix, `model::patches`), and a
//! transposed stage is its input's positions through a `c` x `k k o`
//! layer. Counted the same way.

use crate::env::FrameShape;
use crate::env::pixels::CHANNELS;
use crate::model::ModelConfig;
use crate::model::conv;
use crate::strategy::{ImaginationStart, Strategy};

/// What an update's size depends on besides the model configuration.
#[derive(Clone, Copy, Debug)]
pub struct UpdateShape {
    pub obs_dim: usize,
    pub action_dim: usize,
    pub batch: usize,
    pub seq_len: usize,
    /// Imagination starts (batch x seq_len, or fewer).
    pub starts: usize,
    pub strategy: Strategy,
    /// The constant training delay (Extended and Memoryless imagine
    /// horizon + delay steps; Latent rolls each start `delay` prior steps).
    pub delay: usize,
    /// Pictures of this size instead of `obs_dim` values.
    pub frame: Option<FrameShape>,
}

/// An update's matrix-product FLOPs by phase.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct UpdateFlops {
    /// Encoder, RSSM over the sequences (with the initial state each step
    /// computes), decoder, reward and continue heads.
    pub world_model_forward: f64,
    /// Their gradients (weights and inputs).
    pub world_model_backward: f64,
    /// The prior steps and the actor's decisions of imagination, Latent's
    /// roll to the present, and the heads and critics that score it.
    pub behaviour_forward: f64,
    /// The actor's loss back through the scores and the dynamics (input
    /// gradients only: those networks are not trained by it), the actor's
    /// and the critic's weight gradients.
    pub behaviour_backward: f64,
}

impl UpdateFlops {
    pub fn total(&self) -> f64 {
        self.world_model_forward + self.world_model_backward + self.behaviour_forward + self.behaviour_backward
    }
}

/// A stack of dense layers: (fan_in, fan_out) of each.
fn stack(input: usize, width: usize, layers: usize, output: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::with_capacity(layers + 1);
    let mut from = input;
    for _ in 0..layers {
        out.push((from, width));
        from = width;
    }
    out.push((from, output));
    out
}

/// Forward FLOPs of `rows` through `layers`.
fn forward(rows: usize, layers: &[(usize, usize)]) -> f64 {
    layers.iter().map(|&(i, o)| 2.0 * (rows * i * o) as f64).sum()
}

/// The convolutional encoder of `depth` over pictures `frame`: its stages
/// as layers (fan_in, fan_out) with the output positions per picture.
fn picture_encoder(frame: FrameShape, depth: usize) -> Vec<(usize, (usize, usize))> {
    (0..conv::stages(frame.height.min(frame.width)))
        .map(|i| {
            let from = if i == 0 { CHANNELS } else { conv::channels(depth, i - 1) };
            let positions = (frame.height >> (i + 1)) * (frame.width >> (i + 1));
            (positions, (conv::GEOMETRY.row_len(from), conv::channels(depth, i)))
        })
        .collect()
}

/// The convolutional decoder's transposed stages, as layers with the
/// input positions per picture (its dense input layer is counted apart).
fn picture_decoder(frame: FrameShape, depth: usize) -> Vec<(usize, (usize, usize))> {
    (0..conv::stages(frame.height.min(frame.width)))
        .rev()
        .map(|i| {
            let from = conv::channels(depth, i);
            let to = if i == 0 { CHANNELS } else { conv::channels(depth, i - 1) };
            let positions = (frame.height >> (i + 1)) * (frame.width >> (i + 1));
            (positions, (from, conv::GEOMETRY.row_len(to)))
        })
        .collect()
}

/// Forward FLOPs of `pictures` through convolution stages.
fn stages_forward(pictures: usize, stages: &[(usize, (usize, usize))]) -> f64 {
    stages
        .iter()
        .map(|&(positions, layer)| forward(pictures * positions, &[layer]))
        .sum()
}

/// The update's FLOPs (see the module's header).
pub fn update_flops(config: &ModelConfig, shape: &UpdateShape) -> UpdateFlops {
    let &UpdateShape {
        obs_dim,
        action_dim,
        batch,
        seq_len,
        starts,
        strategy,
        delay,
        frame,
    } = shape;
    let (d, u, lh) = (config.deter, config.units, config.layers);
    let z = config.stoch * config.classes;
    let f = d + z;
    let (e, le) = (config.encoder_units, config.encoder_layers);
    let n = batch * seq_len;
    // The observations' encoder and decoder forward, the encoder's first
    // layer (whose input gradient nobody needs), and the embedding's size.
    let (encode, decode, first, embed) = match frame {
        None => {
            let encoder = stack(obs_dim, e, le.max(1) - 1, e);
            let decoder = stack(f, e, le, obs_dim);
            (forward(n, &encoder), forward(n, &decoder), forward(n, &encoder[..1]), e)
        }
        Some(frame) => {
            let depth = config.cnn_depth;
            let encoder = picture_encoder(frame, depth);
            let decoder = picture_decoder(frame, depth);
            let stages = encoder.len();
            // The last stage's activations, flattened; the decoder's dense
            // layer makes activations of that size from the features.
            let embed = conv::channels(depth, stages - 1) * (frame.height >> stages) * (frame.width >> stages);
            (
                stages_forward(n, &encoder),
                forward(n, &[(f, embed)]) + stages_forward(n, &decoder),
                stages_forward(n, &encoder[..1]),
                embed,
            )
        }
    };

    // One prior step (img_step) and the posterior's extra layers.
    let prior = [(z + action_dim, u), (u + d, 3 * d), (d, u), (u, z)];
    let initial = [(d, u), (u, z)];
    let posterior = [(d + embed, u), (u, z)];
    let reward = stack(f, u, lh, config.bins);
    let cont = stack(f, u, lh, 1);
    let critic = stack(f, u, lh, config.bins);

    let per_step = forward(batch, &prior) + forward(batch, &initial) + forward(batch, &posterior);
    let heads = decode + forward(n, &reward) + forward(n, &cont);
    let world_model_forward = encode + seq_len as f64 * per_step + heads;
    // Weights and inputs of every layer, but the observations' own gradient.
    let world_model_backward = 2.0 * world_model_forward - first;

    let horizon = config.horizon;
    let how = strategy.imagination_start();
    let steps = strategy.imagined_steps(horizon, delay);
    let pending = strategy.actor_action_inputs(delay, action_dim);
    let actor = stack(f + pending, u, lh, 2 * action_dim);
    let imagine = steps as f64 * forward(starts, &prior);
    let decide = horizon as f64 * forward(starts, &actor);
    let roll = if how == ImaginationStart::RolledPrior {
        delay as f64 * forward(starts, &prior) + forward(starts, &cont)
    } else {
        0.0
    };
    // Rewards, continues and values of the L + 1 states; the slow critic's
    // values of the first L (the critic's own logits for its loss come from
    // the values' forward pass, `model::shared`).
    let states = (steps + 1) * starts;
    let scored = forward(states, &reward) + forward(states, &cont) + forward(states, &critic);
    let critic_loss = forward(steps * starts, &critic);
    let behaviour_forward = imagine + decide + roll + scored + critic_loss;

    // The actor's loss: input gradients through the rewards and values of
    // the states after the first, through the dynamics, and through the
    // actor's hidden layers; weight gradients of the actor. The critic's
    // loss: weight gradients and the hidden layers' input gradients (its
    // inputs are detached).
    let after_start = steps * starts;
    let through_scores = forward(after_start, &reward) + forward(after_start, &critic);
    let through_dynamics = imagine;
    let actor_backward = 2.0 * decide - horizon as f64 * forward(starts, &actor[..1]);
    let critic_backward = 2.0 * forward(steps * starts, &critic) - forward(steps * starts, &critic[..1]);
    let behaviour_backward = through_scores + through_dynamics + actor_backward + critic_backward;

    UpdateFlops {
        world_model_forward,
        world_model_backward,
        behaviour_forward,
        behaviour_backward,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> ModelConfig {
        ModelConfig {
            deter: 4,
            units: 3,
            layers: 1,
            stoch: 2,
            classes: 2,
            encoder_units: 5,
            encoder_layers: 1,
            bins: 7,
            horizon: 2,
            ..ModelConfig::for_tests()
        }
    }

    fn shape(strategy: Strategy, delay: usize) -> UpdateShape {
        UpdateShape {
            obs_dim: 6,
            action_dim: 1,
            batch: 2,
            seq_len: 3,
            starts: 6,
            strategy,
            delay,
            frame: None,
        }
    }

    #[test]
    fn the_world_model_by_hand() {
        // F = 4 + 4 = 8, N = 6 rows, B = 2 per step, T = 3 steps.
        let flops = update_flops(&config(), &shape(Strategy::Agnostic, 0));
        let encoder = 2.0 * 6.0 * 6.0 * 5.0;
        // Prior: (4+1)x3, (3+4)x12, 4x3, 3x4; initial: 4x3, 3x4; posterior: (4+5)x3, 3x4.
        let step = 2.0 * 2.0 * (15 + 84 + 12 + 12 + 12 + 12 + 27 + 12) as f64;
        // Decoder 8x5, 5x6; reward 8x3, 3x7; continue 8x3, 3x1.
        let heads = 2.0 * 6.0 * (40 + 30 + 24 + 21 + 24 + 3) as f64;
        assert_eq!(flops.world_model_forward, encoder + 3.0 * step + heads);
        assert_eq!(flops.world_model_backward, 2.0 * flops.world_model_forward - encoder);
    }

    #[test]
    fn the_behaviour_forward_by_hand() {
        // F = 8, starts S = 6, horizon H = 2, one action; Agnostic: L = 2.
        let flops = update_flops(&config(), &shape(Strategy::Agnostic, 0));
        // Prior per row (5x3, 7x12, 4x3, 3x4), L steps of S rows.
        let imagine = 2.0 * 6.0 * 2.0 * (15 + 84 + 12 + 12) as f64;
        // The actor (8x3, 3x2), H decisions of S rows.
        let decide = 2.0 * 6.0 * 2.0 * (24 + 6) as f64;
        // Reward (8x3, 3x7), continue (8x3, 3x1) and critic (8x3, 3x7) on
        // the (L + 1) S states; the slow critic on the L S.
        let scored = 18.0 * 2.0 * (45 + 27 + 45) as f64;
        let slow = 12.0 * 2.0 * 45.0;
        assert_eq!(flops.behaviour_forward, imagine + decide + scored + slow);
    }

    /// 8 x 8 pictures: one stage of 4 x 4 positions, depth 2. The encoder
    /// is 16 positions through a 48 x 2 layer (4 x 4 x 3 patches), the
    /// embedding 2 x 4 x 4 = 32; the decoder a dense layer 8 x 32, then 16
    /// positions through 2 x 48.
    #[test]
    fn pictures_count_their_convolutions_by_hand() {
        let config = ModelConfig {
            cnn_depth: 2,
            ..config()
        };
        let pictures = UpdateShape {
            frame: Some(FrameShape::square(8)),
            ..shape(Strategy::Agnostic, 0)
        };
        let flops = update_flops(&config, &pictures);
        let encoder = 2.0 * 6.0 * 16.0 * 48.0 * 2.0;
        // Prior and initial as above; the posterior reads the 32-value embedding.
        let step = 2.0 * 2.0 * (15 + 84 + 12 + 12 + 12 + 12 + (4 + 32) * 3 + 12) as f64;
        let decoder = 2.0 * 6.0 * (8.0 * 32.0 + 16.0 * 2.0 * 48.0);
        let heads = decoder + 2.0 * 6.0 * (24 + 21 + 24 + 3) as f64;
        assert_eq!(flops.world_model_forward, encoder + 3.0 * step + heads);
        assert_eq!(flops.world_model_backward, 2.0 * flops.world_model_forward - encoder);
        // Imagination does not see pictures.
        let vectors = update_flops(&config, &shape(Strategy::Agnostic, 0));
        assert_eq!(flops.behaviour_forward, vectors.behaviour_forward);
    }

    #[test]
    fn imagining_ahead_costs_the_delay_in_steps_and_actor_inputs() {
        let plain = update_flops(&config(), &shape(Strategy::Agnostic, 0));
        let ahead = update_flops(&config(), &shape(Strategy::Extended, 3));
        let rolled = update_flops(&config(), &shape(Strategy::Latent, 3));
        // The same world model; more imagination for both delayed ones.
        assert_eq!(plain.world_model_forward, ahead.world_model_forward);
        assert!(ahead.behaviour_forward > rolled.behaviour_forward);
        assert!(rolled.behaviour_forward > plain.behaviour_forward);
        // Latent's roll is forward only: its backward pass is the plain one.
        assert_eq!(rolled.behaviour_backward, plain.behaviour_backward);
        assert!(ahead.total() > plain.total());
    }
}
