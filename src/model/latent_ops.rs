//! The RSSM's small per-step operations as single backend operations: the
//! straight-through sample of a categorical latent and the scale that clips
//! an imagined action.
//!
//! Composed of tensor operations, a sample was fifteen autodiff nodes
//! (a running sum, a comparison, a count, a clamp, a one-hot, the
//! straight-through arithmetic, reshapes) and the clip five; an update
//! draws a latent twice per replayed step and once per imagined one, so
//! together they were about a third of the tiny update's nodes
//! (docs/performance.md). On flex each is now one kernel and one node;
//! other backends compose burn's operations, with the same values.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{DType, Slice, Tensor};
use burn_flex::FlexTensor;
use delaylab_kernels as kernels;

use super::activation::map_f32;
use super::flex::{Output, contiguous, f32_like};

/// A one-hot sample of each row of `probs` [N, K] for uniform draws
/// `uniform` [N, 1] in [0, 1) (the first class whose cumulative probability
/// exceeds the draw), with straight-through gradients: the value is the
/// one-hot sample, the gradient that of the probabilities.
pub fn straight_through_sample(probs: Tensor<2>, uniform: Tensor<2>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as LatentOps>::straight_through_sample(
        probs.into_dispatch(),
        uniform.into_dispatch(),
    ))
}

/// `a * sg(1 / max(1, |a|))`: the action inside [-1, 1], each component
/// scaled down where it is outside, with the gradient scaled alike (the
/// reference's `action_clip`).
pub fn clip_action(a: Tensor<2>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as LatentOps>::clip_action(a.into_dispatch()))
}

/// The operations behind this module's functions; see the module's text.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait LatentOps: Backend {
    /// The sample's value (no gradient): `one_hot + (p - p)`.
    fn straight_through_sample(probs: FloatTensor<Self>, uniform: FloatTensor<Self>) -> FloatTensor<Self> {
        composed::one_hot_sample::<Self>(probs, uniform)
    }

    fn clip_action(a: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_mul(a.clone(), Self::action_scale(a))
    }

    /// `1 / max(1, |a|)`.
    fn action_scale(a: FloatTensor<Self>) -> FloatTensor<Self> {
        composed::action_scale::<Self>(a)
    }
}

mod composed {
    use super::*;

    pub fn action_scale<B: Backend>(a: FloatTensor<B>) -> FloatTensor<B> {
        B::float_recip(B::float_clamp_min(B::float_abs(a), 1.0.into()))
    }

    /// The one-hot of the first class whose running sum exceeds the draw:
    /// `above` = 1 where the running sum is above it (the last class
    /// forced, for totals that round below the draw), and the one-hot is
    /// `above` minus `above` shifted one class to the right.
    pub fn one_hot_sample<B: Backend>(probs: FloatTensor<B>, uniform: FloatTensor<B>) -> FloatTensor<B> {
        let shape = probs.shape();
        let (n, k) = (shape[0], shape[1]);
        let (device, dtype) = (probs.device(), probs.dtype().into());
        let sums = B::float_cumsum(probs.clone(), 1);
        let draws = B::float_expand(uniform, shape.clone());
        let above = B::float_clamp_min(B::float_sign(B::float_sub(sums, draws)), 0.0.into());
        let last = [Slice::from(0..n), Slice::from(k - 1..k)];
        let above = B::float_slice_assign(above, &last, B::float_ones([n, 1].into(), &device, dtype));
        let before = B::float_slice(above.clone(), &[Slice::from(0..n), Slice::from(0..k - 1)]);
        let shifted = B::float_cat(vec![B::float_zeros([n, 1].into(), &device, dtype), before], 1);
        let one_hot = B::float_sub(above, shifted);
        B::float_add(one_hot, B::float_sub(probs.clone(), probs))
    }
}

#[cfg(feature = "ndarray")]
impl LatentOps for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl LatentOps for burn::backend::Cube {}

impl LatentOps for Flex {
    fn straight_through_sample(probs: FlexTensor, uniform: FlexTensor) -> FlexTensor {
        let shape = probs.shape();
        if probs.dtype() != DType::F32 || uniform.dtype() != DType::F32 || shape.num_dims() != 2 || shape[1] == 0 {
            return composed::one_hot_sample::<Flex>(probs, uniform);
        }
        let [probs, uniform] = [probs, uniform].map(contiguous);
        let mut out = Output::new(probs.layout().num_elements());
        kernels::one_hot_sample_rows(probs.storage(), uniform.storage(), out.slots(), shape[1]);
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_like(unsafe { out.written() }, &probs)
    }

    fn action_scale(a: FlexTensor) -> FlexTensor {
        map_f32(a, kernels::action_scale, composed::action_scale::<Flex>)
    }
}

/// The backward step that multiplies the output gradient by a saved
/// tensor (the identity when there is none).
#[derive(Debug)]
struct ScaleBackward;

impl<B: Backend> Backward<B, 1> for ScaleBackward {
    type State = Option<FloatTensor<B>>;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let scale = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| match scale {
            Some(scale) => B::float_mul(grad, scale),
            None => grad,
        });
    }
}

impl<B: Backend + LatentOps, C: CheckpointStrategy> LatentOps for Autodiff<B, C> {
    fn straight_through_sample(probs: FloatTensor<Self>, uniform: FloatTensor<Self>) -> FloatTensor<Self> {
        let (probs, node) = probs.into_parts();
        // The draws are constants: no gradient goes to them.
        let uniform = uniform.into_primitive();
        match ScaleBackward.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(None, B::straight_through_sample(probs, uniform)),
            OpsKind::UnTracked(prep) => prep.finish(B::straight_through_sample(probs, uniform)),
        }
    }

    fn clip_action(a: FloatTensor<Self>) -> FloatTensor<Self> {
        let (a, node) = a.into_parts();
        let scale = B::action_scale(a.clone());
        let out = B::float_mul(a, scale.clone());
        match ScaleBackward.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(Some(scale), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, TensorData};

    /// The operations as they were composed before (dist.rs, rssm.rs).
    fn composed_sample(probs: Tensor<2>, uniform: Tensor<2>) -> Tensor<2> {
        let [n, classes] = probs.dims();
        let index = probs
            .clone()
            .detach()
            .cumsum(1)
            .lower_equal(uniform.expand([n, classes]))
            .int()
            .sum_dim(1)
            .clamp_max(classes as i64 - 1)
            .reshape([n]);
        index.one_hot::<2>(classes).float() + (probs.clone() - probs.detach())
    }

    fn composed_clip(a: Tensor<2>) -> Tensor<2> {
        let scale = a.clone().detach().abs().clamp_min(1.0).recip();
        a * scale
    }

    fn agrees(device: Device) {
        let logits = Tensor::<2>::random([64, 7], Distribution::Normal(0.0, 2.0), &device);
        let probs = burn::tensor::activation::softmax(logits, 1).require_grad();
        let mut draws: Vec<f32> = (0..64).map(|i| (i as f32 + 0.5) / 64.0).collect();
        // A draw at 1 - epsilon, which a total rounding low may not exceed.
        draws[63] = 0.999_999_9;
        let uniform = Tensor::<2>::from_data(TensorData::new(draws, [64, 1]), &device);
        let weights = Tensor::<2>::random([64, 7], Distribution::Normal(0.0, 1.0), &device);

        let fused = straight_through_sample(probs.clone(), uniform.clone());
        let grads = (fused.clone() * weights.clone()).sum().backward();
        let reference = composed_sample(probs.clone(), uniform);
        let grads_ref = (reference.clone() * weights.clone()).sum().backward();
        assert_eq!(fused.into_data(), reference.into_data());
        assert_eq!(
            probs.grad(&grads).unwrap().into_data(),
            probs.grad(&grads_ref).unwrap().into_data()
        );

        let values: Vec<f32> = (0..14).map(|i| (i as f32 - 7.0) * 0.45).collect();
        let a = Tensor::<1>::from_floats(values.as_slice(), &device)
            .reshape([2, 7])
            .require_grad();
        let clipped = clip_action(a.clone());
        let grads = (clipped.clone() * weights.clone().slice([0..2, 0..7])).sum().backward();
        let reference = composed_clip(a.clone());
        let grads_ref = (reference.clone() * weights.slice([0..2, 0..7])).sum().backward();
        assert_eq!(clipped.into_data(), reference.into_data());
        assert_eq!(
            a.grad(&grads).unwrap().into_data(),
            a.grad(&grads_ref).unwrap().into_data()
        );
    }

    #[test]
    fn the_fused_sample_and_clip_equal_the_composed_ones_on_flex() {
        agrees(Device::flex().autodiff());
    }

    #[cfg(feature = "ndarray")]
    #[test]
    fn the_fused_sample_and_clip_equal_the_composed_ones_on_ndarray() {
        agrees(Device::ndarray().autodiff());
    }
}
