//! LayerNorm fused with what follows it: SiLU (every dense and
//! convolutional layer: `norm_silu`) and the GRU's gates (`norm_gru`), as
//! backend operations with their own backward passes.
//!
//! Under burn-autodiff, `LayerNorm::forward` followed by SiLU is about a
//! dozen tracked operations (two means, a subtraction, a square, a square
//! root, a division, the scale and shift, the activation), each with a graph
//! node, a saved input and a backward step; the GRU's gates after it are
//! another dozen. On the tiny model that bookkeeping, not arithmetic, was
//! most of an update (docs/performance.md). Here each is one operation: on
//! flex a row-wise kernel (`delaylab-kernels`) that also writes what the
//! backward pass reads, so that it recomputes no exponential; on other
//! backends burn's own operations, composed, with the same backward pass.
//!
//! The numbers are LayerNorm's as burn and the reference compute them: the
//! biased variance, `eps` inside the square root.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::LayerNorm;
use burn::tensor::Tensor;
use burn_flex::FlexTensor;
use delaylab_kernels as kernels;

use super::flex::{Output, all_f32, contiguous, f32_tensor, row_shape, zeros};

/// The epsilon of DreamerV3's LayerNorm (`nets::layer_norm` builds them
/// with it; burn's `LayerNorm` keeps its own copy private).
pub const NORM_EPSILON: f64 = 1e-3;

/// `silu(layer_norm(x))` over the last dimension, with `norm`'s scale and
/// shift.
pub fn norm_silu<const D: usize>(x: Tensor<D>, norm: &LayerNorm) -> Tensor<D> {
    let (gamma, beta) = scale_and_shift(norm);
    Tensor::from_dispatch(<Dispatch as FusedNorms>::norm_silu(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        NORM_EPSILON,
    ))
}

/// DreamerV3's GRU step after its gates' LayerNorm: for gates [B, 3D]
/// before normalisation, `[r, c, u]` = the normalised thirds,
/// `r = sigmoid(r)`, `c = tanh(r c)`, `u = sigmoid(u - 1)`, and the new
/// state `u c + (1 - u) h` [B, D].
pub fn norm_gru(gates: Tensor<2>, norm: &LayerNorm, h: Tensor<2>) -> Tensor<2> {
    let (gamma, beta) = scale_and_shift(norm);
    Tensor::from_dispatch(<Dispatch as FusedNorms>::norm_gru(
        gates.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        h.into_dispatch(),
        NORM_EPSILON,
    ))
}

pub(super) fn scale_and_shift(norm: &LayerNorm) -> (Tensor<1>, Tensor<1>) {
    let gamma = norm.gamma.val();
    let beta = match &norm.beta {
        Some(beta) => beta.val(),
        None => gamma.zeros_like(),
    };
    (gamma, beta)
}

/// The operations behind [`norm_silu`] and [`norm_gru`]. The default bodies
/// compose burn's operations; flex overrides them with row kernels;
/// autodiff records each as one node whose backward pass calls the
/// `*_backward` operation.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait FusedNorms: Backend {
    fn norm_silu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> FloatTensor<Self> {
        Self::norm_silu_train(x, gamma, beta, eps).0
    }

    /// [`norm_silu`] and what its backward pass reads: `(y, xhat, s, rstd)`
    /// with `s` the sigmoid of the normalised values and `rstd` [.., 1] =
    /// `1 / sqrt(var + eps)` per row.
    #[allow(clippy::type_complexity)]
    fn norm_silu_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        composed::norm_silu_train::<Self>(x, gamma, beta, eps)
    }

    /// `(dx, dgamma, dbeta)` for the output gradient `grad`.
    fn norm_silu_backward(
        xhat: FloatTensor<Self>,
        s: FloatTensor<Self>,
        rstd: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        composed::norm_silu_backward::<Self>(xhat, s, rstd, gamma, beta, grad)
    }

    /// [`FusedNorms::norm_silu_train`]'s numbers as constants: under
    /// autodiff the inner backend's, recorded in no graph (the forward pass
    /// that [`FusedNorms::norm_silu_given`] then records in one or more).
    #[allow(clippy::type_complexity)]
    fn norm_silu_values(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        Self::norm_silu_train(x, gamma, beta, eps)
    }

    /// [`FusedNorms::norm_silu`] of `x` whose value `y` and saved numbers
    /// (`norm_silu_values` of the same numbers) are already known: `y`, and
    /// under autodiff the operation's node, whose backward pass is
    /// `norm_silu`'s.
    #[allow(clippy::too_many_arguments)]
    fn norm_silu_given(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        y: FloatTensor<Self>,
        xhat: FloatTensor<Self>,
        s: FloatTensor<Self>,
        rstd: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let _ = (x, gamma, beta, xhat, s, rstd);
        y
    }

    fn norm_gru(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        h: FloatTensor<Self>,
        eps: f64,
    ) -> FloatTensor<Self> {
        Self::norm_gru_train(x, gamma, beta, h, eps).0
    }

    /// [`norm_gru`] and what its backward pass reads: `(h', xhat, rstd,
    /// gates)` with `gates` [B, 3D] = `[r, c, u]` after their activations.
    #[allow(clippy::type_complexity)]
    fn norm_gru_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        h: FloatTensor<Self>,
        eps: f64,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        composed::norm_gru_train::<Self>(x, gamma, beta, h, eps)
    }

    /// `(dx, dh, dgamma, dbeta)` for the gradient `grad` of `h'`.
    #[allow(clippy::type_complexity, clippy::too_many_arguments)]
    fn norm_gru_backward(
        xhat: FloatTensor<Self>,
        rstd: FloatTensor<Self>,
        gates: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        h: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        composed::norm_gru_backward::<Self>(xhat, rstd, gates, gamma, beta, h, grad)
    }
}

/// The operations in burn's terms: the trait's defaults, and flex's for
/// dtypes other than f32.
mod composed;

#[cfg(feature = "ndarray")]
impl FusedNorms for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl FusedNorms for burn::backend::Cube {}

impl FusedNorms for Flex {
    fn norm_silu(x: FlexTensor, gamma: FlexTensor, beta: FlexTensor, eps: f64) -> FlexTensor {
        if !all_f32(&[&x, &gamma, &beta]) {
            return composed::norm_silu_train::<Flex>(x, gamma, beta, eps).0;
        }
        let [x, gamma, beta] = [x, gamma, beta].map(contiguous);
        let mut y = Output::new(x.layout().num_elements());
        kernels::norm_silu_rows(x.storage(), gamma.storage(), beta.storage(), eps as f32, y.slots());
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_tensor(unsafe { y.written() }, x.shape())
    }

    fn norm_silu_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        eps: f64,
    ) -> (FlexTensor, FlexTensor, FlexTensor, FlexTensor) {
        if !all_f32(&[&x, &gamma, &beta]) {
            return composed::norm_silu_train::<Flex>(x, gamma, beta, eps);
        }
        let [x, gamma, beta] = [x, gamma, beta].map(contiguous);
        let n = x.layout().num_elements();
        let rows = n / gamma.layout().num_elements().max(1);
        let [mut y, mut xhat, mut s] = [(); 3].map(|_| Output::new(n));
        let mut rstd = Output::new(rows);
        kernels::norm_silu_train_rows(
            x.storage(),
            gamma.storage(),
            beta.storage(),
            eps as f32,
            y.slots(),
            xhat.slots(),
            s.slots(),
            rstd.slots(),
        );
        // SAFETY: the kernel wrote every number of its outputs (or panicked).
        let (y, xhat, s, rstd) = unsafe { (y.written(), xhat.written(), s.written(), rstd.written()) };
        let shape = x.shape();
        (
            f32_tensor(y, shape.clone()),
            f32_tensor(xhat, shape.clone()),
            f32_tensor(s, shape),
            f32_tensor(rstd, row_shape(&x)),
        )
    }

    fn norm_silu_backward(
        xhat: FlexTensor,
        s: FlexTensor,
        rstd: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        grad: FlexTensor,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        if !all_f32(&[&xhat, &s, &rstd, &gamma, &beta, &grad]) {
            return composed::norm_silu_backward::<Flex>(xhat, s, rstd, gamma, beta, grad);
        }
        let [xhat, s, rstd, gamma, beta, grad] = [xhat, s, rstd, gamma, beta, grad].map(contiguous);
        let (n, row) = (xhat.layout().num_elements(), gamma.layout().num_elements());
        let (mut dx, mut dgamma, mut dbeta) = (Output::new(n), zeros(row), zeros(row));
        kernels::norm_silu_backward_rows(
            xhat.storage(),
            s.storage(),
            rstd.storage(),
            gamma.storage(),
            beta.storage(),
            grad.storage(),
            dx.slots(),
            &mut dgamma,
            &mut dbeta,
        );
        // SAFETY: the kernel wrote every number of `dx` (or panicked).
        let dx = unsafe { dx.written() };
        (
            f32_tensor(dx, xhat.shape()),
            f32_tensor(dgamma, [row]),
            f32_tensor(dbeta, [row]),
        )
    }

    fn norm_gru(x: FlexTensor, gamma: FlexTensor, beta: FlexTensor, h: FlexTensor, eps: f64) -> FlexTensor {
        if !all_f32(&[&x, &gamma, &beta, &h]) {
            return composed::norm_gru_train::<Flex>(x, gamma, beta, h, eps).0;
        }
        let [x, gamma, beta, h] = [x, gamma, beta, h].map(contiguous);
        let mut out = Output::new(h.layout().num_elements());
        kernels::norm_gru_rows(
            x.storage(),
            gamma.storage(),
            beta.storage(),
            eps as f32,
            h.storage(),
            out.slots(),
        );
        // SAFETY: the kernel wrote every number of its output (or panicked).
        f32_tensor(unsafe { out.written() }, h.shape())
    }

    fn norm_gru_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        h: FlexTensor,
        eps: f64,
    ) -> (FlexTensor, FlexTensor, FlexTensor, FlexTensor) {
        if !all_f32(&[&x, &gamma, &beta, &h]) {
            return composed::norm_gru_train::<Flex>(x, gamma, beta, h, eps);
        }
        let [x, gamma, beta, h] = [x, gamma, beta, h].map(contiguous);
        let n = x.layout().num_elements();
        let rows = n / gamma.layout().num_elements().max(1);
        let mut out = Output::new(h.layout().num_elements());
        let [mut xhat, mut gates] = [(); 2].map(|_| Output::new(n));
        let mut rstd = Output::new(rows);
        kernels::norm_gru_train_rows(
            x.storage(),
            gamma.storage(),
            beta.storage(),
            eps as f32,
            h.storage(),
            out.slots(),
            xhat.slots(),
            rstd.slots(),
            gates.slots(),
        );
        // SAFETY: the kernel wrote every number of its outputs (or panicked).
        let (out, xhat, rstd, gates) = unsafe { (out.written(), xhat.written(), rstd.written(), gates.written()) };
        (
            f32_tensor(out, h.shape()),
            f32_tensor(xhat, x.shape()),
            f32_tensor(rstd, row_shape(&x)),
            f32_tensor(gates, x.shape()),
        )
    }

    fn norm_gru_backward(
        xhat: FlexTensor,
        rstd: FlexTensor,
        gates: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        h: FlexTensor,
        grad: FlexTensor,
    ) -> (FlexTensor, FlexTensor, FlexTensor, FlexTensor) {
        if !all_f32(&[&xhat, &rstd, &gates, &gamma, &beta, &h, &grad]) {
            return composed::norm_gru_backward::<Flex>(xhat, rstd, gates, gamma, beta, h, grad);
        }
        let [xhat, rstd, gates, gamma, beta, h, grad] = [xhat, rstd, gates, gamma, beta, h, grad].map(contiguous);
        let (n, row) = (xhat.layout().num_elements(), gamma.layout().num_elements());
        let (mut dx, mut dh) = (Output::new(n), Output::new(h.layout().num_elements()));
        let (mut dgamma, mut dbeta) = (zeros(row), zeros(row));
        kernels::norm_gru_backward_rows(
            xhat.storage(),
            rstd.storage(),
            gates.storage(),
            gamma.storage(),
            beta.storage(),
            h.storage(),
            grad.storage(),
            dx.slots(),
            dh.slots(),
            &mut dgamma,
            &mut dbeta,
        );
        // SAFETY: the kernel wrote every number of `dx` and `dh` (or panicked).
        let (dx, dh) = unsafe { (dx.written(), dh.written()) };
        (
            f32_tensor(dx, xhat.shape()),
            f32_tensor(dh, h.shape()),
            f32_tensor(dgamma, [row]),
            f32_tensor(dbeta, [row]),
        )
    }
}

/// Hands each tracked parent its gradient.
fn register<B: Backend, const N: usize>(grads: &mut Gradients, parents: [(Option<NodeId>, FloatTensor<B>); N]) {
    for (node, grad) in parents {
        if let Some(id) = node {
            grads.register::<B>(id, grad);
        }
    }
}

#[derive(Debug)]
struct NormSiluBackward;

impl<B: Backend + FusedNorms> Backward<B, 3> for NormSiluBackward {
    /// xhat, s, rstd, gamma, beta.
    type State = [FloatTensor<B>; 5];

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents.map(|p| p.map(|node| node.id));
        let grad = grads.consume::<B>(&ops.node);
        let [xhat, s, rstd, gamma, beta] = ops.state;
        let (dx, dgamma, dbeta) = B::norm_silu_backward(xhat, s, rstd, gamma, beta, grad);
        register::<B, 3>(grads, [(node_x, dx), (node_gamma, dgamma), (node_beta, dbeta)]);
    }
}

impl<B: Backend + FusedNorms, C: CheckpointStrategy> FusedNorms for Autodiff<B, C> {
    fn norm_silu(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> FloatTensor<Self> {
        let ((x, x_node), (gamma, gamma_node), (beta, beta_node)) =
            (x.into_parts(), gamma.into_parts(), beta.into_parts());
        match NormSiluBackward
            .prepare::<C>([x_node, gamma_node, beta_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (y, xhat, s, rstd) = B::norm_silu_train(x, gamma.clone(), beta.clone(), eps);
                prep.finish([xhat, s, rstd, gamma, beta], y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::norm_silu(x, gamma, beta, eps)),
        }
    }

    fn norm_silu_values(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        eps: f64,
    ) -> (
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
        FloatTensor<Self>,
    ) {
        let (y, xhat, s, rstd) =
            B::norm_silu_values(x.into_primitive(), gamma.into_primitive(), beta.into_primitive(), eps);
        let constant = <Self as AutodiffBackend>::from_inner;
        (constant(y), constant(xhat), constant(s), constant(rstd))
    }

    fn norm_silu_given(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        y: FloatTensor<Self>,
        xhat: FloatTensor<Self>,
        s: FloatTensor<Self>,
        rstd: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let ((_, x_node), (gamma, gamma_node), (beta, beta_node)) =
            (x.into_parts(), gamma.into_parts(), beta.into_parts());
        let [y, xhat, s, rstd] = [y, xhat, s, rstd].map(|t| t.into_primitive());
        match NormSiluBackward
            .prepare::<C>([x_node, gamma_node, beta_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish([xhat, s, rstd, gamma, beta], y),
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }

    fn norm_gru(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        h: FloatTensor<Self>,
        eps: f64,
    ) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct NormGruBackward;

        impl<B: Backend + FusedNorms> Backward<B, 4> for NormGruBackward {
            /// xhat, rstd, gates, gamma, beta, h.
            type State = [FloatTensor<B>; 6];

            fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [node_x, node_gamma, node_beta, node_h] = ops.parents.map(|p| p.map(|node| node.id));
                let grad = grads.consume::<B>(&ops.node);
                let [xhat, rstd, gates, gamma, beta, h] = ops.state;
                let (dx, dh, dgamma, dbeta) = B::norm_gru_backward(xhat, rstd, gates, gamma, beta, h, grad);
                register::<B, 4>(
                    grads,
                    [(node_x, dx), (node_gamma, dgamma), (node_beta, dbeta), (node_h, dh)],
                );
            }
        }

        let ((x, x_node), (gamma, gamma_node)) = (x.into_parts(), gamma.into_parts());
        let ((beta, beta_node), (h, h_node)) = (beta.into_parts(), h.into_parts());
        match NormGruBackward
            .prepare::<C>([x_node, gamma_node, beta_node, h_node])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let (out, xhat, rstd, gates) = B::norm_gru_train(x, gamma.clone(), beta.clone(), h.clone(), eps);
                prep.finish([xhat, rstd, gates, gamma, beta, h], out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::norm_gru(x, gamma, beta, h, eps)),
        }
    }
}

#[cfg(test)]
mod tests;
