//! The world model's loss (reconstruction, reward, continue, balanced KL
//! with free bits) and its gradients, the sequences split into parts on
//! threads.

use burn::module::Module;
use burn::optim::GradientsParams;
use burn::tensor::activation::log_sigmoid;
use burn::tensor::{Gradients, Tensor};
use rayon::prelude::*;

use super::super::dist::latent_terms;
use super::super::optim::{split_rows, sum_gradients};
use super::super::rssm::LatentState;
use super::super::squared_error::squared_error_rows;
use super::{ObserveNoise, SequenceBatch, WorldModel};

/// Per-term losses of one update, averaged over the batch and time (for
/// metrics; `total` carries the gradient).
#[derive(Clone, Debug)]
pub struct WorldModelLoss {
    pub total: Tensor<1>,
    pub decoder: Tensor<1>,
    pub reward: Tensor<1>,
    pub cont: Tensor<1>,
    pub dynamics: Tensor<1>,
    pub representation: Tensor<1>,
    pub kl: Tensor<1>,
    /// Entropies of the posterior and the prior latents (summed over the
    /// latents), for metrics only.
    pub posterior_entropy: Tensor<1>,
    pub prior_entropy: Tensor<1>,
}

impl WorldModelLoss {
    /// Every term times `share` (a part's weight in a batch split in parts).
    fn weighted(self, share: f32) -> Self {
        self.map(|term| term.mul_scalar(share))
    }

    fn detach(self) -> Self {
        self.map(Tensor::detach)
    }

    fn map(self, f: impl Fn(Tensor<1>) -> Tensor<1>) -> Self {
        Self {
            total: f(self.total),
            decoder: f(self.decoder),
            reward: f(self.reward),
            cont: f(self.cont),
            dynamics: f(self.dynamics),
            representation: f(self.representation),
            kl: f(self.kl),
            posterior_entropy: f(self.posterior_entropy),
            prior_entropy: f(self.prior_entropy),
        }
    }

    /// The terms of the parts added up.
    fn sum(parts: Vec<Self>) -> Self {
        parts
            .into_iter()
            .reduce(|a, b| Self {
                total: a.total + b.total,
                decoder: a.decoder + b.decoder,
                reward: a.reward + b.reward,
                cont: a.cont + b.cont,
                dynamics: a.dynamics + b.dynamics,
                representation: a.representation + b.representation,
                kl: a.kl + b.kl,
                posterior_entropy: a.posterior_entropy + b.posterior_entropy,
                prior_entropy: a.prior_entropy + b.prior_entropy,
            })
            .expect("at least one part")
    }
}

impl WorldModel {
    /// The loss of one batch: decoder (squared error summed over the
    /// observation, in symlog space for vectors), reward (two-hot), continue (Bernoulli on
    /// 1 - is_terminal), and the balanced KL with free bits, each averaged
    /// over batch and time. Also returns the posteriors for imagination.
    pub fn loss(&self, batch: &SequenceBatch) -> (WorldModelLoss, Vec<LatentState>) {
        self.loss_with(batch, &ObserveNoise::draw(self, batch))
    }

    /// The loss and its gradients, computed in up to `parts` parts of the
    /// batch's sequences on rayon's threads, as the behaviour update's parts
    /// are (`agent::behavior::behavior_update`): each part on its own fork
    /// of the model (its own autodiff graph), its loss weighted by its share
    /// of the sequences, the gradients added; the latents' draws are made
    /// first, for the whole batch, so the result does not depend on the
    /// split beyond the order of floating-point sums. Returns the loss
    /// (detached: for metrics), the gradients and the posteriors.
    pub fn loss_and_gradients(
        &self,
        batch: &SequenceBatch,
        parts: usize,
    ) -> (WorldModelLoss, GradientsParams, Vec<LatentState>) {
        self.loss_and_gradients_with(batch, parts, &ObserveNoise::draw(self, batch))
    }

    /// [`WorldModel::loss_and_gradients`] with given draws for the latents.
    pub fn loss_and_gradients_with(
        &self,
        batch: &SequenceBatch,
        parts: usize,
        noise: &ObserveNoise,
    ) -> (WorldModelLoss, GradientsParams, Vec<LatentState>) {
        let b = batch.obs.dims()[0];
        let device = batch.obs.device();
        let ranges = split_rows(b, parts);
        let parts = ranges.len();
        let results: Vec<(WorldModelLoss, GradientsParams, Vec<LatentState>)> = ranges
            .par_iter()
            .map(|rows| {
                let model = self.clone().fork(&device);
                let share = rows.len() as f32 / b as f32;
                let part = batch.rows(rows.clone());
                let embedding = model.embed_sequences(&part);
                let steps = StepLeaves::new(&model, &embedding);
                let (loss, posts) = model.loss_embedded(&part, &steps.leaves, &noise.rows(rows.clone()));
                let loss = loss.weighted(share);
                let mut grads = loss.total.backward();
                let encoder = steps.backward(embedding, &mut grads);
                let grads = sum_gradients(
                    &model,
                    vec![
                        GradientsParams::from_grads(grads, &model),
                        GradientsParams::from_grads(encoder, &model),
                    ],
                );
                let posts = posts.into_iter().map(LatentState::detach).collect();
                (loss.detach(), grads, posts)
            })
            .collect();
        let mut losses = Vec::with_capacity(parts);
        let mut grads = Vec::with_capacity(parts);
        let mut posts_by_part = Vec::with_capacity(parts);
        for (loss, part_grads, posts) in results {
            losses.push(loss);
            grads.push(part_grads);
            posts_by_part.push(posts);
        }
        // Per step, the parts' states one after the other: the batch's order.
        let posts = (0..posts_by_part[0].len())
            .map(|step| LatentState::cat(posts_by_part.iter().map(|part| part[step].clone()).collect()))
            .collect();
        (WorldModelLoss::sum(losses), sum_gradients(self, grads), posts)
    }

    /// [`WorldModel::loss`] with given draws for the latents.
    pub fn loss_with(&self, batch: &SequenceBatch, noise: &ObserveNoise) -> (WorldModelLoss, Vec<LatentState>) {
        let steps = self.step_embeddings(self.embed_sequences(batch));
        self.loss_embedded(batch, &steps, noise)
    }

    /// [`WorldModel::loss_with`] with the observations' embeddings given,
    /// one [B, embed] per step.
    fn loss_embedded(
        &self,
        batch: &SequenceBatch,
        steps: &[Tensor<2>],
        noise: &ObserveNoise,
    ) -> (WorldModelLoss, Vec<LatentState>) {
        let [b, t, _] = batch.obs.dims();
        let n = b * t;
        let (posts, priors) = self.observe_embedded(batch, steps, None, noise);
        // [B, T, ...] in the same (batch-major) order as the batch.
        let stack2 = |parts: Vec<Tensor<2>>, width: usize| Tensor::stack::<3>(parts, 1).reshape([n, width]);
        let features = stack2(
            posts.iter().map(LatentState::features).collect(),
            self.rssm.feature_size(),
        );
        let latents = self.rssm.latent_shape();
        let stack3 = |parts: Vec<Tensor<3>>| Tensor::stack::<4>(parts, 1).reshape([n, latents.0, latents.1]);
        let post_probs = stack3(posts.iter().map(|p| p.probs.clone()).collect());
        let prior_probs = stack3(priors);

        let target = self.decoder_target(batch.obs.clone().reshape([n, self.obs_dim]));
        let decoder = squared_error_rows(self.decoder_output(features.clone()), target).mean();
        let reward = self
            .two_hot()
            .log_prob(self.reward.forward(features.clone()), batch.reward.clone().reshape([n]))
            .mean()
            .neg();
        let cont_target = batch.is_terminal.clone().reshape([n]).neg().add_scalar(1.0);
        let logits = self.cont.forward(features).reshape([n]);
        // -log p of a Bernoulli: -(c log sigmoid(l) + (1 - c) log sigmoid(-l)).
        let cont = (cont_target.clone() * log_sigmoid(logits.clone())
            + cont_target.neg().add_scalar(1.0) * log_sigmoid(logits.neg()))
        .mean()
        .neg();
        let latent = latent_terms(post_probs, prior_probs, self.free_bits);
        let (dynamics, representation, kl) = (latent.dynamics.mean(), latent.representation.mean(), latent.kl.mean());
        let (posterior_entropy, prior_entropy) = (latent.posterior_entropy.mean(), latent.prior_entropy.mean());
        let total = decoder.clone()
            + reward.clone()
            + cont.clone()
            + dynamics.clone().mul_scalar(self.kl_dynamics_scale)
            + representation.clone().mul_scalar(self.kl_representation_scale);
        (
            WorldModelLoss {
                total,
                decoder,
                reward,
                cont,
                dynamics,
                representation,
                kl,
                posterior_entropy,
                prior_entropy,
            },
            posts,
        )
    }
}

/// The embeddings of a part's steps as leaves of the loss's graph, and the
/// encoder differentiated in a second pass from their gradients.
///
/// The posterior reads step t's embedding, [B, embed], out of the
/// sequences' [B, T, embed]. As a slice of the tracked embedding, each
/// step's backward pass would build a zero-filled [B, T, embed] gradient
/// and add it to the embedding's (burn's slice backward): T buffers of the
/// whole embedding for T steps, most of the time the world model's backward
/// pass spent outside its kernels after the products. Here the steps are
/// slices of the detached embedding, each a leaf; after the loss's backward
/// pass their gradients are stacked into the embedding's, and the encoder
/// is differentiated from it alone. Each element of the embedding's
/// gradient is its step's (the slices' sums added only zeros to it), so the
/// gradients are those of the one-pass form.
struct StepLeaves {
    leaves: Vec<Tensor<2>>,
}

impl StepLeaves {
    fn new(model: &WorldModel, embedding: &Tensor<3>) -> Self {
        let leaves = model
            .step_embeddings(embedding.clone().detach())
            .into_iter()
            .map(Tensor::require_grad)
            .collect();
        Self { leaves }
    }

    /// The encoder's gradients: the backward pass of `embedding` (the
    /// tracked [B, T, embed] the leaves were taken from) from the leaves'
    /// gradients in `grads`, which it takes out of them.
    fn backward(self, embedding: Tensor<3>, grads: &mut Gradients) -> Gradients {
        let [b, _, width] = embedding.dims();
        let device = embedding.device();
        let steps: Vec<Tensor<2>> = self
            .leaves
            .iter()
            .map(|leaf| match leaf.grad_remove(grads) {
                Some(grad) => grad,
                // A step nothing read (none does today): no gradient.
                None => Tensor::zeros([b, width], &device),
            })
            .collect();
        let grad = Tensor::stack::<3>(steps, 1);
        (embedding * grad).sum().backward()
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{batch, tiny};
    use super::*;
    use crate::env::TaskRng;
    use crate::model::optim::flat;
    use burn::tensor::Device;
    use rand::SeedableRng;

    #[test]
    fn the_encoders_second_pass_gives_the_gradients_of_one_pass() {
        let device = Device::flex().autodiff();
        let model = WorldModel::new(&tiny(), 5, None, 2, &mut TaskRng::seed_from_u64(6), &device);
        let data = batch(3, 4, 5, 2, &device);
        let noise = ObserveNoise::draw(&model, &data);
        let (_, two_passes, _) = model.loss_and_gradients_with(&data, 1, &noise);
        // The one-pass form: each step's embedding sliced from the tracked
        // embedding, everything differentiated by one backward pass.
        let (loss, _) = model.loss_with(&data, &noise);
        let one_pass = GradientsParams::from_grads(loss.total.backward(), &model);
        let (a, b) = (flat::gradients(&model, &one_pass), flat::gradients(&model, &two_passes));
        assert_eq!(a.len(), b.len());
        // The encoder's layers come first and have gradients in both.
        assert!(!a[0].is_empty() && a[0].iter().any(|v| *v != 0.0));
        for (i, (p, q)) in a.iter().zip(&b).enumerate() {
            assert_eq!(p, q, "parameter {i}");
        }
    }
}
