//! The world model: an encoder (symlog MLP for vectors, convolutions for
//! pictures), the RSSM, a decoder (symlog squared error for vectors,
//! squared error for pictures), a two-hot reward head and a Bernoulli
//! continue head, trained with DreamerV3's balanced KL and free bits.

use crate::model::dense;
use std::ops::Range;

use burn::module::Module;
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};

use super::ModelConfig;
use super::conv::{ConvDecoder, ConvEncoder};
use super::dist::{TwoHot, symexp, symlog};
use super::nets::{DenseLayer, Mlp, linear};
use super::rssm::{LatentState, Rssm, RssmSizes};
use crate::env::{FrameShape, TaskRng};

mod loss;
pub use loss::WorldModelLoss;

/// A batch of replayed sequences, batch-major: [B, T, ...].
#[derive(Clone, Debug)]
pub struct SequenceBatch {
    /// What the agent reads: observation vectors, or pictures' bytes as
    /// numbers (0 to 255), H x W x C flattened.
    pub obs: Tensor<3>,
    /// a_t, the action taken at o_t.
    pub action: Tensor<3>,
    /// r_t, the reward that came with o_t.
    pub reward: Tensor<2>,
    /// 1 where o_t starts an episode (forced on t = 0).
    pub is_first: Tensor<2>,
    /// 1 where o_t is terminal.
    pub is_terminal: Tensor<2>,
}

impl SequenceBatch {
    /// Some of the sequences.
    pub fn rows(&self, rows: Range<usize>) -> Self {
        let [_, t, obs] = self.obs.dims();
        let actions = self.action.dims()[2];
        Self {
            obs: self.obs.clone().slice([rows.clone(), 0..t, 0..obs]),
            action: self.action.clone().slice([rows.clone(), 0..t, 0..actions]),
            reward: self.reward.clone().slice([rows.clone(), 0..t]),
            is_first: self.is_first.clone().slice([rows.clone(), 0..t]),
            is_terminal: self.is_terminal.clone().slice([rows, 0..t]),
        }
    }
}

/// An MLP followed by a linear output layer.
#[derive(Module, Debug)]
pub struct Head {
    body: Mlp,
    out: Linear,
}

impl Head {
    pub fn new(
        input: usize,
        units: usize,
        layers: usize,
        output: usize,
        outscale: f64,
        rng: &mut TaskRng,
        device: &Device,
    ) -> Self {
        let body = Mlp::new(input, units, layers, rng, device);
        let width = if layers == 0 { input } else { units };
        Self {
            body,
            out: linear(width, output, true, outscale, rng, device),
        }
    }

    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        dense::forward(&self.out, self.body.forward(x))
    }

    /// The hidden layers and the output layer.
    pub fn parts(&self) -> (&[DenseLayer], &Linear) {
        (self.body.layers(), &self.out)
    }
}

/// Uniform draws for the latents [`WorldModel::observe`] samples, [T, B,
/// 2 stoch]: per step the prior's, then the posterior's. Only the
/// posterior's are used (training reads the prior's probabilities, never a
/// sample of it); the layout is the reference's, whose draws the golden
/// tests feed, and drawing both keeps the stream of draws as it was.
#[derive(Clone, Debug)]
pub struct ObserveNoise(Tensor<3>);

impl ObserveNoise {
    /// Given draws [T, B, 2 stoch].
    pub fn new(draws: Tensor<3>) -> Self {
        Self(draws)
    }

    pub fn draw(model: &WorldModel, batch: &SequenceBatch) -> Self {
        let [b, t, _] = batch.obs.dims();
        let stoch = model.rssm.latent_shape().0;
        Self(Tensor::random(
            [t, b, 2 * stoch],
            burn::tensor::Distribution::Uniform(0.0, 1.0),
            &batch.obs.device(),
        ))
    }

    /// The posterior's draws [B, stoch] at `step`.
    pub(super) fn step(&self, step: usize) -> Tensor<2> {
        let [_, b, width] = self.0.dims();
        self.0
            .clone()
            .slice([step..step + 1, 0..b, width / 2..width])
            .reshape([b, width - width / 2])
    }

    pub(super) fn rows(&self, rows: Range<usize>) -> Self {
        let [t, _, width] = self.0.dims();
        Self(self.0.clone().slice([0..t, rows, 0..width]))
    }
}

/// Exactly one encoder-decoder pair is present: the MLPs for vector
/// observations or the convolutions for pictures. (The MLPs keep the names
/// they had before pictures, so older checkpoints load.)
#[derive(Module, Debug)]
pub struct WorldModel {
    encoder: Option<Mlp>,
    pub rssm: Rssm,
    decoder: Option<Head>,
    image_encoder: Option<ConvEncoder>,
    image_decoder: Option<ConvDecoder>,
    reward: Head,
    cont: Head,
    /// Numbers per input: the vector's size or the picture's bytes.
    obs_dim: usize,
    action_dim: usize,
    embed_size: usize,
    free_bits: f64,
    kl_dynamics_scale: f64,
    kl_representation_scale: f64,
    bins: usize,
}

impl WorldModel {
    /// A model for vector observations of `obs_dim` values, or, when
    /// `frame` is given, for pictures of that size.
    pub fn new(
        config: &ModelConfig,
        obs_dim: usize,
        frame: Option<FrameShape>,
        action_dim: usize,
        rng: &mut TaskRng,
        device: &Device,
    ) -> Self {
        let image_encoder = frame.map(|f| ConvEncoder::new(f, config.cnn_depth, rng, device));
        let embed = image_encoder
            .as_ref()
            .map_or(config.encoder_units, ConvEncoder::output_size);
        let rssm = Rssm::new(
            RssmSizes {
                deter: config.deter,
                units: config.units,
                stoch: config.stoch,
                classes: config.classes,
                action_dim,
                embed,
                unimix: config.unimix,
            },
            rng,
            device,
        );
        let features = rssm.feature_size();
        let (encoder, decoder, image_decoder) = match frame {
            None => (
                Some(Mlp::new(
                    obs_dim,
                    config.encoder_units,
                    config.encoder_layers.max(1),
                    rng,
                    device,
                )),
                Some(Head::new(
                    features,
                    config.encoder_units,
                    config.encoder_layers,
                    obs_dim,
                    1.0,
                    rng,
                    device,
                )),
                None,
            ),
            Some(f) => (
                None,
                None,
                Some(ConvDecoder::new(features, f, config.cnn_depth, rng, device)),
            ),
        };
        Self {
            encoder,
            decoder,
            image_encoder,
            image_decoder,
            // The reward head starts at zero (outscale 0), as in the reference.
            reward: Head::new(features, config.units, config.layers, config.bins, 0.0, rng, device),
            cont: Head::new(features, config.units, config.layers, 1, 1.0, rng, device),
            rssm,
            obs_dim: frame.map_or(obs_dim, |f| f.len()),
            action_dim,
            embed_size: embed,
            free_bits: config.free_bits,
            kl_dynamics_scale: config.kl_dynamics_scale,
            kl_representation_scale: config.kl_representation_scale,
            bins: config.bins,
        }
    }

    /// The decoder's raw output for features [N, F]: symlog values for
    /// vectors, centred pixels (x / 255 - 0.5) for pictures.
    fn decoder_output(&self, features: Tensor<2>) -> Tensor<2> {
        match (&self.decoder, &self.image_decoder) {
            (Some(mlp), _) => mlp.forward(features),
            (None, Some(conv)) => conv.forward(features),
            (None, None) => unreachable!("a world model has a decoder"),
        }
    }

    /// What the decoder's output is compared with: the inputs [N, D] in its
    /// space.
    fn decoder_target(&self, obs: Tensor<2>) -> Tensor<2> {
        if self.image_decoder.is_some() {
            obs.div_scalar(255.0).sub_scalar(0.5)
        } else {
            symlog(obs)
        }
    }

    pub fn two_hot(&self) -> TwoHot {
        TwoHot::new(self.bins, -20.0, 20.0)
    }

    /// Embeds inputs [N, obs_dim]: vectors (symlog first) or pictures.
    pub fn embed(&self, obs: Tensor<2>) -> Tensor<2> {
        match (&self.encoder, &self.image_encoder) {
            (Some(mlp), _) => mlp.forward(symlog(obs)),
            (None, Some(conv)) => conv.forward(obs),
            (None, None) => unreachable!("a world model has an encoder"),
        }
    }

    /// The inputs [N, obs_dim] the decoder reads from features [N, F], in
    /// the inputs' units (pictures: 0 to 255, not clamped).
    pub fn decode(&self, features: Tensor<2>) -> Tensor<2> {
        let out = self.decoder_output(features);
        if self.image_decoder.is_some() {
            out.add_scalar(0.5).mul_scalar(255.0)
        } else {
            symexp(out)
        }
    }

    /// Predicted rewards [N] of features [N, F].
    pub fn predict_reward(&self, features: Tensor<2>) -> Tensor<1> {
        self.two_hot().mean(self.reward.forward(features))
    }

    /// Continue probabilities [N] of features [N, F].
    pub fn predict_continue(&self, features: Tensor<2>) -> Tensor<1> {
        let n = features.dims()[0];
        crate::model::activation::sigmoid(self.cont.forward(features)).reshape([n])
    }

    /// Runs the posterior over the sequences: returns the posteriors and
    /// the priors' probabilities [B, stoch, classes], time-major (one per
    /// step).
    pub fn observe(&self, batch: &SequenceBatch, start: Option<LatentState>) -> (Vec<LatentState>, Vec<Tensor<3>>) {
        self.observe_with(batch, start, &ObserveNoise::draw(self, batch))
    }

    /// [`WorldModel::observe`] with given draws for the latents.
    pub fn observe_with(
        &self,
        batch: &SequenceBatch,
        start: Option<LatentState>,
        noise: &ObserveNoise,
    ) -> (Vec<LatentState>, Vec<Tensor<3>>) {
        let steps = self.step_embeddings(self.embed_sequences(batch));
        self.observe_embedded(batch, &steps, start, noise)
    }

    /// The sequences' observations embedded, [B, T, embed] (batch-major, as
    /// the batch).
    pub(super) fn embed_sequences(&self, batch: &SequenceBatch) -> Tensor<3> {
        let [b, t, _] = batch.obs.dims();
        let embed = self.embed(batch.obs.clone().reshape([b * t, self.obs_dim]));
        embed.reshape([b, t, self.embed_size])
    }

    /// Each step's embeddings [B, embed] of sequences embedded [B, T, embed].
    pub(super) fn step_embeddings(&self, embed: Tensor<3>) -> Vec<Tensor<2>> {
        let [b, t, _] = embed.dims();
        (0..t)
            .map(|step| {
                embed
                    .clone()
                    .slice([0..b, step..step + 1])
                    .reshape([b, self.embed_size])
            })
            .collect()
    }

    /// [`WorldModel::observe_with`] of the embeddings `steps` (one [B,
    /// embed] per step, [`WorldModel::step_embeddings`]).
    pub(super) fn observe_embedded(
        &self,
        batch: &SequenceBatch,
        steps: &[Tensor<2>],
        start: Option<LatentState>,
        noise: &ObserveNoise,
    ) -> (Vec<LatentState>, Vec<Tensor<3>>) {
        let [b, t, _] = batch.obs.dims();
        let initial = self.rssm.initial(b);
        let mut state = start.unwrap_or_else(|| initial.clone());
        // Which steps start an episode in some row: the others skip the
        // blend with the initial state (it would change nothing).
        let firsts: Vec<f32> = batch
            .is_first
            .clone()
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        let starts_at = |step: usize| (0..b).any(|row| firsts.get(row * t + step).is_none_or(|&f| f != 0.0));
        assert_eq!(steps.len(), t, "one embedding per step");
        let (mut posts, mut priors) = (Vec::with_capacity(t), Vec::with_capacity(t));
        for (step, e) in steps.iter().enumerate() {
            let previous_action = if step == 0 {
                Tensor::zeros([b, self.action_dim], &batch.obs.device())
            } else {
                batch
                    .action
                    .clone()
                    .slice([0..b, step - 1..step])
                    .reshape([b, self.action_dim])
            };
            let e = e.clone();
            let first = batch.is_first.clone().slice([0..b, step..step + 1]);
            let starts = starts_at(step).then_some((&first, &initial));
            let (post, prior) = self
                .rssm
                .obs_step_with(&state, previous_action, e, starts, noise.step(step));
            state = post.clone();
            posts.push(post);
            priors.push(prior);
        }
        (posts, priors)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::optim::clip_global_norm;
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::{Distribution, TensorData};
    use rand::SeedableRng;

    pub(super) fn tiny() -> ModelConfig {
        ModelConfig::for_tests()
    }

    pub(super) fn batch(b: usize, t: usize, obs_dim: usize, action_dim: usize, device: &Device) -> SequenceBatch {
        let mut first = vec![0.0f32; b * t];
        for row in 0..b {
            first[row * t] = 1.0;
        }
        SequenceBatch {
            obs: Tensor::random([b, t, obs_dim], Distribution::Normal(0.0, 1.0), device),
            action: Tensor::random([b, t, action_dim], Distribution::Uniform(-1.0, 1.0), device),
            reward: Tensor::random([b, t], Distribution::Normal(0.0, 1.0), device),
            is_first: Tensor::from_data(TensorData::new(first, [b, t]), device),
            is_terminal: Tensor::zeros([b, t], device),
        }
    }

    #[test]
    fn the_loss_in_parts_of_the_sequences_equals_the_loss_in_one() {
        let device = Device::flex().autodiff();
        let model = WorldModel::new(&tiny(), 5, None, 2, &mut TaskRng::seed_from_u64(4), &device);
        let data = batch(5, 4, 5, 2, &device);
        // One set of draws for both: burn's random stream is shared by the
        // tests running beside this one.
        let noise = ObserveNoise::draw(&model, &data);
        let run = |parts: usize| model.loss_and_gradients_with(&data, parts, &noise);
        let ((one, one_grads, one_posts), (three, three_grads, three_posts)) = (run(1), run(3));
        let scalar = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 * a.abs().max(b.abs()).max(1.0);
        for (what, a, b) in [
            ("total", &one.total, &three.total),
            ("decoder", &one.decoder, &three.decoder),
            ("reward", &one.reward, &three.reward),
            ("dynamics", &one.dynamics, &three.dynamics),
            ("kl", &one.kl, &three.kl),
            ("posterior entropy", &one.posterior_entropy, &three.posterior_entropy),
        ] {
            assert!(close(scalar(a), scalar(b)), "{what}: {} vs {}", scalar(a), scalar(b));
        }
        let (a, b) = (
            crate::model::optim::global_norm(&model, &one_grads),
            crate::model::optim::global_norm(&model, &three_grads),
        );
        assert!(a > 0.0 && close(a, b), "gradient norm {a} vs {b}");
        // The same posteriors, in the batch's order.
        assert_eq!(one_posts.len(), 4);
        for (p, q) in one_posts.iter().zip(&three_posts) {
            assert_eq!(p.stoch.clone().into_data(), q.stoch.clone().into_data());
            let (p, q) = (p.deter.clone(), q.deter.clone());
            let worst = (p - q).abs().max().into_scalar::<f32>();
            assert!(worst < 1e-5, "{worst}");
        }
    }

    #[test]
    fn observe_gives_one_state_per_step() {
        let device = Device::flex();
        let model = WorldModel::new(&tiny(), 5, None, 2, &mut TaskRng::seed_from_u64(0), &device);
        let (posts, priors) = model.observe(&batch(3, 4, 5, 2, &device), None);
        assert_eq!((posts.len(), priors.len()), (4, 4));
        assert_eq!(posts[0].features().dims(), [3, 32 + 16]);
        assert_eq!(priors[3].dims(), [3, 4, 4]);
        // Each latent's sample is one-hot.
        let z: Vec<f32> = posts[2].stoch.clone().into_data().try_to_vec::<f32>().unwrap();
        for latent in z.chunks(4) {
            assert_eq!(latent.iter().sum::<f32>(), 1.0);
        }
    }

    #[test]
    fn is_first_restarts_from_the_initial_state() {
        let device = Device::flex();
        let model = WorldModel::new(&tiny(), 5, None, 2, &mut TaskRng::seed_from_u64(0), &device);
        let mut a = batch(2, 3, 5, 2, &device);
        let b = batch(2, 3, 5, 2, &device);
        // Same observations from step 1 on, with an episode start there: the
        // deterministic state at step 1 must not depend on step 0.
        let mut first = vec![1.0f32, 1.0, 0.0, 1.0, 1.0, 0.0];
        a.obs = Tensor::cat(vec![a.obs.slice([0..2, 0..1]), b.obs.clone().slice([0..2, 1..3])], 1);
        a.is_first = Tensor::from_data(TensorData::new(first.clone(), [2, 3]), &device);
        first[1] = 1.0;
        let b = SequenceBatch {
            is_first: Tensor::from_data(TensorData::new(first, [2, 3]), &device),
            ..b
        };
        let (posts_a, _) = model.observe(&a, None);
        let (posts_b, _) = model.observe(&b, None);
        assert_eq!(
            posts_a[1].deter.clone().into_data(),
            posts_b[1].deter.clone().into_data()
        );
    }

    #[test]
    fn training_on_one_batch_lowers_the_loss() {
        let device = Device::flex().autodiff();
        let mut model = WorldModel::new(&tiny(), 5, None, 2, &mut TaskRng::seed_from_u64(0), &device);
        let data = batch(4, 6, 5, 2, &device);
        let mut optimizer = AdamConfig::new().with_epsilon(1e-8).init();
        let loss_of = |model: &WorldModel| model.loss(&data).0;
        let before: f32 = loss_of(&model).decoder.into_scalar::<f32>();
        for _ in 0..30 {
            let loss = loss_of(&model);
            assert!(loss.total.clone().into_scalar::<f32>().is_finite());
            let grads = GradientsParams::from_grads(loss.total.backward(), &model);
            let (grads, norm) = clip_global_norm(&model, grads, 1000.0);
            assert!(norm.is_finite() && norm > 0.0);
            model = optimizer.step(1e-3, model, grads);
        }
        let after: f32 = loss_of(&model).decoder.into_scalar::<f32>();
        assert!(after < 0.8 * before, "decoder loss {before} -> {after}");
    }
}
