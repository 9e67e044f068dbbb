//! A picture's patches as the rows of a matrix (im2col) and back (col2im),
//! for delaylab's convolutions as matrix products
//! (`delaylab::model::patches`).
//!
//! A picture is `[height, width, channels]`, channels last, row-major. A
//! square kernel of side `k` slides over it with stride `s` after `p` zeros
//! are added on every side. For output position `(i, j)` and kernel offset
//! `(a, b)`, the patch reads pixel `(s i + a - p, s j + b - p)` (zero where
//! that falls in the padding). [`im2col`] writes one row per output
//! position, `i` major, holding the kernel's `k x k` pixels, `a` major,
//! each pixel's channels contiguous: a row is `k k c` numbers. A
//! convolution is then that matrix times the kernel as a `[k k c, out]`
//! matrix.
//!
//! [`col2im`] is the adjoint: it adds every row's numbers back onto the
//! pixels they were read from (dropping those that fall in the padding).
//! So it is the gradient of [`im2col`], and the reverse: a transposed
//! convolution is `col2im` of the input times the kernel.

use std::mem::MaybeUninit;

/// The geometry of a square kernel's sliding window.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Patches {
    pub kernel: usize,
    pub stride: usize,
    pub padding: usize,
}

impl Patches {
    /// Output positions along an axis of `size` pixels (0 where the kernel
    /// does not fit even once).
    pub fn positions(&self, size: usize) -> usize {
        let padded = size + 2 * self.padding;
        if padded < self.kernel || self.stride == 0 {
            0
        } else {
            (padded - self.kernel) / self.stride + 1
        }
    }

    /// Numbers in one row of the patch matrix for `channels` channels.
    pub fn row_len(&self, channels: usize) -> usize {
        self.kernel * self.kernel * channels
    }

    /// Numbers in the patch matrix of one `[height, width, channels]`
    /// picture.
    pub fn len(&self, [height, width, channels]: [usize; 3]) -> usize {
        self.positions(height) * self.positions(width) * self.row_len(channels)
    }

    /// The first kernel column `j s - p` of output column `j`, and the
    /// range of kernel offsets `b` whose pixel lies inside `0..size`.
    fn window(&self, j: usize, size: usize) -> (isize, std::ops::Range<usize>) {
        let first = (j * self.stride) as isize - self.padding as isize;
        let from = (-first).clamp(0, self.kernel as isize) as usize;
        let to = (size as isize - first).clamp(0, self.kernel as isize) as usize;
        (first, from..to.max(from))
    }
}

/// The patch matrix of one picture `image` `[h, w, c]` into `out` (exactly
/// [`Patches::len`] numbers, every one written).
pub fn im2col(image: &[f32], [h, w, c]: [usize; 3], geometry: Patches, out: &mut [MaybeUninit<f32>]) {
    assert_eq!(image.len(), h * w * c, "im2col: picture of {h} x {w} x {c}");
    assert_eq!(out.len(), geometry.len([h, w, c]), "im2col: patch matrix size");
    let (k, wo) = (geometry.kernel, geometry.positions(w));
    let row_len = geometry.row_len(c);
    if row_len == 0 {
        return;
    }
    for (position, row) in out.chunks_exact_mut(row_len).enumerate() {
        let (i, j) = (position / wo, position % wo);
        let (first_col, span) = geometry.window(j, w);
        let (first_row, rows) = geometry.window(i, h);
        for (a, kernel_row) in row.chunks_exact_mut(k * c).enumerate() {
            if !rows.contains(&a) {
                kernel_row.iter_mut().for_each(|v| {
                    v.write(0.0);
                });
                continue;
            }
            let y = (first_row + a as isize) as usize;
            // Zeros left of the picture, the pixels inside (contiguous in
            // a row-major, channels-last picture), zeros right of it.
            let (left, rest) = kernel_row.split_at_mut(span.start * c);
            let (inside, right) = rest.split_at_mut(span.len() * c);
            left.iter_mut().chain(right.iter_mut()).for_each(|v| {
                v.write(0.0);
            });
            let x = (first_col + span.start as isize) as usize;
            let from = (y * w + x) * c;
            for (v, &pixel) in inside.iter_mut().zip(&image[from..from + span.len() * c]) {
                v.write(pixel);
            }
        }
    }
}

/// Adds the patch matrix `cols` (exactly [`Patches::len`] numbers) back
/// onto the picture `image` `[h, w, c]`: each number to the pixel
/// [`im2col`] read it from.
pub fn col2im(cols: &[f32], [h, w, c]: [usize; 3], geometry: Patches, image: &mut [f32]) {
    assert_eq!(image.len(), h * w * c, "col2im: picture of {h} x {w} x {c}");
    assert_eq!(cols.len(), geometry.len([h, w, c]), "col2im: patch matrix size");
    let (k, wo) = (geometry.kernel, geometry.positions(w));
    let row_len = geometry.row_len(c);
    if row_len == 0 {
        return;
    }
    for (position, row) in cols.chunks_exact(row_len).enumerate() {
        let (i, j) = (position / wo, position % wo);
        let (first_col, span) = geometry.window(j, w);
        let (first_row, rows) = geometry.window(i, h);
        for a in rows {
            let y = (first_row + a as isize) as usize;
            let x = (first_col + span.start as isize) as usize;
            let from = (y * w + x) * c;
            let inside = &row[(a * k + span.start) * c..(a * k + span.end) * c];
            for (pixel, &v) in image[from..from + inside.len()].iter_mut().zip(inside) {
                *pixel += v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GEOMETRY: Patches = Patches {
        kernel: 4,
        stride: 2,
        padding: 1,
    };

    fn patches(image: &[f32], dims: [usize; 3], geometry: Patches) -> Vec<f32> {
        let mut out = vec![MaybeUninit::new(f32::NAN); geometry.len(dims)];
        im2col(image, dims, geometry, &mut out);
        // SAFETY: every element was initialised (to NaN, then by im2col).
        out.into_iter().map(|v| unsafe { v.assume_init() }).collect()
    }

    /// Deterministic numbers in -1..1 without a random number crate.
    fn numbers(n: usize, seed: u32) -> Vec<f32> {
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(1);
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                (state as f32 / u32::MAX as f32) * 2.0 - 1.0
            })
            .collect()
    }

    #[test]
    fn positions_follow_the_convolution_formula() {
        assert_eq!(GEOMETRY.positions(64), 32);
        assert_eq!(GEOMETRY.positions(4), 2);
        assert_eq!(GEOMETRY.positions(5), 2);
        assert_eq!(
            Patches {
                kernel: 3,
                stride: 1,
                padding: 0
            }
            .positions(2),
            0
        );
        assert_eq!(
            Patches {
                kernel: 3,
                stride: 1,
                padding: 1
            }
            .positions(5),
            5
        );
    }

    /// A 4 x 4 picture of one channel whose pixel values are their indices,
    /// by hand: the first output position's patch is the top-left 3 x 3
    /// pixels behind a row and a column of zeros.
    #[test]
    fn im2col_reads_the_pixels_under_the_kernel() {
        let image: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let cols = patches(&image, [4, 4, 1], GEOMETRY);
        assert_eq!(cols.len(), 4 * 16);
        #[rustfmt::skip]
        let first = [
            0.0, 0.0, 0.0, 0.0,
            0.0, 0.0, 1.0, 2.0,
            0.0, 4.0, 5.0, 6.0,
            0.0, 8.0, 9.0, 10.0,
        ];
        assert_eq!(&cols[..16], &first);
        // Position (1, 1): pixels (1..5, 1..5), the last row and column
        // in the padding.
        #[rustfmt::skip]
        let last = [
            5.0, 6.0, 7.0, 0.0,
            9.0, 10.0, 11.0, 0.0,
            13.0, 14.0, 15.0, 0.0,
            0.0, 0.0, 0.0, 0.0,
        ];
        assert_eq!(&cols[48..], &last);
    }

    /// Channels stay together: pixel (y, x)'s c numbers sit side by side.
    #[test]
    fn im2col_keeps_a_pixels_channels_together() {
        let (h, w, c) = (2, 2, 3);
        let image: Vec<f32> = (0..h * w * c).map(|v| v as f32).collect();
        let geometry = Patches {
            kernel: 2,
            stride: 1,
            padding: 0,
        };
        assert_eq!(patches(&image, [h, w, c], geometry), image);
    }

    /// `<im2col(x), y> = <x, col2im(y)>` for random x and y: col2im is
    /// im2col's adjoint (so its gradient), over geometries with padding,
    /// strides that skip pixels, and pictures the kernel does not tile.
    #[test]
    fn col2im_is_the_adjoint_of_im2col() {
        let cases = [
            ([8, 8, 3], GEOMETRY),
            ([7, 5, 2], GEOMETRY),
            (
                [6, 9, 4],
                Patches {
                    kernel: 3,
                    stride: 1,
                    padding: 1,
                },
            ),
            (
                [9, 9, 1],
                Patches {
                    kernel: 2,
                    stride: 3,
                    padding: 0,
                },
            ),
            (
                [3, 3, 5],
                Patches {
                    kernel: 5,
                    stride: 2,
                    padding: 2,
                },
            ),
        ];
        for (seed, (dims, geometry)) in cases.into_iter().enumerate() {
            let [h, w, c] = dims;
            let x = numbers(h * w * c, seed as u32);
            let y = numbers(geometry.len(dims), 100 + seed as u32);
            let cols = patches(&x, dims, geometry);
            let mut back = vec![0.0; h * w * c];
            col2im(&y, dims, geometry, &mut back);
            let lhs: f64 = cols.iter().zip(&y).map(|(a, b)| (a * b) as f64).sum();
            let rhs: f64 = x.iter().zip(&back).map(|(a, b)| (a * b) as f64).sum();
            assert!(
                (lhs - rhs).abs() <= 1e-4 * (1.0 + lhs.abs()),
                "{dims:?} {geometry:?}: {lhs} against {rhs}"
            );
            assert!(cols.iter().all(|v| v.is_finite()), "{dims:?}: an unwritten number");
        }
    }

    /// col2im adds to what the picture holds.
    #[test]
    fn col2im_adds() {
        let geometry = Patches {
            kernel: 1,
            stride: 1,
            padding: 0,
        };
        let mut image = vec![1.0; 4];
        col2im(&[1.0, 2.0, 3.0, 4.0], [2, 2, 1], geometry, &mut image);
        assert_eq!(image, [2.0, 3.0, 4.0, 5.0]);
    }
}
