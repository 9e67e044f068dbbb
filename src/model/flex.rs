//! What the flex implementations of the fused operations share: the
//! kernels' input and output buffers.
//!
//! A kernel of `delaylab-kernels` reads a tensor's values as one slice in
//! row-major order and writes a fresh buffer. [`contiguous`] gives the
//! first without a copy when the tensor's storage already is that slice
//! (most are: the outputs of the fused operations and of gemm), and
//! [`Output`] the second without filling it first.

use burn::backend::TensorMetadata;
use burn::tensor::{DType, Shape};
use burn_flex::{FlexTensor, Layout};
use std::mem::MaybeUninit;

/// Whether every tensor is f32 (the kernels' type).
pub(super) fn all_f32(tensors: &[&FlexTensor]) -> bool {
    tensors.iter().all(|t| t.dtype() == DType::F32)
}

/// `t` with its storage exactly its values in row-major order: `t` itself
/// when it already is (no copy, and unlike `FlexTensor::to_contiguous` no
/// clone of its layout either), else a contiguous copy (a transpose, a
/// slice, a broadcast view).
pub(super) fn contiguous(t: FlexTensor) -> FlexTensor {
    let (layout, size) = (t.layout(), t.dtype().size());
    let exact = size > 0
        && layout.is_contiguous()
        && layout.start_offset() == 0
        && t.bytes().len() == layout.num_elements() * size;
    if exact { t } else { t.to_contiguous() }
}

/// A contiguous f32 flex tensor of the given shape holding `values`.
pub(super) fn f32_tensor(values: Vec<f32>, shape: impl Into<Shape>) -> FlexTensor {
    FlexTensor::new(
        burn::tensor::Bytes::from_elems(values),
        Layout::contiguous(shape.into()),
        DType::F32,
    )
}

/// A contiguous f32 flex tensor of `like`'s shape holding `values`.
pub(super) fn f32_like(values: Vec<f32>, like: &FlexTensor) -> FlexTensor {
    f32_tensor(values, like.layout().shape().clone())
}

/// The shape of `x` with its last dimension 1 (the per-row statistics).
pub(super) fn row_shape(x: &FlexTensor) -> Shape {
    let mut dims = x.shape().to_vec();
    if let Some(last) = dims.last_mut() {
        *last = 1;
    }
    dims.into()
}

/// A zeroed f32 buffer of `n` values (for the kernels' outputs that they
/// add to: a norm's scale and shift gradients).
pub(super) fn zeros(n: usize) -> Vec<f32> {
    vec![0.0f32; n]
}

/// A fresh buffer of `len` f32s for a kernel that writes every one of them
/// (`delaylab-kernels`' outputs, each of the size the kernel checks):
/// unlike `vec![0.0; len]` not zero-filled first, a pass over memory that
/// the kernel then overwrites.
pub(super) struct Output {
    values: Vec<f32>,
    len: usize,
}

impl Output {
    pub(super) fn new(len: usize) -> Self {
        Self {
            values: Vec::with_capacity(len),
            len,
        }
    }

    /// The numbers for the kernel to write.
    pub(super) fn slots(&mut self) -> &mut [MaybeUninit<f32>] {
        &mut self.values.spare_capacity_mut()[..self.len]
    }

    /// The numbers, once the kernel has written them.
    ///
    /// # Safety
    /// Every element of [`Output::slots`] has been written.
    pub(super) unsafe fn written(mut self) -> Vec<f32> {
        // SAFETY: the capacity is at least `len` and the caller has
        // initialised the first `len` elements.
        unsafe { self.values.set_len(self.len) };
        self.values
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::TensorData;

    fn tensor(values: Vec<f32>, shape: [usize; 2]) -> FlexTensor {
        FlexTensor::from_data(TensorData::new(values, shape))
    }

    #[test]
    fn a_contiguous_tensor_is_kept_and_views_are_copied_in_order() {
        let t = tensor((0..6).map(|v| v as f32).collect(), [2, 3]);
        let kept = contiguous(t.clone());
        assert_eq!(kept.storage::<f32>().as_ptr(), t.storage::<f32>().as_ptr(), "no copy");

        // The transpose [3, 2]: the same buffer, read by columns.
        let copied = contiguous(t.transpose(0, 1));
        assert_eq!(copied.storage::<f32>(), &[0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
        // The second row alone: contiguous, but at an offset into a larger buffer.
        let row = contiguous(t.narrow(0, 1, 1));
        assert_eq!(row.storage::<f32>(), &[3.0, 4.0, 5.0]);
        // The first row: offset 0, but the buffer holds both rows.
        let first = contiguous(t.narrow(0, 0, 1));
        assert_eq!(first.storage::<f32>(), &[0.0, 1.0, 2.0]);
    }
}
