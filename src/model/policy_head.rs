//! The actor's Gaussian head as one backend operation: from the head's
//! output `[u | v]` [N, 2A] and standard normal draws `eps` [N, A], the
//! reparameterised action `tanh(u) + sigma eps` and the distribution's
//! entropy `sum_j (ln sigma_j + ln(2 pi e) / 2)`, side by side in one
//! tensor [N, A + 1], where `sigma = 0.9 sigmoid(v + 2) + 0.1`
//! (`agent::nets::Actor`'s distribution).
//!
//! Composed of tensor operations, an imagined decision was thirteen
//! autodiff nodes after the head's last layer (two slices, tanh, sigmoid
//! and its shift and scale, the sample's product and sum, the entropy's
//! log, shift, sum and reshape), on [N, A] tensors of a few numbers per
//! row; with the two slices that take the action and the entropy apart it
//! is three. On flex the forward pass runs the activations' kernels and
//! the rest on the host, in the composed form's order, so the numbers are
//! the same; the backward pass is hand-written from the saved tanh and
//! sigmoid. Other backends compose burn's operations.
//!
//! The backward pass, for the gradients `g` of the action and `h` of the
//! entropy (one per row): `du = g (1 - tanh(u)^2)` and
//! `dv = 0.9 s (1 - s) (g eps + h / sigma)` with `s = sigmoid(v + 2)`.
//! No gradient goes to the draws.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{Slice, Tensor};
use burn_flex::FlexTensor;
use delaylab_kernels as kernels;

use super::flex::{Output, all_f32, contiguous, f32_tensor};

/// The shift of the standard deviation's logit.
const SHIFT: f64 = 2.0;
/// sigma = SCALE s + FLOOR.
const SCALE: f64 = 0.9;
const FLOOR: f64 = 0.1;

/// sigma from s = sigmoid(v + 2) on the host, as the composed form's
/// `mul_scalar` and `add_scalar` compute it (flex's forward and backward).
fn sigma_of(s: f32) -> f32 {
    s * SCALE as f32 + FLOOR as f32
}

/// `ln(2 pi e) / 2`: a unit normal's entropy.
pub fn half_log_two_pi_e() -> f64 {
    0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E).ln()
}

/// The action [N, A] (columns 0..A) and the entropy [N, 1] (column A) of
/// the Gaussian head with output `raw` [N, 2A], for standard normal draws
/// `noise` [N, A] (constants: no gradient flows to them). Gradients flow to
/// `raw` from both.
pub fn sample_with_entropy(raw: Tensor<2>, noise: Tensor<2>) -> Tensor<2> {
    let [n, width] = raw.dims();
    assert_eq!(
        noise.dims(),
        [n, width / 2],
        "sample_with_entropy: draws [N, A] for a head output [N, 2A] of [{n}, {width}]"
    );
    assert!(
        width > 0 && width.is_multiple_of(2),
        "sample_with_entropy: a head output of 2A columns, not {width}"
    );
    Tensor::from_dispatch(<Dispatch as PolicyHeadOps>::sample_with_entropy(
        raw.into_dispatch(),
        noise.detach().into_dispatch(),
    ))
}

/// The operations behind [`sample_with_entropy`]; the default bodies
/// compose burn's operations, flex computes on the host with the
/// activations' kernels, autodiff records one node.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait PolicyHeadOps: Backend {
    fn sample_with_entropy(raw: FloatTensor<Self>, noise: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::sample_keeping(raw, noise).0
    }

    /// The output [N, A + 1], and what the backward pass reads:
    /// `tanh(u)` and `s = sigmoid(v + 2)`, each [N, A].
    fn sample_keeping(
        raw: FloatTensor<Self>,
        noise: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        composed::sample_keeping::<Self>(raw, noise)
    }

    /// The head output's gradient [N, 2A] for the output's `grad` [N, A + 1].
    fn sample_backward(
        mean: FloatTensor<Self>,
        s: FloatTensor<Self>,
        noise: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        composed::sample_backward::<Self>(mean, s, noise, grad)
    }
}

/// The operations as tensor operations (every backend but flex, and flex
/// for dtypes other than f32).
mod composed {
    use super::*;

    fn columns<B: Backend>(x: FloatTensor<B>, columns: std::ops::Range<usize>) -> FloatTensor<B> {
        let n = x.shape()[0];
        B::float_slice(x, &[Slice::from(0..n), Slice::from(columns)])
    }

    fn sigma<B: Backend>(s: FloatTensor<B>) -> FloatTensor<B> {
        B::float_add_scalar(B::float_mul_scalar(s, SCALE.into()), FLOOR.into())
    }

    pub fn sample_keeping<B: Backend>(
        raw: FloatTensor<B>,
        noise: FloatTensor<B>,
    ) -> (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>) {
        let a = raw.shape()[1] / 2;
        let mean = B::float_tanh(columns::<B>(raw.clone(), 0..a));
        let s = B::sigmoid(B::float_add_scalar(columns::<B>(raw, a..2 * a), SHIFT.into()));
        let sigma = sigma::<B>(s.clone());
        let action = B::float_add(mean.clone(), B::float_mul(sigma.clone(), noise));
        let entropy = B::float_sum_dim(B::float_add_scalar(B::float_log(sigma), half_log_two_pi_e().into()), 1);
        (B::float_cat(vec![action, entropy], 1), mean, s)
    }

    pub fn sample_backward<B: Backend>(
        mean: FloatTensor<B>,
        s: FloatTensor<B>,
        noise: FloatTensor<B>,
        grad: FloatTensor<B>,
    ) -> FloatTensor<B> {
        let shape = mean.shape();
        let a = shape[1];
        let g = columns::<B>(grad.clone(), 0..a);
        let h = B::float_expand(columns::<B>(grad, a..a + 1), shape);
        let one_minus = |x: FloatTensor<B>| B::float_add_scalar(B::float_neg(x), 1.0.into());
        let d_u = B::float_mul(g.clone(), one_minus(B::float_mul(mean.clone(), mean)));
        let d_sigma = B::float_add(B::float_mul(g, noise), B::float_div(h, sigma::<B>(s.clone())));
        let d_s = B::float_mul_scalar(d_sigma, SCALE.into());
        let d_v = B::float_mul(B::float_mul(s.clone(), one_minus(s)), d_s);
        B::float_cat(vec![d_u, d_v], 1)
    }
}

#[cfg(feature = "ndarray")]
impl PolicyHeadOps for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl PolicyHeadOps for burn::backend::Cube {}

impl PolicyHeadOps for Flex {
    fn sample_keeping(raw: FlexTensor, noise: FlexTensor) -> (FlexTensor, FlexTensor, FlexTensor) {
        if !all_f32(&[&raw, &noise]) {
            return composed::sample_keeping::<Flex>(raw, noise);
        }
        let [raw, noise] = [raw, noise].map(contiguous);
        let (n, a) = (raw.shape()[0], raw.shape()[1] / 2);
        let (raw, eps) = (raw.storage::<f32>(), noise.storage::<f32>());
        // The head's two halves, the second shifted, for the kernels.
        let mut u = Vec::with_capacity(n * a);
        let mut v = Vec::with_capacity(n * a);
        for row in raw.chunks_exact(2 * a) {
            u.extend_from_slice(&row[..a]);
            v.extend(row[a..].iter().map(|x| x + SHIFT as f32));
        }
        let (mut mean, mut s) = (Output::new(n * a), Output::new(n * a));
        kernels::tanh(&u, mean.slots());
        kernels::sigmoid(&v, s.slots());
        // SAFETY: each kernel wrote every number of its output (or panicked).
        let (mean, s) = unsafe { (mean.written(), s.written()) };
        let entropy_shift = half_log_two_pi_e() as f32;
        let mut out = Vec::with_capacity(n * (a + 1));
        for ((mean, s), eps) in mean.chunks_exact(a).zip(s.chunks_exact(a)).zip(eps.chunks_exact(a)) {
            let mut entropy = 0.0f32;
            for ((&mean, &s), &eps) in mean.iter().zip(s).zip(eps) {
                let sigma = sigma_of(s);
                out.push(mean + sigma * eps);
                entropy += sigma.ln() + entropy_shift;
            }
            out.push(entropy);
        }
        (
            f32_tensor(out, [n, a + 1]),
            f32_tensor(mean, [n, a]),
            f32_tensor(s, [n, a]),
        )
    }

    fn sample_backward(mean: FlexTensor, s: FlexTensor, noise: FlexTensor, grad: FlexTensor) -> FlexTensor {
        if !all_f32(&[&mean, &s, &noise, &grad]) {
            return composed::sample_backward::<Flex>(mean, s, noise, grad);
        }
        let tensors = [mean, s, noise, grad].map(contiguous);
        let (n, a) = (tensors[0].shape()[0], tensors[0].shape()[1]);
        let [mean, s, eps, grad] = [0, 1, 2, 3].map(|i| tensors[i].storage::<f32>());
        let mut out = vec![0.0f32; n * 2 * a];
        for i in 0..n {
            let h = grad[i * (a + 1) + a];
            for j in 0..a {
                let (k, g) = (i * a + j, grad[i * (a + 1) + j]);
                out[i * 2 * a + j] = g * (1.0 - mean[k] * mean[k]);
                let sigma = sigma_of(s[k]);
                let d_s = (g * eps[k] + h / sigma) * SCALE as f32;
                out[i * 2 * a + a + j] = (s[k] * (1.0 - s[k])) * d_s;
            }
        }
        f32_tensor(out, [n, 2 * a])
    }
}

/// The backward step: the head output's gradient from the saved tanh,
/// sigmoid and draws.
#[derive(Debug)]
struct SampleBackward;

impl<B: Backend + PolicyHeadOps> Backward<B, 1> for SampleBackward {
    /// tanh(u), sigmoid(v + 2), the draws.
    type State = [FloatTensor<B>; 3];

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [mean, s, noise] = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| {
            B::sample_backward(mean, s, noise, grad)
        });
    }
}

impl<B: Backend + PolicyHeadOps, C: CheckpointStrategy> PolicyHeadOps for Autodiff<B, C> {
    fn sample_with_entropy(raw: FloatTensor<Self>, noise: FloatTensor<Self>) -> FloatTensor<Self> {
        let (raw, node) = raw.into_parts();
        let noise = noise.into_primitive();
        match SampleBackward.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (out, mean, s) = B::sample_keeping(raw, noise.clone());
                prep.finish([mean, s, noise], out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::sample_with_entropy(raw, noise)),
        }
    }
}

#[cfg(test)]
mod tests;
