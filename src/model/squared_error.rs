//! The decoder's loss, each row's summed squared error
//! `sum_j (pred_ij - target_ij)^2`, as one backend operation.
//!
//! Composed of burn's operations it was a subtraction, the difference
//! times itself and a row sum: under autodiff three nodes, and a backward
//! pass that builds an [N, D] tensor of ones (burn's `sum_dim` backward),
//! multiplies, takes the square's two gradients (one per use of the
//! difference) and adds them. On the pixel model D is 64 x 64 x 3 numbers
//! for each of 1024 pictures, and those passes over 12.6 million numbers
//! were several per cent of an update (docs/performance.md). Here the
//! forward pass reads each input once and writes one number per row, and
//! the backward pass is one pass writing `2 (pred - target) g`. Other
//! backends compose burn's operations, with the same backward pass.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::{DType, Tensor};
use burn_flex::FlexTensor;
use delaylab_kernels as kernels;

use super::flex::{Output, contiguous, f32_tensor};

/// `sum_j (pred_ij - target_ij)^2` for each row `i` of `pred` and `target`
/// [N, D]: [N].
pub fn squared_error_rows(pred: Tensor<2>, target: Tensor<2>) -> Tensor<1> {
    assert_eq!(
        pred.dims(),
        target.dims(),
        "squared_error_rows: prediction and target shapes"
    );
    Tensor::from_dispatch(<Dispatch as FusedSquaredError>::squared_error_rows(
        pred.into_dispatch(),
        target.into_dispatch(),
    ))
}

/// The operations behind [`squared_error_rows`]; the default bodies
/// compose burn's operations, flex runs `delaylab-kernels`, autodiff
/// records one node.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait FusedSquaredError: Backend {
    /// [N, D], [N, D] -> [N].
    fn squared_error_rows(pred: FloatTensor<Self>, target: FloatTensor<Self>) -> FloatTensor<Self> {
        composed::squared_error_rows::<Self>(pred, target)
    }

    /// `2 (pred - target) grad` [N, D] for the row sums' gradients `grad`
    /// [N].
    fn squared_error_rows_backward(
        pred: FloatTensor<Self>,
        target: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        composed::squared_error_rows_backward::<Self>(pred, target, grad)
    }
}

/// The operations as burn composes them (every backend but flex, and flex
/// for dtypes other than f32).
mod composed {
    use super::*;

    pub fn squared_error_rows<B: Backend>(pred: FloatTensor<B>, target: FloatTensor<B>) -> FloatTensor<B> {
        let n = pred.shape()[0];
        let diff = B::float_sub(pred, target);
        let sums = B::float_sum_dim(B::float_mul(diff.clone(), diff), 1);
        B::float_reshape(sums, [n].into())
    }

    pub fn squared_error_rows_backward<B: Backend>(
        pred: FloatTensor<B>,
        target: FloatTensor<B>,
        grad: FloatTensor<B>,
    ) -> FloatTensor<B> {
        let shape = pred.shape();
        let n = shape[0];
        let diff = B::float_sub(pred, target);
        let per_row = B::float_expand(B::float_reshape(grad, [n, 1].into()), shape);
        B::float_mul_scalar(B::float_mul(diff, per_row), 2.0.into())
    }
}

#[cfg(feature = "ndarray")]
impl FusedSquaredError for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl FusedSquaredError for burn::backend::Cube {}

/// The row length of two f32 matrices of one shape with rows of at least
/// one number; `None` sends them to burn's operations.
fn f32_rows(a: &FlexTensor, b: &FlexTensor) -> Option<usize> {
    let shape = a.shape();
    let f32s = a.dtype() == DType::F32 && b.dtype() == DType::F32;
    (f32s && shape.num_dims() == 2 && shape[1] > 0 && shape == b.shape()).then(|| shape[1])
}

impl FusedSquaredError for Flex {
    fn squared_error_rows(pred: FlexTensor, target: FlexTensor) -> FlexTensor {
        let Some(row) = f32_rows(&pred, &target) else {
            return composed::squared_error_rows::<Flex>(pred, target);
        };
        let [pred, target] = [pred, target].map(contiguous);
        let rows = pred.shape()[0];
        let mut sums = Output::new(rows);
        kernels::squared_error_rows(pred.storage(), target.storage(), sums.slots(), row);
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_tensor(unsafe { sums.written() }, [rows])
    }

    fn squared_error_rows_backward(pred: FlexTensor, target: FlexTensor, grad: FlexTensor) -> FlexTensor {
        let (Some(row), DType::F32) = (f32_rows(&pred, &target), grad.dtype()) else {
            return composed::squared_error_rows_backward::<Flex>(pred, target, grad);
        };
        let [pred, target, grad] = [pred, target, grad].map(contiguous);
        let shape = pred.shape();
        let mut out = Output::new(shape.num_elements());
        kernels::squared_error_backward_rows(pred.storage(), target.storage(), grad.storage(), out.slots(), row);
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_tensor(unsafe { out.written() }, shape)
    }
}

impl<B: Backend + FusedSquaredError, C: CheckpointStrategy> FusedSquaredError for Autodiff<B, C> {
    fn squared_error_rows(pred: FloatTensor<Self>, target: FloatTensor<Self>) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct SquaredErrorBackward;

        impl<B: Backend + FusedSquaredError> Backward<B, 2> for SquaredErrorBackward {
            /// pred, target.
            type State = [FloatTensor<B>; 2];

            fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [node_pred, node_target] = ops.parents.map(|p| p.map(|node| node.id));
                let grad = grads.consume::<B>(&ops.node);
                let [pred, target] = ops.state;
                let d_pred = B::squared_error_rows_backward(pred, target, grad);
                match (node_pred, node_target) {
                    (Some(p), Some(t)) => {
                        grads.register::<B>(t, B::float_neg(d_pred.clone()));
                        grads.register::<B>(p, d_pred);
                    }
                    (Some(p), None) => grads.register::<B>(p, d_pred),
                    (None, Some(t)) => grads.register::<B>(t, B::float_neg(d_pred)),
                    (None, None) => {}
                }
            }
        }

        let (pred, pred_node) = pred.into_parts();
        let (target, target_node) = target.into_parts();
        let out = B::squared_error_rows(pred.clone(), target.clone());
        match SquaredErrorBackward
            .prepare::<C>([pred_node, target_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish([pred, target], out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests;
