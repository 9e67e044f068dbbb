//! The recurrent state-space model of DreamerV3 (2023): a LayerNorm GRU
//! for the deterministic state h and categorical latents z (with unimix and
//! straight-through samples), a learned initial state, the prior
//! (`img_step`) and the posterior (`obs_step`).

use crate::model::dense;
use crate::model::latent_ops::clip_action;
use crate::model::norm::norm_gru;
use burn::module::{Module, Param};
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

use super::dist::{straight_through_sample, straight_through_sample_with, unimix_probs};
use super::nets::{DenseLayer, layer_norm, linear};
use crate::env::TaskRng;

/// The model state m = (h, z) of a batch.
#[derive(Clone, Debug)]
pub struct LatentState {
    /// h [B, deter].
    pub deter: Tensor<2>,
    /// z [B, stoch * classes]: one-hot per latent, flattened.
    pub stoch: Tensor<2>,
    /// The distribution z was drawn from, [B, stoch, classes] (with unimix).
    pub probs: Tensor<3>,
}

impl LatentState {
    /// concat(h, z): what the heads, the actor and the critic read.
    pub fn features(&self) -> Tensor<2> {
        Tensor::cat(vec![self.deter.clone(), self.stoch.clone()], 1)
    }

    pub fn batch(&self) -> usize {
        self.deter.dims()[0]
    }

    /// Some rows of the batch.
    pub fn rows(&self, rows: std::ops::Range<usize>) -> Self {
        let [_, deter] = self.deter.dims();
        let [_, stoch] = self.stoch.dims();
        let [_, latents, classes] = self.probs.dims();
        Self {
            deter: self.deter.clone().slice([rows.clone(), 0..deter]),
            stoch: self.stoch.clone().slice([rows.clone(), 0..stoch]),
            probs: self.probs.clone().slice([rows, 0..latents, 0..classes]),
        }
    }

    /// The states of several parts of a batch, one after the other.
    pub fn cat(mut parts: Vec<LatentState>) -> Self {
        if parts.len() == 1 {
            // One part is the whole: no copy.
            return parts.pop().expect("one part");
        }
        let (mut deter, mut stoch, mut probs) = (Vec::new(), Vec::new(), Vec::new());
        for part in parts {
            deter.push(part.deter);
            stoch.push(part.stoch);
            probs.push(part.probs);
        }
        Self {
            deter: Tensor::cat(deter, 0),
            stoch: Tensor::cat(stoch, 0),
            probs: Tensor::cat(probs, 0),
        }
    }

    /// Stops gradients through the state.
    pub fn detach(self) -> Self {
        Self {
            deter: self.deter.detach(),
            stoch: self.stoch.detach(),
            probs: self.probs.detach(),
        }
    }

    /// Rows taken from `other` where `mask` [B, 1] is 1, from `self` where 0.
    pub fn blend(self, other: &LatentState, mask: &Tensor<2>) -> Self {
        let keep = mask.clone().neg().add_scalar(1.0);
        let b = self.batch();
        let mask3 = mask.clone().reshape([b, 1, 1]);
        let keep3 = keep.clone().reshape([b, 1, 1]);
        Self {
            deter: self.deter * keep.clone() + other.deter.clone() * mask.clone(),
            stoch: self.stoch * keep + other.stoch.clone() * mask.clone(),
            probs: self.probs * keep3 + other.probs.clone() * mask3,
        }
    }
}

/// A GRU cell with LayerNorm on its gates and the update gate biased
/// towards keeping the state (DreamerV3: update = sigmoid(u - 1)).
#[derive(Module, Debug)]
pub struct NormGru {
    gates: Linear,
    norm: LayerNorm,
    deter: usize,
}

impl NormGru {
    pub fn new(input: usize, deter: usize, rng: &mut TaskRng, device: &Device) -> Self {
        Self {
            gates: linear(input + deter, 3 * deter, false, 1.0, rng, device),
            norm: layer_norm(3 * deter, device),
            deter,
        }
    }

    pub fn forward(&self, x: Tensor<2>, h: Tensor<2>) -> Tensor<2> {
        let gates = dense::forward(&self.gates, Tensor::cat(vec![x, h.clone()], 1));
        norm_gru(gates, &self.norm, h)
    }
}

#[derive(Module, Debug)]
pub struct Rssm {
    img_in: DenseLayer,
    gru: NormGru,
    img_out: DenseLayer,
    prior_logits: Linear,
    obs_out: DenseLayer,
    post_logits: Linear,
    /// h_0 = tanh(initial).
    initial: Param<Tensor<1>>,
    deter: usize,
    stoch: usize,
    classes: usize,
    unimix: f64,
}

/// The sizes an [`Rssm`] is built with.
#[derive(Clone, Copy, Debug)]
pub struct RssmSizes {
    pub deter: usize,
    pub units: usize,
    pub stoch: usize,
    pub classes: usize,
    pub action_dim: usize,
    pub embed: usize,
    pub unimix: f64,
}

impl Rssm {
    pub fn new(sizes: RssmSizes, rng: &mut TaskRng, device: &Device) -> Self {
        let latent = sizes.stoch * sizes.classes;
        Self {
            img_in: DenseLayer::new(latent + sizes.action_dim, sizes.units, rng, device),
            gru: NormGru::new(sizes.units, sizes.deter, rng, device),
            img_out: DenseLayer::new(sizes.deter, sizes.units, rng, device),
            prior_logits: linear(sizes.units, latent, true, 1.0, rng, device),
            obs_out: DenseLayer::new(sizes.deter + sizes.embed, sizes.units, rng, device),
            post_logits: linear(sizes.units, latent, true, 1.0, rng, device),
            initial: Param::from_tensor(Tensor::zeros([sizes.deter], device)),
            deter: sizes.deter,
            stoch: sizes.stoch,
            classes: sizes.classes,
            unimix: sizes.unimix,
        }
    }

    pub fn deter_size(&self) -> usize {
        self.deter
    }

    /// Size of z (stoch x classes).
    pub fn stoch_size(&self) -> usize {
        self.stoch * self.classes
    }

    /// (latents, classes) of z.
    pub fn latent_shape(&self) -> (usize, usize) {
        (self.stoch, self.classes)
    }

    /// Size of concat(h, z).
    pub fn feature_size(&self) -> usize {
        self.deter + self.stoch * self.classes
    }

    /// Unimix probabilities [B, stoch, classes] of logits [B, stoch * classes].
    fn probs(&self, logits: Tensor<2>) -> Tensor<3> {
        let b = logits.dims()[0];
        unimix_probs(logits.reshape([b, self.stoch, self.classes]), self.unimix)
    }

    /// A straight-through sample of z, flattened.
    fn sample(&self, probs: Tensor<3>) -> Tensor<2> {
        let b = probs.dims()[0];
        straight_through_sample(probs.reshape([b * self.stoch, self.classes])).reshape([b, self.stoch * self.classes])
    }

    /// The sample of z for given uniform draws [B, stoch].
    fn sample_with(&self, probs: Tensor<3>, uniform: Tensor<2>) -> Tensor<2> {
        let b = probs.dims()[0];
        straight_through_sample_with(
            probs.reshape([b * self.stoch, self.classes]),
            uniform.reshape([b * self.stoch, 1]),
        )
        .reshape([b, self.stoch * self.classes])
    }

    /// The learned initial state: h_0 = tanh(w), z_0 = the mode of the
    /// prior at h_0.
    pub fn initial(&self, batch: usize) -> LatentState {
        let deter = self.initial.val().tanh().unsqueeze_dim::<2>(0).repeat_dim(0, batch);
        let probs = self.probs(dense::forward(&self.prior_logits, self.img_out.forward(deter.clone())));
        let mode = probs.clone().argmax(2).reshape([batch * self.stoch]);
        let stoch = mode
            .one_hot::<2>(self.classes)
            .float()
            .reshape([batch, self.stoch * self.classes]);
        LatentState { deter, stoch, probs }
    }

    /// The prior step: from m_{t-1} and a_{t-1} to the predicted m_t.
    pub fn img_step(&self, previous: &LatentState, action: Tensor<2>) -> LatentState {
        let (deter, probs) = self.prior(previous, action);
        let stoch = self.sample(probs.clone());
        LatentState { deter, stoch, probs }
    }

    /// Rolls the prior forward from `start` through each row's own number
    /// of actions: at step r, rows with r < `lengths[row]` take
    /// `img_step(state, action(r))` ([B, action_dim]; what it holds for the
    /// other rows does not matter), the others keep their state. This is
    /// how Latent reaches the present from a delivered observation, in
    /// training and in acting, and how a policy catches up with
    /// observations that arrived together.
    pub fn roll_prior(
        &self,
        start: LatentState,
        lengths: &[usize],
        action: impl FnMut(usize) -> Tensor<2>,
    ) -> LatentState {
        let (b, device) = (lengths.len(), start.deter.device());
        let draw = |_| Tensor::random([b, self.stoch], Distribution::Uniform(0.0, 1.0), &device);
        self.roll_prior_with(start, lengths, action, draw)
    }

    /// [`Rssm::roll_prior`] with given uniform draws [B, stoch] for the z
    /// of each step r (`draws(r)`).
    pub fn roll_prior_with(
        &self,
        start: LatentState,
        lengths: &[usize],
        mut action: impl FnMut(usize) -> Tensor<2>,
        mut draws: impl FnMut(usize) -> Tensor<2>,
    ) -> LatentState {
        let b = lengths.len();
        let device = start.deter.device();
        let longest = lengths.iter().copied().max().unwrap_or(0);
        let mut state = start;
        for r in 0..longest {
            let next = self.img_step_with(&state, action(r), draws(r));
            let takes: Vec<f32> = lengths.iter().map(|&n| f32::from(u8::from(r < n))).collect();
            let mask = Tensor::from_data(TensorData::new(takes, [b, 1]), &device);
            state = state.blend(&next, &mask);
        }
        state
    }

    /// [`Rssm::img_step`] with given uniform draws [B, stoch] for z
    /// (imagination draws them up front, so that its parts on other threads
    /// take the same numbers in any order).
    pub fn img_step_with(&self, previous: &LatentState, action: Tensor<2>, uniform: Tensor<2>) -> LatentState {
        let (deter, probs) = self.prior(previous, action);
        let stoch = self.sample_with(probs.clone(), uniform);
        LatentState { deter, stoch, probs }
    }

    /// h_t and the prior's probabilities from m_{t-1} and a_{t-1}. Actions
    /// are clipped to [-1, 1] first, as the reference's `action_clip` does:
    /// each component scaled by sg(1 / max(1, |a|)), so that an imagined
    /// action sampled beyond the bounds keeps its gradient.
    fn prior(&self, previous: &LatentState, action: Tensor<2>) -> (Tensor<2>, Tensor<3>) {
        let action = clip_action(action);
        let x = self
            .img_in
            .forward(Tensor::cat(vec![previous.stoch.clone(), action], 1));
        let deter = self.gru.forward(x, previous.deter.clone());
        let probs = self.probs(dense::forward(&self.prior_logits, self.img_out.forward(deter.clone())));
        (deter, probs)
    }

    /// The posterior step: the prior from (m_{t-1}, a_{t-1}), then z_t from
    /// h_t and the embedded observation. Where `is_first` [B, 1] is 1 the
    /// previous state and action are replaced by the initial state and zero.
    /// Returns the posterior and the prior's probabilities [B, stoch, classes].
    pub fn obs_step(
        &self,
        previous: &LatentState,
        action: Tensor<2>,
        embed: Tensor<2>,
        is_first: &Tensor<2>,
    ) -> (LatentState, Tensor<3>) {
        let b = previous.batch();
        let device = embed.device();
        let draw = || Tensor::random([b, self.stoch], Distribution::Uniform(0.0, 1.0), &device);
        // A draw for the prior's sample is still made (and not used), so
        // that the stream of draws, and so an agent's acting, is what it
        // was when the prior was sampled too.
        let _prior_draw = draw();
        let starts = Some((is_first, &self.initial(b)));
        self.obs_step_with(previous, action, embed, starts, draw())
    }

    /// [`Rssm::obs_step`] with given uniform draws [B, stoch] for the
    /// posterior's z, and the rows that start an episode
    /// given as `Some((is_first, initial))` with `initial` =
    /// `self.initial(B)` (computed once for a whole sequence), or `None`
    /// when no row does (the same result, without the blend).
    pub fn obs_step_with(
        &self,
        previous: &LatentState,
        action: Tensor<2>,
        embed: Tensor<2>,
        starts: Option<(&Tensor<2>, &LatentState)>,
        post_draws: Tensor<2>,
    ) -> (LatentState, Tensor<3>) {
        let (previous, action) = match starts {
            Some((is_first, initial)) => (
                previous.clone().blend(initial, is_first),
                action * is_first.clone().neg().add_scalar(1.0),
            ),
            None => (previous.clone(), action),
        };
        // The prior's probabilities only: training reads them (the KL),
        // never a sample of the prior.
        let (deter, prior_probs) = self.prior(&previous, action);
        let x = self.obs_out.forward(Tensor::cat(vec![deter.clone(), embed], 1));
        let probs = self.probs(dense::forward(&self.post_logits, x));
        let stoch = self.sample_with(probs.clone(), post_draws);
        (LatentState { deter, stoch, probs }, prior_probs)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn each_row_rolls_through_its_own_number_of_actions() {
        let device = Device::flex();
        let sizes = RssmSizes {
            deter: 8,
            units: 8,
            stoch: 2,
            classes: 3,
            action_dim: 2,
            embed: 4,
            unimix: 0.01,
        };
        let rssm = Rssm::new(sizes, &mut TaskRng::seed_from_u64(2), &device);
        let start = rssm.img_step(&rssm.initial(3), Tensor::ones([3, 2], &device));
        let action = |r: usize| Tensor::<2>::ones([3, 2], &device).mul_scalar(0.5 - r as f64);
        let rolled = rssm.roll_prior(start.clone(), &[0, 1, 3], action);
        let row = |s: &LatentState, i: usize| {
            let one = s.rows(i..i + 1);
            (one.deter.into_data(), one.stoch.into_data(), one.probs.into_data())
        };
        // No actions: the state as it was.
        assert_eq!(row(&rolled, 0), row(&start, 0));
        // One action: the prior's deterministic state after one step.
        let once = rssm.img_step(&start, action(0));
        assert_eq!(row(&rolled, 1).0, row(&once, 1).0);
        // Three: moved on from there.
        assert_ne!(row(&rolled, 2).0, row(&once, 2).0);
        // Rolling nothing anywhere draws nothing and changes nothing.
        let still = rssm.roll_prior(start.clone(), &[0, 0, 0], action);
        assert_eq!(row(&still, 2), row(&start, 2));
    }
}
