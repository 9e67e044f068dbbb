//! Linear layers as one backend operation: `x W` or `x W + b`, with a
//! backward pass of its own.
//!
//! burn's `Linear::forward` is a matrix product followed, where the layer
//! has a bias, by a broadcast addition: two tracked operations under
//! autodiff, and on flex a product into a zero-filled buffer (the fill is
//! pure cost: the product overwrites it). On the tiny model the zeroing of
//! products' outputs alone was about 6 % of an update (docs/performance.md).
//! Here flex calls `gemm` directly into a buffer it does not fill first,
//! and a bias becomes the buffer's starting value, which the product adds
//! to; the backward pass computes only the gradients whose parents are
//! tracked (imagination's frozen world model asks for the inputs' alone).
//! Other backends compose burn's operations, with the same backward pass.
//!
//! The numbers are those of `Linear::forward`: each output the same dot
//! product, summed by the same `gemm` on flex.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::ops::FloatTensorOps;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::Linear;
use burn::tensor::Tensor;
use burn_flex::FlexTensor;

use super::flex::{all_f32, contiguous, f32_tensor};

/// `layer` applied to the last dimension of `x`: `x W (+ b)`, as
/// `Linear::forward` computes it.
pub fn forward<const D: usize>(layer: &Linear, x: Tensor<D>) -> Tensor<D> {
    let dims = x.dims();
    let weight = layer.weight.val();
    let apply = |x| match &layer.bias {
        Some(bias) => <Dispatch as FusedDense>::dense_bias(x, weight.into_dispatch(), bias.val().into_dispatch()),
        None => <Dispatch as FusedDense>::dense(x, weight.into_dispatch()),
    };
    if D == 2 {
        return Tensor::from_dispatch(apply(x.into_dispatch()));
    }
    // Rows of every leading index, then back.
    let rows = dims[..D - 1].iter().product::<usize>();
    let y = Tensor::<2>::from_dispatch(apply(x.reshape([rows, dims[D - 1]]).into_dispatch()));
    let mut out = dims;
    out[D - 1] = y.dims()[1];
    y.reshape(out)
}

/// [`forward`] of `layer` on `x` [N, K] whose value `y` [N, M] is already
/// known (the same layer's `forward` of the same numbers): `y`, recorded
/// as the layer's node of whatever graph `x` and the layer's parameters
/// belong to, so that its backward pass is `forward`'s without the product
/// computed again. For a forward pass shared by two graphs
/// ([`crate::model::nets::SharedForward`]).
pub fn given(layer: &Linear, x: Tensor<2>, y: Tensor<2>) -> Tensor<2> {
    let weight = layer.weight.val().into_dispatch();
    let (x, y) = (x.into_dispatch(), y.into_dispatch());
    Tensor::from_dispatch(match &layer.bias {
        Some(bias) => <Dispatch as FusedDense>::dense_bias_given(x, weight, bias.val().into_dispatch(), y),
        None => <Dispatch as FusedDense>::dense_given(x, weight, y),
    })
}

/// `x w` for matrices `x` [N, K] and `w` [K, M] as one tracked operation
/// (the convolutions' products, `model::patches`).
pub fn matmul(x: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as FusedDense>::dense(x.into_dispatch(), w.into_dispatch()))
}

/// The operations behind [`forward`], on matrices: `x` [N, K], `w` [K, M],
/// `b` [M]. The default bodies compose burn's operations; flex overrides
/// them with direct `gemm` calls; autodiff records each as one node.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait FusedDense: Backend {
    /// `x w` [N, M].
    fn dense(x: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self> {
        Self::float_matmul(x, w)
    }

    /// `x w + b` [N, M].
    fn dense_bias(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        let m = b.shape().num_elements();
        Self::float_add(Self::float_matmul(x, w), Self::float_reshape(b, [1, m].into()))
    }

    /// The input's gradient `g wᵀ` [N, K] for the output gradient `g` [N, M].
    fn dense_input_grad(g: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self> {
        let w_t = Self::float_swap_dims(w, 0, 1);
        Self::float_matmul(g, w_t)
    }

    /// The weight's gradient `xᵀ g` [K, M].
    fn dense_weight_grad(x: FloatTensor<Self>, g: FloatTensor<Self>) -> FloatTensor<Self> {
        let x_t = Self::float_swap_dims(x, 0, 1);
        Self::float_matmul(x_t, g)
    }

    /// The bias's gradient: `g` summed over its rows, [M].
    fn dense_bias_grad(g: FloatTensor<Self>) -> FloatTensor<Self> {
        let m = g.shape()[1];
        Self::float_reshape(Self::float_sum_dim(g, 0), [m].into())
    }

    /// [`FusedDense::dense`] of `x` and `w` whose value `y` is already
    /// known (`dense` of the same numbers, computed once for two graphs):
    /// `y` itself, and under autodiff the product's node, whose backward
    /// pass is `dense`'s.
    fn dense_given(x: FloatTensor<Self>, w: FloatTensor<Self>, y: FloatTensor<Self>) -> FloatTensor<Self> {
        let _ = (x, w);
        y
    }

    /// [`FusedDense::dense_bias`] whose value `y` is already known, as
    /// [`FusedDense::dense_given`].
    fn dense_bias_given(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        y: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let _ = (x, w, b);
        y
    }
}

#[cfg(feature = "ndarray")]
impl FusedDense for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl FusedDense for burn::backend::Cube {}

/// Flex: `gemm` into buffers it writes without reading (no zero fill), for
/// f32 operands read where they lie (a transpose, a slice of rows: gemm
/// takes any strides, so views are not copied first); anything else takes
/// burn's path.
impl FusedDense for Flex {
    fn dense(x: FlexTensor, w: FlexTensor) -> FlexTensor {
        if !all_f32(&[&x, &w]) {
            return Flex::float_matmul(x, w);
        }
        let (x, w) = (strided(x), strided(w));
        product(None, Matrix::of(&x), Matrix::of(&w))
    }

    fn dense_bias(x: FlexTensor, w: FlexTensor, b: FlexTensor) -> FlexTensor {
        if !all_f32(&[&x, &w, &b]) {
            let m = b.shape().num_elements();
            return Flex::float_add(Flex::float_matmul(x, w), Flex::float_reshape(b, [1, m].into()));
        }
        let (x, w, b) = (strided(x), strided(w), contiguous(b));
        product(Some(b.storage()), Matrix::of(&x), Matrix::of(&w))
    }

    fn dense_input_grad(g: FlexTensor, w: FlexTensor) -> FlexTensor {
        if !all_f32(&[&g, &w]) {
            return Flex::float_matmul(g, Flex::float_swap_dims(w, 0, 1));
        }
        let (g, w) = (strided(g), strided(w));
        product(None, Matrix::of(&g), Matrix::of(&w).transposed())
    }

    fn dense_weight_grad(x: FlexTensor, g: FlexTensor) -> FlexTensor {
        if !all_f32(&[&x, &g]) {
            return Flex::float_matmul(Flex::float_swap_dims(x, 0, 1), g);
        }
        let (x, g) = (strided(x), strided(g));
        product(None, Matrix::of(&x).transposed(), Matrix::of(&g))
    }
}

/// `t` as gemm can read it: itself when it is a 2-D view with
/// non-negative strides (gemm reads those where they lie), else a contiguous copy.
fn strided(t: FlexTensor) -> FlexTensor {
    let layout = t.layout();
    if layout.num_dims() == 2 && layout.has_positive_strides() {
        t
    } else {
        t.to_contiguous()
    }
}

/// A 2-D f32 operand as gemm reads it: the values from its first one on,
/// and how far apart its rows and its columns lie in them.
#[derive(Clone, Copy)]
struct Matrix<'a> {
    values: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: isize,
    col_stride: isize,
}

impl<'a> Matrix<'a> {
    /// A tensor that [`strided`] returned.
    fn of(t: &'a FlexTensor) -> Self {
        let layout = t.layout();
        let (rows, cols, row_stride, col_stride) = layout.as_2d_strides().expect("a 2-D operand");
        assert!(row_stride >= 0 && col_stride >= 0, "non-negative strides");
        let values = &t.storage::<f32>()[layout.start_offset()..];
        let matrix = Self {
            values,
            rows,
            cols,
            row_stride,
            col_stride,
        };
        assert!(matrix.fits(), "a view beyond its buffer");
        matrix
    }

    /// Whether every value the strides address lies in `values`.
    fn fits(&self) -> bool {
        if self.rows == 0 || self.cols == 0 {
            return true;
        }
        let last = (self.rows - 1) * self.row_stride as usize + (self.cols - 1) * self.col_stride as usize;
        last < self.values.len()
    }

    /// The transpose: the same values, rows and columns swapped.
    fn transposed(self) -> Self {
        Self {
            rows: self.cols,
            cols: self.rows,
            row_stride: self.col_stride,
            col_stride: self.row_stride,
            ..self
        }
    }
}

/// Products this large use every thread (flex's own threshold).
const PARALLEL_THRESHOLD: usize = 192 * 192 * 192;

/// `lhs rhs (+ bias)`, [lhs rows, rhs columns], into a fresh contiguous
/// tensor.
fn product(bias: Option<&[f32]>, lhs: Matrix, rhs: Matrix) -> FlexTensor {
    assert_eq!(lhs.cols, rhs.rows, "the operands' inner dimensions differ");
    let (rows, cols, depth) = (lhs.rows, rhs.cols, lhs.cols);
    let len = rows * cols;
    let mut out: Vec<f32> = Vec::with_capacity(len);
    if let Some(bias) = bias {
        assert_eq!(bias.len(), cols, "one bias per output");
        for _ in 0..rows {
            out.extend_from_slice(bias);
        }
    }
    let parallelism = if rows.saturating_mul(cols).saturating_mul(depth) >= PARALLEL_THRESHOLD {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: `out` has room for rows x cols values, written row-major
    // (row stride cols, column stride 1); with `read_dst` false gemm
    // writes every one of them without reading any (dst = lhs rhs), with
    // it true (the bias rows, all initialised above) it adds to them. The
    // operands' strides address only values inside their slices
    // (`Matrix::of` checked the last one, and no stride is negative).
    // The length is set only after every value is written.
    unsafe {
        gemm::gemm(
            rows,
            cols,
            depth,
            out.as_mut_ptr(),
            1,
            cols as isize,
            bias.is_some(),
            lhs.values.as_ptr(),
            lhs.col_stride,
            lhs.row_stride,
            rhs.values.as_ptr(),
            rhs.col_stride,
            rhs.row_stride,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
        out.set_len(len);
    }
    f32_tensor(out, [rows, cols])
}

#[derive(Debug)]
struct LinearBackward;

impl<B: Backend + FusedDense> Backward<B, 2> for LinearBackward {
    /// x, w.
    type State = [FloatTensor<B>; 2];

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w] = ops.parents.map(|p| p.map(|node| node.id));
        let grad = grads.consume::<B>(&ops.node);
        let [x, w] = ops.state;
        if let Some(id) = node_w {
            grads.register::<B>(id, B::dense_weight_grad(x, grad.clone()));
        }
        if let Some(id) = node_x {
            grads.register::<B>(id, B::dense_input_grad(grad, w));
        }
    }
}

#[derive(Debug)]
struct LinearBiasBackward;

impl<B: Backend + FusedDense> Backward<B, 3> for LinearBiasBackward {
    /// x, w.
    type State = [FloatTensor<B>; 2];

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_w, node_b] = ops.parents.map(|p| p.map(|node| node.id));
        let grad = grads.consume::<B>(&ops.node);
        let [x, w] = ops.state;
        if let Some(id) = node_b {
            grads.register::<B>(id, B::dense_bias_grad(grad.clone()));
        }
        if let Some(id) = node_w {
            grads.register::<B>(id, B::dense_weight_grad(x, grad.clone()));
        }
        if let Some(id) = node_x {
            grads.register::<B>(id, B::dense_input_grad(grad, w));
        }
    }
}

/// `x W`, its value from `value(x, W)`, recorded in x's and W's graph
/// with the layer's backward pass (which saves x and W).
fn record_linear<B: Backend + FusedDense, C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<B, C>>,
    w: FloatTensor<Autodiff<B, C>>,
    value: impl FnOnce(FloatTensor<B>, FloatTensor<B>) -> FloatTensor<B>,
) -> FloatTensor<Autodiff<B, C>> {
    let ((x, x_node), (w, w_node)) = (x.into_parts(), w.into_parts());
    match LinearBackward.prepare::<C>([x_node, w_node]).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let y = value(x.clone(), w.clone());
            prep.finish([x, w], y)
        }
        OpsKind::UnTracked(prep) => prep.finish(value(x, w)),
    }
}

/// `x W + b`, as `record_linear` records `x W`: `value` gets x, W and b.
fn record_linear_bias<B: Backend + FusedDense, C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<B, C>>,
    w: FloatTensor<Autodiff<B, C>>,
    b: FloatTensor<Autodiff<B, C>>,
    value: impl FnOnce(FloatTensor<B>, FloatTensor<B>, FloatTensor<B>) -> FloatTensor<B>,
) -> FloatTensor<Autodiff<B, C>> {
    let ((x, x_node), (w, w_node), (b, b_node)) = (x.into_parts(), w.into_parts(), b.into_parts());
    match LinearBiasBackward
        .prepare::<C>([x_node, w_node, b_node])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => {
            let y = value(x.clone(), w.clone(), b);
            prep.finish([x, w], y)
        }
        OpsKind::UnTracked(prep) => prep.finish(value(x, w, b)),
    }
}

impl<B: Backend + FusedDense, C: CheckpointStrategy> FusedDense for Autodiff<B, C> {
    fn dense(x: FloatTensor<Self>, w: FloatTensor<Self>) -> FloatTensor<Self> {
        record_linear::<B, C>(x, w, B::dense)
    }

    fn dense_bias(x: FloatTensor<Self>, w: FloatTensor<Self>, b: FloatTensor<Self>) -> FloatTensor<Self> {
        record_linear_bias::<B, C>(x, w, b, B::dense_bias)
    }

    // The value is a constant of this graph: its own node, if any, is not
    // a parent.
    fn dense_given(x: FloatTensor<Self>, w: FloatTensor<Self>, y: FloatTensor<Self>) -> FloatTensor<Self> {
        record_linear::<B, C>(x, w, |_, _| y.into_primitive())
    }

    fn dense_bias_given(
        x: FloatTensor<Self>,
        w: FloatTensor<Self>,
        b: FloatTensor<Self>,
        y: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        record_linear_bias::<B, C>(x, w, b, |_, _, _| y.into_primitive())
    }
}

#[cfg(test)]
mod tests;
