//! Convolutions as one matrix product, on pictures laid out channels last
//! ([N, H, W, C]).
//!
//! [`im2col`] turns a batch of pictures into the matrix of their patches
//! (one row per output position, the `k x k` pixels under the kernel side
//! by side: `delaylab_kernels::patches` states the layout), and
//! [`col2im`] adds such a matrix back onto pictures, its adjoint. Each is
//! one backend operation whose gradient is the other. Then
//!
//! - a convolution is `im2col(x)` times the kernel as a `[k k C, O]`
//!   matrix ([`conv2d`]), and
//! - a transposed convolution is `col2im` of `x` times the kernel as a
//!   `[C, k k O]` matrix ([`conv_transpose2d`]),
//!
//! both products through `dense::matmul`, so every gradient is a product
//! too. That replaces burn-flex's direct convolution loops (40 % of a tiny
//! pixel update, docs/performance.md) and, with activations channels last,
//! the permutes around every LayerNorm. The numbers are those of burn's
//! `Conv2d` and `ConvTranspose2d` up to the order of the sums (the tests
//! check both values and gradients against them).
//!
//! Flex runs the copies in `delaylab_kernels::patches`, one picture per
//! task on the thread pool; other backends compose burn's slices.

#![allow(deprecated)]

#[cfg(feature = "ndarray")]
use burn::backend::NdArray;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops};
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::tensor::{Slice, Tensor};
use burn_flex::FlexTensor;
use delaylab_kernels::patches as kernels;
pub use delaylab_kernels::patches::Patches;
use rayon::prelude::*;

use super::dense;
use super::flex::{all_f32, contiguous, f32_tensor};

/// `conv`'s convolution of `x` [N, H, W, C] with the geometry `geometry`
/// (its kernel must be `geometry.kernel` square; its own stride and
/// padding settings are not read): [N, Ho, Wo, O]. The layer's weight
/// keeps burn's layout [O, C, k, k], so checkpoints are unchanged.
pub fn conv2d(conv: &Conv2d, x: Tensor<4>, geometry: Patches) -> Tensor<4> {
    let [n, h, w, c] = x.dims();
    let [o, _, kh, kw] = conv.weight.dims();
    debug_assert_eq!([kh, kw], [geometry.kernel; 2], "conv2d: kernel size");
    // [O, C, a, b] -> [a, b, C, O]: rows in the patches' order.
    let kernel = conv
        .weight
        .val()
        .permute([2, 3, 1, 0])
        .reshape([geometry.row_len(c), o]);
    let mut y = dense::matmul(im2col(x, geometry), kernel);
    if let Some(bias) = &conv.bias {
        y = y + bias.val().unsqueeze_dim(0);
    }
    y.reshape([n, geometry.positions(h), geometry.positions(w), o])
}

/// `deconv`'s transposed convolution of `x` [N, H, W, C]: the pictures
/// [N, H', W', O] whose convolution with `geometry` has H x W positions,
/// H' = (H - 1) stride - 2 padding + kernel (burn's `ConvTranspose2d`
/// without output padding). Weight in burn's layout [C, O, k, k].
pub fn conv_transpose2d(deconv: &ConvTranspose2d, x: Tensor<4>, geometry: Patches) -> Tensor<4> {
    let [n, h, w, c] = x.dims();
    let [_, o, kh, kw] = deconv.weight.dims();
    debug_assert_eq!([kh, kw], [geometry.kernel; 2], "conv_transpose2d: kernel size");
    let grown = |size: usize| (size - 1) * geometry.stride + geometry.kernel - 2 * geometry.padding;
    // [C, O, a, b] -> [C, a, b, O]: columns in the patches' order.
    let kernel = deconv
        .weight
        .val()
        .permute([0, 2, 3, 1])
        .reshape([c, geometry.row_len(o)]);
    let cols = dense::matmul(x.reshape([n * h * w, c]), kernel);
    let y = col2im(cols, [n, grown(h), grown(w), o], geometry);
    match &deconv.bias {
        Some(bias) => y + bias.val().reshape([1, 1, 1, o]),
        None => y,
    }
}

/// The patch matrix of `x` [N, H, W, C]: [N Ho Wo, k k C].
pub fn im2col(x: Tensor<4>, geometry: Patches) -> Tensor<2> {
    Tensor::from_dispatch(<Dispatch as ImagePatches>::im2col(x.into_dispatch(), geometry))
}

/// The pictures [N, H, W, C] (`dims`) that a patch matrix `cols`
/// [N Ho Wo, k k C] adds up to.
pub fn col2im(cols: Tensor<2>, dims: [usize; 4], geometry: Patches) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as ImagePatches>::col2im(cols.into_dispatch(), dims, geometry))
}

/// The two operations behind [`im2col`] and [`col2im`]. The default
/// bodies compose burn's slices (any backend); flex overrides them with
/// the kernels' copies; autodiff records each as one node whose backward
/// pass is the other.
#[backend_extension(
    Flex,
    NdArray: cfg(feature = "ndarray"),
    Cube: cfg(any(feature = "cuda", feature = "wgpu")),
    Autodiff,
)]
pub trait ImagePatches: Backend {
    /// `x` [N, H, W, C] to its patch matrix [N Ho Wo, k k C].
    fn im2col(x: FloatTensor<Self>, geometry: Patches) -> FloatTensor<Self> {
        composed::im2col::<Self>(x, geometry)
    }

    /// A patch matrix [N Ho Wo, k k C] added onto zero pictures `dims`
    /// [N, H, W, C].
    fn col2im(cols: FloatTensor<Self>, dims: [usize; 4], geometry: Patches) -> FloatTensor<Self> {
        composed::col2im::<Self>(cols, dims, geometry)
    }
}

#[cfg(feature = "ndarray")]
impl ImagePatches for NdArray {}

#[cfg(any(feature = "cuda", feature = "wgpu"))]
impl ImagePatches for burn::backend::Cube {}

/// Flex: the kernels' copies, one picture per task, for f32 tensors.
impl ImagePatches for Flex {
    fn im2col(x: FlexTensor, geometry: Patches) -> FlexTensor {
        if !all_f32(&[&x]) {
            return composed::im2col::<Flex>(x, geometry);
        }
        let x = contiguous(x);
        let [n, h, w, c] = dims4(&x);
        let per_picture = geometry.len([h, w, c]);
        let rows = n * geometry.positions(h) * geometry.positions(w);
        let mut out: Vec<f32> = Vec::with_capacity(n * per_picture);
        if per_picture > 0 {
            out.spare_capacity_mut()[..n * per_picture]
                .par_chunks_mut(per_picture)
                .zip(x.storage::<f32>().par_chunks(h * w * c))
                .for_each(|(out, image)| kernels::im2col(image, [h, w, c], geometry, out));
        }
        // SAFETY: `kernels::im2col` writes every one of a picture's
        // `per_picture` numbers, and each of the n chunks was given to it.
        unsafe { out.set_len(n * per_picture) };
        f32_tensor(out, [rows, geometry.row_len(c)])
    }

    fn col2im(cols: FlexTensor, dims: [usize; 4], geometry: Patches) -> FlexTensor {
        if !all_f32(&[&cols]) {
            return composed::col2im::<Flex>(cols, dims, geometry);
        }
        let cols = contiguous(cols);
        let [n, h, w, c] = dims;
        let per_picture = geometry.len([h, w, c]);
        assert_eq!(
            cols.shape().num_elements(),
            n * per_picture,
            "col2im: a patch matrix of {:?} for pictures {dims:?}",
            cols.shape()
        );
        let mut out = vec![0.0f32; n * h * w * c];
        if per_picture > 0 && h * w * c > 0 {
            out.par_chunks_mut(h * w * c)
                .zip(cols.storage::<f32>().par_chunks(per_picture))
                .for_each(|(image, cols)| kernels::col2im(cols, [h, w, c], geometry, image));
        }
        f32_tensor(out, dims)
    }
}

fn dims4(t: &FlexTensor) -> [usize; 4] {
    let shape = t.shape();
    [shape[0], shape[1], shape[2], shape[3]]
}

impl<B: Backend + ImagePatches, C: CheckpointStrategy> ImagePatches for Autodiff<B, C> {
    fn im2col(x: FloatTensor<Self>, geometry: Patches) -> FloatTensor<Self> {
        /// Remembers the pictures' shape for col2im.
        #[derive(Debug)]
        struct Im2colBackward {
            dims: [usize; 4],
            geometry: Patches,
        }

        impl<B: Backend + ImagePatches> Backward<B, 1> for Im2colBackward {
            type State = ();

            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [node] = ops.parents.map(|p| p.map(|node| node.id));
                let grad = grads.consume::<B>(&ops.node);
                if let Some(id) = node {
                    grads.register::<B>(id, B::col2im(grad, self.dims, self.geometry));
                }
            }
        }

        let shape = x.shape();
        let dims = [shape[0], shape[1], shape[2], shape[3]];
        let (x, node) = x.into_parts();
        Im2colBackward { dims, geometry }
            .prepare::<C>([node])
            .compute_bound()
            .stateless(B::im2col(x, geometry))
    }

    fn col2im(cols: FloatTensor<Self>, dims: [usize; 4], geometry: Patches) -> FloatTensor<Self> {
        #[derive(Debug)]
        struct Col2imBackward {
            geometry: Patches,
        }

        impl<B: Backend + ImagePatches> Backward<B, 1> for Col2imBackward {
            type State = ();

            fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
                let [node] = ops.parents.map(|p| p.map(|node| node.id));
                let grad = grads.consume::<B>(&ops.node);
                if let Some(id) = node {
                    grads.register::<B>(id, B::im2col(grad, self.geometry));
                }
            }
        }

        let (cols, node) = cols.into_parts();
        Col2imBackward { geometry }
            .prepare::<C>([node])
            .compute_bound()
            .stateless(B::col2im(cols, dims, geometry))
    }
}

/// [`ImagePatches`] in burn's operations: a strided slice of the padded
/// pictures per kernel offset.
mod composed {
    use super::*;

    /// The slice of padded pictures [N, Hp, Wp, C] under kernel offset
    /// `(a, b)` at every output position: rows `a, a + s, ...` (`ho` of
    /// them), columns alike.
    fn offset(a: usize, b: usize, [n, ho, wo, c]: [usize; 4], stride: usize) -> [Slice; 4] {
        let span = |first: usize, count: usize| {
            Slice::new(
                first as isize,
                Some((first + (count - 1) * stride + 1) as isize),
                stride as isize,
            )
        };
        [Slice::from(0..n), span(a, ho), span(b, wo), Slice::from(0..c)]
    }

    /// The pictures [N, H, W, C] inside padded ones (`p` zeros each side).
    fn inside([n, h, w, c]: [usize; 4], p: usize) -> [Slice; 4] {
        [
            Slice::from(0..n),
            Slice::from(p..p + h),
            Slice::from(p..p + w),
            Slice::from(0..c),
        ]
    }

    pub fn im2col<B: Backend>(x: FloatTensor<B>, g: Patches) -> FloatTensor<B> {
        let shape = x.shape();
        let [n, h, w, c] = [shape[0], shape[1], shape[2], shape[3]];
        let (ho, wo, p) = (g.positions(h), g.positions(w), g.padding);
        let (device, dtype) = (x.device(), x.dtype().into());
        if ho == 0 || wo == 0 {
            return B::float_zeros([0, g.row_len(c)].into(), &device, dtype);
        }
        let padded = B::float_zeros([n, h + 2 * p, w + 2 * p, c].into(), &device, dtype);
        let padded = B::float_slice_assign(padded, &inside([n, h, w, c], p), x);
        let parts = (0..g.kernel * g.kernel)
            .map(|ab| {
                let part = B::float_slice(
                    padded.clone(),
                    &offset(ab / g.kernel, ab % g.kernel, [n, ho, wo, c], g.stride),
                );
                B::float_reshape(part, [n, ho, wo, 1, c].into())
            })
            .collect();
        B::float_reshape(B::float_cat(parts, 3), [n * ho * wo, g.row_len(c)].into())
    }

    pub fn col2im<B: Backend>(cols: FloatTensor<B>, [n, h, w, c]: [usize; 4], g: Patches) -> FloatTensor<B> {
        let (ho, wo, p, kk) = (g.positions(h), g.positions(w), g.padding, g.kernel * g.kernel);
        let (device, dtype) = (cols.device(), cols.dtype().into());
        if ho == 0 || wo == 0 {
            return B::float_zeros([n, h, w, c].into(), &device, dtype);
        }
        let cols = B::float_reshape(cols, [n, ho, wo, kk, c].into());
        let mut padded = B::float_zeros([n, h + 2 * p, w + 2 * p, c].into(), &device, dtype);
        for ab in 0..kk {
            let which = [
                Slice::from(0..n),
                Slice::from(0..ho),
                Slice::from(0..wo),
                Slice::from(ab..ab + 1),
                Slice::from(0..c),
            ];
            let part = B::float_reshape(B::float_slice(cols.clone(), &which), [n, ho, wo, c].into());
            let at = offset(ab / g.kernel, ab % g.kernel, [n, ho, wo, c], g.stride);
            let sum = B::float_add(B::float_slice(padded.clone(), &at), part);
            padded = B::float_slice_assign(padded, &at, sum);
        }
        B::float_slice(padded, &inside([n, h, w, c], p))
    }
}

#[cfg(test)]
mod tests;
