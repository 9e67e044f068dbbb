//! The distributions and transforms of DreamerV3 (2023): symlog, two-hot
//! targets over symlog-spaced bins, categorical latents with 1% unimix and
//! straight-through samples, balanced KL, and the return helpers (lambda
//! returns, percentile normalisation).

use crate::model::activation::{log_softmax, softmax_expectation};
use burn::tensor::{Device, Distribution, Int, Tensor, TensorData};

/// sign(x) ln(1 + |x|): squashes large magnitudes, near identity at 0.
pub fn symlog<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    x.clone().sign() * x.abs().log1p()
}

/// The inverse of [`symlog`]: sign(x) (exp(|x|) - 1).
pub fn symexp<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    x.clone().sign() * x.abs().exp().sub_scalar(1.0)
}

/// Scalar versions, for CPU-side bookkeeping and tests.
pub fn symlog_f32(x: f32) -> f32 {
    x.signum() * x.abs().ln_1p()
}

pub fn symexp_f32(x: f32) -> f32 {
    x.signum() * x.abs().exp_m1()
}

/// The reward and critic heads' output: `bins` values evenly spaced in
/// symlog space (DreamerV3: 255 in [-20, 20]); the prediction is the
/// expected bin under softmax(logits), mapped back with symexp; the
/// target of a value x is the two-hot vector of symlog(x).
#[derive(Clone, Debug)]
pub struct TwoHot {
    bins: Vec<f32>,
}

impl TwoHot {
    pub fn new(count: usize, low: f32, high: f32) -> Self {
        assert!(
            count >= 2 && low < high,
            "two-hot needs at least two bins in a non-empty range"
        );
        let step = (high - low) / (count - 1) as f32;
        Self {
            bins: (0..count).map(|i| low + step * i as f32).collect(),
        }
    }

    /// DreamerV3's 255 bins over [-20, 20].
    pub fn dreamer() -> Self {
        Self::new(255, -20.0, 20.0)
    }

    pub fn len(&self) -> usize {
        self.bins.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bins.is_empty()
    }

    pub fn bins(&self) -> &[f32] {
        &self.bins
    }

    fn bins_tensor(&self, device: &Device) -> Tensor<1> {
        Tensor::from_data(TensorData::new(self.bins.clone(), [self.bins.len()]), device)
    }

    /// The two bins around each value of `xs` (in symlog space) and their
    /// weights, as the reference's two-hot encoding places them: `below`
    /// is the last bin at or under x and `above` the first bin over it
    /// (both clamped to the bins), the weight splits between them in
    /// proportion to closeness, and where the two coincide (x on or beyond
    /// an outer bin) each gets 1/2, so that the bin gets it all. A NaN
    /// gives NaN weights. Returns, row by row, `[below, above]` and their
    /// weights.
    fn neighbours(&self, xs: &[f32]) -> (Vec<i64>, Vec<f32>) {
        let k = self.bins.len();
        let mut index = Vec::with_capacity(2 * xs.len());
        let mut weight = Vec::with_capacity(2 * xs.len());
        for &x in xs {
            // Bins at or under x; NaN compares false, as in the reference.
            let at_or_under = self.bins.partition_point(|&b| b <= x);
            let over = if x.is_nan() { 0 } else { k - at_or_under };
            let below = at_or_under.saturating_sub(1).min(k - 1);
            let above = (k - over).min(k - 1);
            let (to_below, to_above) = if below == above {
                (1.0, 1.0)
            } else {
                ((self.bins[below] - x).abs(), (self.bins[above] - x).abs())
            };
            let total = to_below + to_above;
            index.extend([below as i64, above as i64]);
            weight.extend([to_above / total, to_below / total]);
        }
        (index, weight)
    }

    /// [`Self::neighbours`] of a tensor's values, which are read back to
    /// the host (a synchronisation on a GPU backend): the indices [N, 2]
    /// and the weights [N, 2] on `x`'s device.
    fn neighbours_of(&self, x: Tensor<1>) -> (Tensor<2, Int>, Tensor<2>) {
        let device = x.device();
        let n = x.dims()[0];
        let xs = host_values(x.detach());
        let (index, weight) = self.neighbours(&xs);
        (
            Tensor::from_data(TensorData::new(index, [n, 2]), &device),
            Tensor::from_data(TensorData::new(weight, [n, 2]), &device),
        )
    }

    /// Two-hot targets [N, bins] of values `x` [N] that are already in
    /// symlog space: the weight splits between the two bins around x in
    /// proportion to closeness; beyond the outer bins it all goes to the
    /// outer bin.
    pub fn encode(&self, x: Tensor<1>) -> Tensor<2> {
        let k = self.bins.len();
        let n = x.dims()[0];
        let device = x.device();
        let xs = host_values(x);
        let (index, weight) = self.neighbours(&xs);
        let mut dense = vec![0.0f32; n * k];
        for (row, (i, w)) in index.chunks(2).zip(weight.chunks(2)).enumerate() {
            dense[row * k + i[0] as usize] += w[0];
            dense[row * k + i[1] as usize] += w[1];
        }
        Tensor::from_data(TensorData::new(dense, [n, k]), &device)
    }

    /// The prediction of logits [N, bins]: symexp of the expected bin.
    pub fn mean(&self, logits: Tensor<2>) -> Tensor<1> {
        let n = logits.dims()[0];
        let bins = self.bins_tensor(&logits.device());
        symexp(softmax_expectation(logits, bins).reshape([n]))
    }

    /// log p(x) of values `x` [N] (in the original space) under logits
    /// [N, bins]: the two-hot cross-entropy, `sum_b target_b log_softmax_b`.
    /// The target has two non-zero bins, so this gathers the two
    /// log-probabilities and weighs them, instead of building the
    /// [N, bins] target (the same numbers: the other terms are zeros).
    /// The targets are constants: no gradient flows to `x`.
    pub fn log_prob(&self, logits: Tensor<2>, x: Tensor<1>) -> Tensor<1> {
        self.summed_log_probs(logits, vec![x])
    }

    /// `log p(a) + log p(b)` under the same logits (the critic's two
    /// targets), with one log-softmax.
    pub fn log_prob_of_both(&self, logits: Tensor<2>, a: Tensor<1>, b: Tensor<1>) -> Tensor<1> {
        self.summed_log_probs(logits, vec![a, b])
    }

    /// The sum over `targets` of each one's log p under `logits`: every
    /// target's two bins gathered from one log-softmax.
    fn summed_log_probs(&self, logits: Tensor<2>, targets: Vec<Tensor<1>>) -> Tensor<1> {
        let n = logits.dims()[0];
        let (index, weight): (Vec<_>, Vec<_>) = targets.into_iter().map(|x| self.neighbours_of(symlog(x))).unzip();
        (log_softmax(logits).gather(1, Tensor::cat(index, 1)) * Tensor::cat(weight, 1))
            .sum_dim(1)
            .reshape([n])
    }
}

/// A tensor's values on the host, as f32.
fn host_values(x: Tensor<1>) -> Vec<f32> {
    x.into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .expect("data converted to f32 reads as f32")
}

/// Mixes softmax probabilities with a uniform distribution:
/// (1 - mix) softmax(logits) + mix / classes, over the last dimension.
pub fn unimix_probs<const D: usize>(logits: Tensor<D>, mix: f64) -> Tensor<D> {
    // One operation with its own backward pass (`activation`).
    super::activation::unimix_softmax(logits, mix)
}

/// A one-hot sample of each categorical (probabilities over the last
/// dimension of [N, classes]) with straight-through gradients: the value is
/// the one-hot sample, the gradient that of the probabilities.
pub fn straight_through_sample(probs: Tensor<2>) -> Tensor<2> {
    let n = probs.dims()[0];
    let uniform = Tensor::random([n, 1], Distribution::Uniform(0.0, 1.0), &probs.device());
    straight_through_sample_with(probs, uniform)
}

/// [`straight_through_sample`] with given uniform draws u [N, 1] in
/// [0, 1): the class drawn is the first whose cumulative probability
/// exceeds u (the inverse of the distribution function).
pub fn straight_through_sample_with(probs: Tensor<2>, uniform: Tensor<2>) -> Tensor<2> {
    // One operation (`latent_ops`): the value is exactly one-hot, the
    // gradient that of the probabilities.
    super::latent_ops::straight_through_sample(probs, uniform)
}

/// DreamerV3's KL loss terms for posterior and prior probabilities
/// [N, latents, classes]: the dynamics loss KL[sg(post) || prior] and the
/// representation loss KL[post || sg(prior)], each summed over latents and
/// clipped below at `free_bits` (free bits). Returns (dynamics,
/// representation, raw KL) per row [N].
pub fn balanced_kl(post: Tensor<3>, prior: Tensor<3>, free_bits: f64) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
    let terms = latent_terms(post, prior, free_bits);
    (terms.dynamics, terms.representation, terms.kl)
}

/// What the world model's loss reads off the posterior's and the prior's
/// probabilities, per row [N]: [`balanced_kl`]'s three terms and the two
/// distributions' entropies (summed over latents; detached, for the
/// metrics).
pub struct LatentTerms {
    pub dynamics: Tensor<1>,
    pub representation: Tensor<1>,
    pub kl: Tensor<1>,
    pub posterior_entropy: Tensor<1>,
    pub prior_entropy: Tensor<1>,
}

/// [`LatentTerms`] of probabilities [N, latents, classes], from one
/// logarithm of each side. The three KLs have the same value (they differ
/// in where the gradient stops), so the raw one is the dynamics term's
/// value before its clip, and each term's gradient is the one its own
/// logarithms would give: log(post) is differentiated by the
/// representation term alone, log(prior) by the dynamics term alone.
pub fn latent_terms(post: Tensor<3>, prior: Tensor<3>, free_bits: f64) -> LatentTerms {
    let n = post.dims()[0];
    let per_row = |t: Tensor<3>| t.sum_dim(1).reshape([n]);
    // The probabilities come from unimix, so neither side is ever 0.
    let (log_post, log_prior) = (post.clone().log(), prior.clone().log());
    let kl_of = |p: Tensor<3>, log_p: Tensor<3>, log_q: Tensor<3>| per_row((p * (log_p - log_q)).sum_dim(2));
    let dynamics = kl_of(post.clone().detach(), log_post.clone().detach(), log_prior.clone());
    let representation = kl_of(post.clone(), log_post.clone(), log_prior.clone().detach());
    let entropy = |p: Tensor<3>, log_p: Tensor<3>| per_row((p.detach() * log_p.detach()).sum_dim(2)).neg();
    LatentTerms {
        kl: dynamics.clone().detach(),
        dynamics: dynamics.clamp_min(free_bits),
        representation: representation.clamp_min(free_bits),
        posterior_entropy: entropy(post, log_post),
        prior_entropy: entropy(prior, log_prior),
    }
}

pub use super::returns::lambda_returns;

/// The `q`-th percentile (0..=100) with linear interpolation between order
/// statistics, as numpy's default.
pub fn percentile(values: &[f32], q: f64) -> f32 {
    assert!(!values.is_empty(), "percentile of nothing");
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let position = q.clamp(0.0, 100.0) / 100.0 * (sorted.len() - 1) as f64;
    let (low, high) = (position.floor() as usize, position.ceil() as usize);
    let fraction = (position - low as f64) as f32;
    sorted[low] + (sorted[high] - sorted[low]) * fraction
}

/// The return scale of the actor loss: an exponential moving average of
/// the 95th minus the 5th percentile of lambda returns (DreamerV3 2023:
/// decay 0.99, started at zero); advantages are divided by max(1, scale).
/// The decay is kept in double precision and 1 - decay taken there, as the
/// reference does (its decay is a Python float): in f32, 1 - 0.99 is off by
/// 1e-6 relative, which the golden test of the normaliser sees.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReturnScale {
    pub low: f32,
    pub high: f32,
    pub decay: f64,
}

impl Default for ReturnScale {
    fn default() -> Self {
        Self {
            low: 0.0,
            high: 0.0,
            decay: 0.99,
        }
    }
}

impl ReturnScale {
    /// Folds in a batch of returns; returns the divisor max(1, high - low).
    pub fn update(&mut self, returns: &[f32]) -> f32 {
        let (p5, p95) = (percentile(returns, 5.0), percentile(returns, 95.0));
        let (keep, take) = (self.decay as f32, (1.0 - self.decay) as f32);
        self.low = keep * self.low + take * p5;
        self.high = keep * self.high + take * p95;
        self.divisor()
    }

    pub fn divisor(&self) -> f32 {
        (self.high - self.low).max(1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::activation::softmax;

    fn device() -> Device {
        Device::flex()
    }

    fn tensor1(values: &[f32]) -> Tensor<1> {
        Tensor::from_data(TensorData::new(values.to_vec(), [values.len()]), &device())
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn assert_close(got: &[f32], want: &[f32], tol: f32) {
        assert_eq!(got.len(), want.len(), "{got:?} vs {want:?}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= tol, "{got:?} vs {want:?}");
        }
    }

    #[test]
    fn symlog_and_symexp_by_hand() {
        let e1 = std::f32::consts::E - 1.0;
        let x = tensor1(&[0.0, e1, -e1, 99.0]);
        assert_close(&values(symlog(x.clone())), &[0.0, 1.0, -1.0, 100f32.ln()], 1e-6);
        assert_close(&values(symexp(symlog(x))), &[0.0, e1, -e1, 99.0], 1e-4);
        assert!((symlog_f32(-e1) + 1.0).abs() < 1e-6);
        assert!((symexp_f32(symlog_f32(1234.5)) - 1234.5).abs() < 1e-2);
    }

    #[test]
    fn two_hot_splits_between_neighbouring_bins() {
        let two_hot = TwoHot::new(4, -1.0, 2.0); // bins -1, 0, 1, 2
        assert_eq!(two_hot.bins(), &[-1.0, 0.0, 1.0, 2.0]);
        let encoded = values(two_hot.encode(tensor1(&[0.25, 1.0, -0.5, 2.0])));
        #[rustfmt::skip]
        let want = [
            0.0, 0.75, 0.25, 0.0,  // 0.25: a quarter of the way from 0 to 1
            0.0, 0.0, 1.0, 0.0,    // exactly on a bin
            0.5, 0.5, 0.0, 0.0,    // half way
            0.0, 0.0, 0.0, 1.0,    // the last bin
        ];
        assert_close(&encoded, &want, 1e-6);
    }

    #[test]
    fn two_hot_puts_values_beyond_the_bins_on_the_outer_bin() {
        let two_hot = TwoHot::new(4, -1.0, 2.0);
        let encoded = values(two_hot.encode(tensor1(&[7.0, -3.0])));
        assert_close(&encoded, &[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0], 1e-6);
    }

    #[test]
    fn two_hot_mean_and_log_prob() {
        let two_hot = TwoHot::new(4, -1.0, 2.0);
        // Nearly all mass on bin 1 (symlog value 1): the mean is symexp(1) = e - 1.
        let logits = Tensor::<2>::from_data(TensorData::new(vec![-50.0f32, -50.0, 50.0, -50.0], [1, 4]), &device());
        assert_close(&values(two_hot.mean(logits)), &[std::f32::consts::E - 1.0], 1e-4);
        // Uniform logits: log p of any in-range target is ln(1/4).
        let uniform = Tensor::<2>::zeros([2, 4], &device());
        let x = tensor1(&[0.5, 3.0]);
        assert_close(
            &values(two_hot.log_prob(uniform, x)),
            &[0.25f32.ln(), 0.25f32.ln()],
            1e-6,
        );
        // The dreamer bins are symmetric and include 0.
        let dreamer = TwoHot::dreamer();
        assert_eq!(dreamer.len(), 255);
        assert_eq!(dreamer.bins()[127], 0.0);
    }

    /// The gathered cross-entropy is the dense one, `sum(target *
    /// log_softmax)`, in value and in its gradient of the logits, for
    /// values inside, on, at the edge of and beyond the bins; and the
    /// critic's pair is the sum of the two.
    #[test]
    fn two_hot_log_prob_is_the_dense_cross_entropy() {
        let two_hot = TwoHot::new(9, -2.0, 2.0); // bins every 0.5
        let device = Device::flex().autodiff();
        let tensor1 = |v: &[f32]| Tensor::<1>::from_data(TensorData::new(v.to_vec(), [v.len()]), &device);
        // symexp of: a bin, between bins, the edges, beyond, zero.
        let raw: Vec<f32> = [0.5f32, 0.3, -1.2, 2.0, -2.0, 3.5, -7.0, 0.0]
            .iter()
            .map(|&v| symexp_f32(v))
            .collect();
        let n = raw.len();
        let logits = Tensor::<2>::random([n, 9], Distribution::Normal(0.0, 2.0), &device).require_grad();
        let weights = Tensor::<1>::random([n], Distribution::Uniform(0.5, 1.5), &device);

        let gathered = two_hot.log_prob(logits.clone(), tensor1(&raw));
        let target = two_hot.encode(symlog(tensor1(&raw)));
        let dense = (target * log_softmax(logits.clone())).sum_dim(1).reshape([n]);
        assert_close(&values(gathered.clone()), &values(dense.clone()), 1e-6);
        let grad = logits.grad(&(gathered * weights.clone()).sum().backward()).unwrap();
        let grad_dense = logits.grad(&(dense * weights).sum().backward()).unwrap();
        assert_close(&values(grad), &values(grad_dense), 1e-6);

        let other: Vec<f32> = raw.iter().rev().copied().collect();
        let both = two_hot.log_prob_of_both(logits.clone(), tensor1(&raw), tensor1(&other));
        let apart = two_hot.log_prob(logits.clone(), tensor1(&raw)) + two_hot.log_prob(logits, tensor1(&other));
        assert_close(&values(both), &values(apart), 1e-5);
    }

    #[test]
    fn two_hot_of_nan_is_nan() {
        let two_hot = TwoHot::new(4, -1.0, 2.0);
        let lp = values(two_hot.log_prob(Tensor::<2>::zeros([1, 4], &device()), tensor1(&[f32::NAN])));
        assert!(lp[0].is_nan(), "{lp:?}");
    }

    #[test]
    fn unimix_keeps_every_class_possible() {
        let logits = Tensor::<2>::from_data(
            TensorData::new(vec![100.0f32, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0], [2, 4]),
            &device(),
        );
        let probs = values(unimix_probs(logits, 0.01));
        assert_close(
            &probs,
            &[0.99 + 0.0025, 0.0025, 0.0025, 0.0025, 0.25, 0.25, 0.25, 0.25],
            1e-6,
        );
    }

    #[test]
    fn a_uniform_draw_picks_the_first_class_whose_cumulative_probability_exceeds_it() {
        let draws = [0.0f32, 0.19, 0.2, 0.69, 0.7, 0.999_999];
        let n = draws.len();
        let probs = Tensor::<2>::from_data(TensorData::new([0.2f32, 0.5, 0.3].repeat(n), [n, 3]), &device());
        let uniform = Tensor::<2>::from_data(TensorData::new(draws.to_vec(), [n, 1]), &device());
        let one_hot = values(straight_through_sample_with(probs, uniform));
        let classes: Vec<usize> = one_hot
            .chunks(3)
            .map(|row| row.iter().position(|&v| v == 1.0).expect("one-hot"))
            .collect();
        assert_eq!(classes, [0, 0, 1, 1, 2, 2]);
        // Probabilities that sum to a little below 1 still give a class.
        let short = Tensor::<2>::from_data(TensorData::new(vec![0.5f32, 0.4999], [1, 2]), &device());
        let last = Tensor::<2>::from_data(TensorData::new(vec![0.99995f32], [1, 1]), &device());
        assert_eq!(values(straight_through_sample_with(short, last)), [0.0, 1.0]);
    }

    #[test]
    fn the_straight_through_gradient_is_that_of_the_probabilities() {
        let device = Device::flex().autodiff();
        let logits = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, -0.2, 1.0], [1, 3]), &device).require_grad();
        let weights = Tensor::<2>::from_data(TensorData::new(vec![1.0f32, 2.0, 3.0], [1, 3]), &device);
        let sample = straight_through_sample(softmax(logits.clone()));
        // The value is one-hot.
        let sample_values = values(sample.clone().detach());
        assert_eq!(sample_values.iter().filter(|v| **v == 1.0).count(), 1);
        assert_eq!(sample_values.iter().sum::<f32>(), 1.0);
        let grads = (sample * weights.clone()).sum().backward();
        let through_sample = values(logits.grad(&grads).unwrap());
        let logits2 = logits.clone().detach().require_grad();
        let grads2 = (softmax(logits2.clone()) * weights).sum().backward();
        let through_probs = values(logits2.grad(&grads2).unwrap());
        assert_close(&through_sample, &through_probs, 1e-6);
    }

    #[test]
    fn balanced_kl_applies_free_bits_to_the_sum_over_latents() {
        // Two latents of two classes; post = prior: KL 0, clipped up to the free bits.
        let same = Tensor::<3>::from_data(TensorData::new(vec![0.5f32, 0.5, 0.9, 0.1], [1, 2, 2]), &device());
        let (dynamics, representation, raw) = balanced_kl(same.clone(), same, 1.0);
        assert_close(&values(dynamics), &[1.0], 1e-6);
        assert_close(&values(representation), &[1.0], 1e-6);
        assert_close(&values(raw), &[0.0], 1e-6);
        // KL([0.9, 0.1] || [0.5, 0.5]) = 0.9 ln 1.8 + 0.1 ln 0.2, once per latent.
        let post = Tensor::<3>::from_data(TensorData::new(vec![0.9f32, 0.1, 0.9, 0.1], [1, 2, 2]), &device());
        let prior = Tensor::<3>::from_data(TensorData::new(vec![0.5f32, 0.5, 0.5, 0.5], [1, 2, 2]), &device());
        let kl = 2.0 * (0.9 * 1.8f32.ln() + 0.1 * 0.2f32.ln());
        let (dynamics, _, raw) = balanced_kl(post, prior, 0.1);
        assert_close(&values(raw), &[kl], 1e-6);
        assert_close(&values(dynamics), &[kl], 1e-6);
    }

    #[test]
    fn each_kl_term_differentiates_its_own_side_and_the_entropies_are_by_hand() {
        // One latent of two classes; post [0.8, 0.2], prior [0.4, 0.6].
        let (p, q) = ([0.8f32, 0.2], [0.4f32, 0.6]);
        let leaf = |v: [f32; 2]| {
            Tensor::<3>::from_data(TensorData::new(v.to_vec(), [1, 1, 2]), &device().autodiff()).require_grad()
        };
        let grads_of = |pick: fn(LatentTerms) -> Tensor<1>| {
            let (post, prior) = (leaf(p), leaf(q));
            let grads = pick(latent_terms(post.clone(), prior.clone(), 0.0)).sum().backward();
            let of = |t: &Tensor<3>| t.grad(&grads).map(values);
            (of(&post), of(&prior))
        };
        // Dynamics, KL[sg(post) || prior]: d/d prior_c = -post_c / prior_c; none to the posterior.
        let (to_post, to_prior) = grads_of(|t| t.dynamics);
        assert!(to_post.is_none_or(|g| g.iter().all(|v| *v == 0.0)));
        assert_close(&to_prior.unwrap(), &[-p[0] / q[0], -p[1] / q[1]], 1e-6);
        // Representation, KL[post || sg(prior)]: d/d post_c = ln(post_c / prior_c) + 1; none to the prior.
        let (to_post, to_prior) = grads_of(|t| t.representation);
        assert_close(
            &to_post.unwrap(),
            &[(p[0] / q[0]).ln() + 1.0, (p[1] / q[1]).ln() + 1.0],
            1e-6,
        );
        assert!(to_prior.is_none_or(|g| g.iter().all(|v| *v == 0.0)));
        // The raw KL and the entropies carry no gradient, and have the values by hand.
        let terms = latent_terms(leaf(p), leaf(q), 0.0);
        let kl = p[0] * (p[0] / q[0]).ln() + p[1] * (p[1] / q[1]).ln();
        let entropy = |d: [f32; 2]| -(d[0] * d[0].ln() + d[1] * d[1].ln());
        assert_close(&values(terms.kl.clone()), &[kl], 1e-6);
        assert_close(&values(terms.representation), &[kl], 1e-6);
        assert_close(&values(terms.posterior_entropy.clone()), &[entropy(p)], 1e-6);
        assert_close(&values(terms.prior_entropy.clone()), &[entropy(q)], 1e-6);
        for detached in [terms.kl, terms.posterior_entropy, terms.prior_entropy] {
            assert!(!detached.is_require_grad());
        }
    }

    #[test]
    fn lambda_returns_by_hand() {
        let t = |v: Vec<f32>, rows: usize| Tensor::<2>::from_data(TensorData::new(v, [rows, 1]), &device());
        // r = [1, 2], c = [1, 0], V = [0, 10, 20], gamma = lambda = 0.5:
        // R_1 = 2 + 0.5 * 0 * (...) = 2; R_0 = 1 + 0.5 * 1 * (0.5 * 10 + 0.5 * 2) = 4.
        let returns = lambda_returns(
            t(vec![1.0, 2.0], 2),
            t(vec![1.0, 0.0], 2),
            t(vec![0.0, 10.0, 20.0], 3),
            0.5,
            0.5,
        );
        assert_close(&values(returns), &[4.0, 2.0], 1e-6);
        // lambda = 1, continues 1: the discounted sum bootstrapped with V(s_T).
        let returns = lambda_returns(
            t(vec![1.0, 1.0], 2),
            t(vec![1.0, 1.0], 2),
            t(vec![0.0, 0.0, 8.0], 3),
            0.5,
            1.0,
        );
        assert_close(
            &values(returns),
            &[1.0 + 0.5 * (1.0 + 0.5 * 8.0), 1.0 + 0.5 * 8.0],
            1e-6,
        );
    }

    #[test]
    fn percentiles_interpolate_like_numpy() {
        let v = [4.0, 1.0, 3.0, 2.0];
        assert_eq!(percentile(&v, 50.0), 2.5);
        assert!((percentile(&v, 5.0) - 1.15).abs() < 1e-6);
        assert!((percentile(&v, 95.0) - 3.85).abs() < 1e-6);
        assert_eq!(percentile(&v, 0.0), 1.0);
        assert_eq!(percentile(&v, 100.0), 4.0);
        assert_eq!(percentile(&[7.0], 42.0), 7.0);
    }

    #[test]
    fn the_return_scale_is_an_ema_of_the_percentile_range() {
        let mut scale = ReturnScale::default();
        let returns: Vec<f32> = (0..=100).map(|i| i as f32).collect();
        // p5 = 5, p95 = 95: after one update low = 0.05, high = 0.95; the divisor is at least 1.
        assert_eq!(scale.update(&returns), 1.0);
        assert!((scale.low - 0.05).abs() < 1e-6 && (scale.high - 0.95).abs() < 1e-6);
        for _ in 0..2000 {
            scale.update(&returns);
        }
        assert!((scale.divisor() - 90.0).abs() < 1e-2);
    }
}
