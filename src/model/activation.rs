//! Activations and normalised exponentials (sigmoid, SiLU, tanh, softmax,
//! log-softmax) as fused operations with vectorised kernels on flex.
//!
//! burn-flex computes `exp` one element at a time with the C library's
//! `expf`, and burn-autodiff's backward of `sigmoid` recomputes the sigmoid
//! from its input, so each SiLU cost two scalar `exp` per element: about a
//! fifth of a tiny update (docs/performance.md). Here the forward pass runs a
//! polynomial `exp` that the compiler vectorises (the `delaylab-kernels`
//! crate: AVX-512 or AVX2 when the CPU has them, chosen at run time), and
//! the backward pass reads the saved output instead of recomputing it.
//! Other backends run burn's own operations, with the same saved-output
//! backward under autodiff.

// burn marks its ndarray backend deprecated; delaylab keeps `--device ndarray`.
#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind, unary};
use burn::backend::ops::{ActivationOps, FloatTensorOps};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{DType, Tensor};
use burn_flex::FlexTensor;
use delaylab_kernels as kernels;
use std::mem::MaybeUninit;

use super::flex::{Output, contiguous, f32_like, f32_tensor, row_shape};

/// `1 / (1 + exp(-x))`, element-wise, with a fused backward pass.
pub fn sigmoid<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_sigmoid(x.into_dispatch()))
}

/// `x sigmoid(x)` (DreamerV3's activation), element-wise, with a fused
/// backward pass.
pub fn silu<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_silu(x.into_dispatch()))
}

/// `tanh(x)`, element-wise, with a backward pass that reads the output.
pub fn tanh<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_tanh(x.into_dispatch()))
}

/// The softmax over the last dimension.
pub fn softmax<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_softmax(x.into_dispatch()))
}

/// `(1 - mix) softmax(x) + mix / classes` over the last dimension (the
/// latents' unimix), as one operation.
pub fn unimix_softmax<const D: usize>(x: Tensor<D>, mix: f64) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_unimix_softmax(
        x.into_dispatch(),
        mix,
    ))
}

/// The softmax's expectation of `values` [K] over the last dimension of
/// `x` [.., K]: `sum(softmax(x) values)` [.., 1] (the two-hot heads'
/// prediction), as one operation. `values` are constants: no gradient
/// flows to them.
pub fn softmax_expectation<const D: usize>(x: Tensor<D>, values: Tensor<1>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_softmax_expectation(
        x.into_dispatch(),
        values.detach().into_dispatch(),
    ))
}

/// The log-softmax over the last dimension.
pub fn log_softmax<const D: usize>(x: Tensor<D>) -> Tensor<D> {
    Tensor::from_dispatch(<Dispatch as FusedActivations>::fused_log_softmax(x.into_dispatch()))
}

/// The backend operations behind this module's functions. The default
/// bodies are burn's own operations; flex overrides them with vectorised
/// kernels, autodiff wraps them with a backward pass that keeps the sigmoid.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait FusedActivations: Backend {
    fn fused_sigmoid(x: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::sigmoid(x)
    }

    fn fused_silu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::silu_with_sigmoid(x).0
    }

    /// SiLU and the sigmoid it multiplied by, which its gradient reads.
    fn silu_with_sigmoid(x: FloatTensor<Self>) -> (FloatTensor<Self>, FloatTensor<Self>) {
        burn_ops::silu_with_sigmoid::<Self>(x)
    }

    /// The gradient of SiLU at `x`, given `s = sigmoid(x)` and the output
    /// gradient `grad`: `grad s (1 + x (1 - s))`.
    fn silu_backward(x: FloatTensor<Self>, s: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        burn_ops::silu_backward::<Self>(x, s, grad)
    }

    fn fused_tanh(x: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_tanh(x)
    }

    /// The gradient of tanh given its output `y`: `grad (1 - y^2)`.
    fn tanh_backward(y: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        burn_ops::tanh_backward::<Self>(y, grad)
    }

    fn fused_softmax(x: FloatTensor<Self>) -> FloatTensor<Self> {
        burn_ops::softmax::<Self>(x)
    }

    /// The gradient of the softmax given its output `s`: `s (grad - sum(grad s))`.
    fn softmax_backward(s: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        burn_ops::softmax_backward::<Self>(s, grad)
    }

    fn fused_log_softmax(x: FloatTensor<Self>) -> FloatTensor<Self> {
        burn_ops::log_softmax::<Self>(x)
    }

    /// The unimix of softmax probabilities: `(1 - mix) s + mix / classes`.
    fn fused_unimix_softmax(x: FloatTensor<Self>, mix: f64) -> FloatTensor<Self> {
        burn_ops::unimix::<Self>(Self::fused_softmax(x), mix)
    }

    /// The gradient of the log-softmax given its output `y`:
    /// `grad - exp(y) sum(grad)`.
    fn log_softmax_backward(y: FloatTensor<Self>, grad: FloatTensor<Self>) -> FloatTensor<Self> {
        burn_ops::log_softmax_backward::<Self>(y, grad)
    }

    fn fused_softmax_expectation(x: FloatTensor<Self>, values: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::softmax_expectation_train(x, values).0
    }

    /// The expectation [.., 1] and what its backward pass reads: the rows'
    /// log-sum-exp [.., 1].
    fn softmax_expectation_train(
        x: FloatTensor<Self>,
        values: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>) {
        burn_ops::softmax_expectation_train::<Self>(x, values)
    }

    /// The input gradient `grad p (values - mean)`, `p = exp(x - lse)`.
    fn softmax_expectation_backward(
        x: FloatTensor<Self>,
        values: FloatTensor<Self>,
        mean: FloatTensor<Self>,
        lse: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        burn_ops::softmax_expectation_backward::<Self>(x, values, mean, lse, grad)
    }
}

/// The operations in burn's own terms: the trait's defaults, and flex's
/// fallbacks for dtypes other than f32.
mod burn_ops {
    use super::*;

    pub fn silu_with_sigmoid<B: Backend>(x: FloatTensor<B>) -> (FloatTensor<B>, FloatTensor<B>) {
        let s = B::sigmoid(x.clone());
        (B::float_mul(x, s.clone()), s)
    }

    pub fn silu_backward<B: Backend>(x: FloatTensor<B>, s: FloatTensor<B>, grad: FloatTensor<B>) -> FloatTensor<B> {
        let one_minus_s = B::float_add_scalar(B::float_neg(s.clone()), 1.0.into());
        let slope = B::float_add_scalar(B::float_mul(x, one_minus_s), 1.0.into());
        B::float_mul(grad, B::float_mul(s, slope))
    }

    pub fn tanh_backward<B: Backend>(y: FloatTensor<B>, grad: FloatTensor<B>) -> FloatTensor<B> {
        let slope = B::float_add_scalar(B::float_neg(B::float_mul(y.clone(), y)), 1.0.into());
        B::float_mul(grad, slope)
    }

    pub fn softmax<B: Backend>(x: FloatTensor<B>) -> FloatTensor<B> {
        let last = x.shape().num_dims() - 1;
        B::softmax(x, last)
    }

    pub fn softmax_backward<B: Backend>(s: FloatTensor<B>, grad: FloatTensor<B>) -> FloatTensor<B> {
        let last = s.shape().num_dims() - 1;
        let dot = B::float_sum_dim(B::float_mul(grad.clone(), s.clone()), last);
        B::float_mul(s, B::float_sub(grad, dot))
    }

    /// `(1 - mix) s + mix / classes` for softmax probabilities `s`, in the
    /// two scalar operations `unimix_probs` used before.
    pub fn unimix<B: Backend>(s: FloatTensor<B>, mix: f64) -> FloatTensor<B> {
        let classes = s.shape()[s.shape().num_dims() - 1] as f64;
        B::float_add_scalar(B::float_mul_scalar(s, (1.0 - mix).into()), (mix / classes).into())
    }

    pub fn log_softmax<B: Backend>(x: FloatTensor<B>) -> FloatTensor<B> {
        let last = x.shape().num_dims() - 1;
        B::log_softmax(x, last)
    }

    pub fn log_softmax_backward<B: Backend>(y: FloatTensor<B>, grad: FloatTensor<B>) -> FloatTensor<B> {
        let last = y.shape().num_dims() - 1;
        let total = B::float_sum_dim(grad.clone(), last);
        B::float_sub(grad, B::float_mul(B::float_exp(y), total))
    }

    /// `values` [K] as [1, .., 1, K], to broadcast against `x` [.., K].
    fn broadcast_values<B: Backend>(values: FloatTensor<B>, like: &FloatTensor<B>) -> FloatTensor<B> {
        let rank = like.shape().num_dims();
        let mut dims = vec![1; rank];
        dims[rank - 1] = values.shape().num_elements();
        B::float_reshape(values, dims.into())
    }

    pub fn softmax_expectation_train<B: Backend>(
        x: FloatTensor<B>,
        values: FloatTensor<B>,
    ) -> (FloatTensor<B>, FloatTensor<B>) {
        let last = x.shape().num_dims() - 1;
        let values = broadcast_values::<B>(values, &x);
        let max = B::float_max_dim(x.clone(), last);
        let e = B::float_exp(B::float_sub(x, max.clone()));
        let total = B::float_sum_dim(e.clone(), last);
        let weighted = B::float_sum_dim(B::float_mul(e, values), last);
        let lse = B::float_add(max, B::float_log(total.clone()));
        (B::float_div(weighted, total), lse)
    }

    pub fn softmax_expectation_backward<B: Backend>(
        x: FloatTensor<B>,
        values: FloatTensor<B>,
        mean: FloatTensor<B>,
        lse: FloatTensor<B>,
        grad: FloatTensor<B>,
    ) -> FloatTensor<B> {
        let values = broadcast_values::<B>(values, &x);
        let p = B::float_exp(B::float_sub(x, lse));
        B::float_mul(B::float_mul(p, B::float_sub(values, mean)), grad)
    }
}

#[cfg(feature = "ndarray")]
impl FusedActivations for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl FusedActivations for burn::backend::Cube {}

impl FusedActivations for Flex {
    fn fused_sigmoid(x: FlexTensor) -> FlexTensor {
        map_f32(x, kernels::sigmoid, Flex::sigmoid)
    }

    fn fused_silu(x: FlexTensor) -> FlexTensor {
        map_f32(x, kernels::silu, |x| burn_ops::silu_with_sigmoid::<Flex>(x).0)
    }

    fn silu_with_sigmoid(x: FlexTensor) -> (FlexTensor, FlexTensor) {
        if x.dtype() != DType::F32 {
            return burn_ops::silu_with_sigmoid::<Flex>(x);
        }
        let x = contiguous(x);
        let n = x.layout().num_elements();
        let (mut y, mut s) = (Output::new(n), Output::new(n));
        kernels::silu_with_sigmoid(x.storage(), y.slots(), s.slots());
        // SAFETY: the kernel wrote every number of its outputs (or panicked).
        let (y, s) = unsafe { (y.written(), s.written()) };
        (f32_like(y, &x), f32_like(s, &x))
    }

    fn silu_backward(x: FlexTensor, s: FlexTensor, grad: FlexTensor) -> FlexTensor {
        if [&x, &s, &grad].iter().any(|t| t.dtype() != DType::F32) {
            return burn_ops::silu_backward::<Flex>(x, s, grad);
        }
        let [x, s, grad] = [x, s, grad].map(contiguous);
        let mut out = Output::new(x.layout().num_elements());
        kernels::silu_backward(x.storage(), s.storage(), grad.storage(), out.slots());
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_like(unsafe { out.written() }, &x)
    }

    fn fused_tanh(x: FlexTensor) -> FlexTensor {
        map_f32(x, kernels::tanh, Flex::float_tanh)
    }

    fn tanh_backward(y: FlexTensor, grad: FlexTensor) -> FlexTensor {
        zip_f32(
            y,
            grad,
            |y, g, out, _| kernels::tanh_backward(y, g, out),
            burn_ops::tanh_backward::<Flex>,
        )
    }

    fn fused_softmax(x: FlexTensor) -> FlexTensor {
        map_rows(x, kernels::softmax_rows, burn_ops::softmax::<Flex>)
    }

    fn softmax_backward(s: FlexTensor, grad: FlexTensor) -> FlexTensor {
        zip_f32(
            s,
            grad,
            kernels::softmax_backward_rows,
            burn_ops::softmax_backward::<Flex>,
        )
    }

    fn fused_log_softmax(x: FlexTensor) -> FlexTensor {
        map_rows(x, kernels::log_softmax_rows, burn_ops::log_softmax::<Flex>)
    }

    fn log_softmax_backward(y: FlexTensor, grad: FlexTensor) -> FlexTensor {
        zip_f32(
            y,
            grad,
            kernels::log_softmax_backward_rows,
            burn_ops::log_softmax_backward::<Flex>,
        )
    }

    fn softmax_expectation_train(x: FlexTensor, values: FlexTensor) -> (FlexTensor, FlexTensor) {
        let (Some(row), DType::F32) = (f32_rows(&x), values.dtype()) else {
            return burn_ops::softmax_expectation_train::<Flex>(x, values);
        };
        let [x, values] = [x, values].map(contiguous);
        let rows = x.layout().num_elements() / row;
        let (mut mean, mut lse) = (Output::new(rows), Output::new(rows));
        kernels::softmax_expectation_rows(x.storage(), values.storage(), mean.slots(), lse.slots());
        // SAFETY: the kernel wrote every number of its outputs (or panicked).
        let (mean, lse) = unsafe { (mean.written(), lse.written()) };
        let per_row = row_shape(&x);
        (f32_tensor(mean, per_row.clone()), f32_tensor(lse, per_row))
    }

    fn softmax_expectation_backward(
        x: FlexTensor,
        values: FlexTensor,
        mean: FlexTensor,
        lse: FlexTensor,
        grad: FlexTensor,
    ) -> FlexTensor {
        let others_f32 = [&values, &mean, &lse, &grad].iter().all(|t| t.dtype() == DType::F32);
        let (Some(_), true) = (f32_rows(&x), others_f32) else {
            return burn_ops::softmax_expectation_backward::<Flex>(x, values, mean, lse, grad);
        };
        let [x, values, mean, lse, grad] = [x, values, mean, lse, grad].map(contiguous);
        let mut out = Output::new(x.layout().num_elements());
        kernels::softmax_expectation_backward_rows(
            x.storage(),
            values.storage(),
            mean.storage(),
            lse.storage(),
            grad.storage(),
            out.slots(),
        );
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_like(unsafe { out.written() }, &x)
    }
}

/// `kernel` over an f32 tensor (made contiguous), or `otherwise` for
/// other dtypes. `kernel` writes every number of its output, as the
/// `delaylab-kernels` do.
pub(super) fn map_f32(
    x: FlexTensor,
    kernel: fn(&[f32], &mut [MaybeUninit<f32>]),
    otherwise: fn(FlexTensor) -> FlexTensor,
) -> FlexTensor {
    map_rows(x, |x, out, _| kernel(x, out), otherwise)
}

/// `kernel` over an f32 tensor's rows (its last dimension, the `usize`), or
/// `otherwise` for other dtypes and empty rows. `kernel` writes every
/// number of its output.
fn map_rows(
    x: FlexTensor,
    kernel: impl Fn(&[f32], &mut [MaybeUninit<f32>], usize),
    otherwise: fn(FlexTensor) -> FlexTensor,
) -> FlexTensor {
    let Some(row) = f32_rows(&x) else {
        return otherwise(x);
    };
    let x = contiguous(x);
    let mut out = Output::new(x.layout().num_elements());
    kernel(x.storage(), out.slots(), row);
    // SAFETY: the kernel wrote every number of its output (or panicked).
    f32_like(unsafe { out.written() }, &x)
}

/// `kernel` over two f32 tensors of one shape, row by row, or `otherwise`
/// for other dtypes and empty rows. `kernel` writes every number of its
/// output.
fn zip_f32(
    a: FlexTensor,
    b: FlexTensor,
    kernel: impl Fn(&[f32], &[f32], &mut [MaybeUninit<f32>], usize),
    otherwise: fn(FlexTensor, FlexTensor) -> FlexTensor,
) -> FlexTensor {
    let (Some(row), DType::F32) = (f32_rows(&a), b.dtype()) else {
        return otherwise(a, b);
    };
    let [a, b] = [a, b].map(contiguous);
    let mut out = Output::new(a.layout().num_elements());
    kernel(a.storage(), b.storage(), out.slots(), row);
    // SAFETY: the kernel wrote every number of its output (or panicked).
    f32_like(unsafe { out.written() }, &a)
}

/// The row length (the last dimension) of an f32 tensor with rows;
/// `None` sends it to burn's operation.
fn f32_rows(x: &FlexTensor) -> Option<usize> {
    let row = x.shape().last().copied()?;
    (x.dtype() == DType::F32 && row > 0).then_some(row)
}

impl<B: Backend + FusedActivations, C: CheckpointStrategy> FusedActivations for Autodiff<B, C> {
    fn fused_sigmoid(x: FloatTensor<Self>) -> FloatTensor<Self> {
        keeping_output::<B, C>(x, B::fused_sigmoid, B::sigmoid_backward)
    }

    fn fused_silu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct SiluBackward;

        impl<B: Backend + FusedActivations> Backward<B, 1> for SiluBackward {
            /// The input and its sigmoid.
            type State = (FloatTensor<B>, FloatTensor<B>);

            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
                let (x, s) = ops.state;
                unary::<B, _>(ops.parents, ops.node, grads, |grad| B::silu_backward(x, s, grad));
            }
        }

        let (x, node) = x.into_parts();
        match SiluBackward.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (y, s) = B::silu_with_sigmoid(x.clone());
                prep.finish((x, s), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_silu(x)),
        }
    }

    fn fused_tanh(x: FloatTensor<Self>) -> FloatTensor<Self> {
        keeping_output::<B, C>(x, B::fused_tanh, B::tanh_backward)
    }

    fn fused_softmax(x: FloatTensor<Self>) -> FloatTensor<Self> {
        keeping_output::<B, C>(x, B::fused_softmax, B::softmax_backward)
    }

    fn fused_log_softmax(x: FloatTensor<Self>) -> FloatTensor<Self> {
        keeping_output::<B, C>(x, B::fused_log_softmax, B::log_softmax_backward)
    }

    fn fused_unimix_softmax(x: FloatTensor<Self>, mix: f64) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct UnimixBackward;

        impl<B: Backend + FusedActivations> Backward<B, 1> for UnimixBackward {
            /// The softmax before the mix, and the mix.
            type State = (FloatTensor<B>, f64);

            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
                let (s, mix) = ops.state;
                unary::<B, _>(ops.parents, ops.node, grads, |grad| {
                    B::softmax_backward(s, B::float_mul_scalar(grad, (1.0 - mix).into()))
                });
            }
        }

        let (x, node) = x.into_parts();
        match UnimixBackward.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let s = B::fused_softmax(x);
                prep.finish((s.clone(), mix), burn_ops::unimix::<B>(s, mix))
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_unimix_softmax(x, mix)),
        }
    }

    fn fused_softmax_expectation(x: FloatTensor<Self>, values: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct ExpectationBackward;

        impl<B: Backend + FusedActivations> Backward<B, 1> for ExpectationBackward {
            /// The input, the values, the expectation and the log-sum-exp.
            type State = [FloatTensor<B>; 4];

            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [x, values, mean, lse] = ops.state;
                unary::<B, _>(ops.parents, ops.node, grads, |grad| {
                    B::softmax_expectation_backward(x, values, mean, lse, grad)
                });
            }
        }

        // The values are constants (the caller detaches them).
        let (x, node) = x.into_parts();
        let values = values.into_primitive();
        match ExpectationBackward.prepare::<C>([node]).compute_bound().stateful() {
            OpsKind::Tracked(prep) => {
                let (mean, lse) = B::softmax_expectation_train(x.clone(), values.clone());
                prep.finish([x, values, mean.clone(), lse], mean)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_softmax_expectation(x, values)),
        }
    }
}

/// An input gradient computed from an operation's output and its output
/// gradient.
type FromOutput<B> = fn(FloatTensor<B>, FloatTensor<B>) -> FloatTensor<B>;

/// The backward step of an operation whose gradient reads only its output.
#[derive(Debug)]
struct OutputBackward;

impl<B: Backend> Backward<B, 1> for OutputBackward {
    /// The forward output, and how to turn it into the input gradient.
    type State = (FloatTensor<B>, FromOutput<B>);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let (output, gradient) = ops.state;
        unary::<B, _>(ops.parents, ops.node, grads, |grad| gradient(output, grad));
    }
}

/// Records `forward` on the autodiff graph with a backward pass that reads
/// the saved output. Compute-bound: the output is kept, never recomputed.
fn keeping_output<B: Backend, C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<B, C>>,
    forward: fn(FloatTensor<B>) -> FloatTensor<B>,
    gradient: FromOutput<B>,
) -> FloatTensor<Autodiff<B, C>> {
    let (x, node) = x.into_parts();
    match OutputBackward.prepare::<C>([node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let y = forward(x);
            prep.finish((y.clone(), gradient), y)
        }
        OpsKind::UnTracked(prep) => prep.finish(forward(x)),
    }
}

#[cfg(test)]
mod tests;
