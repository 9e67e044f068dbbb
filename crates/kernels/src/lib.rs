//! Vectorised math on f32 slices for delaylab's fused operations: the
//! activations (`delaylab::model::activation`), LayerNorm with SiLU or the
//! GRU's gates (`norm`, for `delaylab::model::norm`) and the latents'
//! samples (`latent`, for `delaylab::model::latent_ops`); and the copies
//! that turn a convolution into one matrix product (`patches`, for
//! `delaylab::model::patches`).
//!
//! Each loop body is plain arithmetic on one element, which the compiler
//! vectorises; `dispatch!` compiles it once per instruction set (AVX-512,
//! AVX2 with FMA, the baseline) and picks the widest the CPU has. A crate of
//! its own so that debug builds (the tests) optimise it like the other
//! dependencies: unoptimised, these loops made a debug training step several
//! times slower than burn's scalar code.

// A kernel takes each of its inputs and outputs as a slice of its own.
#![allow(clippy::too_many_arguments)]

use std::mem::MaybeUninit;

/// A kernel's outputs are uninitialised slices (`&mut [MaybeUninit<f32>]`)
/// that it writes in full, each number once, unless its documentation
/// says it adds to an output (the gradients of a norm's scale and shift):
/// so a caller's fresh buffer needs no zero fill first, which on the tiny
/// model was a tenth of an update (docs/performance.md). This is the view
/// of such an output as numbers, for a kernel that reads back what it
/// wrote.
///
/// # Safety
/// Every element of `out` has been written.
#[inline(always)]
unsafe fn written(out: &mut [MaybeUninit<f32>]) -> &mut [f32] {
    // SAFETY: `MaybeUninit<f32>` has the layout of `f32`, and the caller
    // has initialised every element.
    unsafe { &mut *(out as *mut [MaybeUninit<f32>] as *mut [f32]) }
}

/// How many rows of `row` numbers `len` numbers are; panics unless whole
/// rows (a kernel that writes its outputs row by row writes all of them
/// only then).
#[inline(always)]
fn rows_of(len: usize, row: usize) -> usize {
    assert!(
        row > 0 && len.is_multiple_of(row),
        "{len} numbers are not whole rows of {row}"
    );
    len / row
}

/// Panics unless an output has the size its kernel writes in full.
#[inline(always)]
fn check_output(out: &[MaybeUninit<f32>], len: usize) {
    assert_eq!(
        out.len(),
        len,
        "an output of {} numbers where {len} are written",
        out.len()
    );
}

/// `exp(x)` within a few ulp where the result is a normal float up to
/// 2^127; 0 below (no subnormals), infinity above (x > 88.376, where
/// `f32::MAX` would allow up to 88.72: the activations never care).
/// Cody-Waite reduction `x = n ln 2 + r`, |r| <= ln 2 / 2, Cephes' degree-6
/// polynomial for `exp(r)`, and `2^n` built in the exponent bits.
#[inline(always)]
fn exp(x: f32) -> f32 {
    // 1.5 * 2^23: adding it rounds to an integer, which then sits in the
    // low mantissa bits, without a call to `round`.
    const ROUND: f32 = 12_582_912.0;
    const LN2_HIGH: f32 = 0.693_359_4;
    const LN2_LOW: f32 = -2.121_944_4e-4;
    // ln of the smallest normal float and of 2^127.5 (n stays <= 127).
    const LOWEST: f32 = -87.336_55;
    const HIGHEST: f32 = 88.376_26;
    let clamped = x.clamp(LOWEST, HIGHEST);
    let shifted = clamped * std::f32::consts::LOG2_E + ROUND;
    let n = shifted - ROUND;
    let r = clamped - n * LN2_HIGH - n * LN2_LOW;
    let mut p = 1.987_569_2e-4_f32;
    p = p * r + 1.398_2e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let exp_r = p * r * r + r + 1.0;
    // The rounded n, biased by 127, shifted into the exponent: 2^n.
    let two_to_n = f32::from_bits(shifted.to_bits().wrapping_sub(0x4B40_0000 - 127) << 23);
    let y = exp_r * two_to_n;
    // NaN fails both tests and stays NaN.
    if x < LOWEST {
        0.0
    } else if x > HIGHEST {
        f32::INFINITY
    } else {
        y
    }
}

#[inline(always)]
fn sigmoid_of(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

macro_rules! dispatch {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) $body:block) => {
        $(#[$doc])*
        pub fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn portable($($arg: $ty),*) $body

            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f")]
                fn avx512($($arg: $ty),*) {
                    portable($($arg),*)
                }
                #[target_feature(enable = "avx2,fma")]
                fn avx2($($arg: $ty),*) {
                    portable($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has the features the function was compiled for.
                    return unsafe { avx512($($arg),*) };
                }
                if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                    // SAFETY: as above.
                    return unsafe { avx2($($arg),*) };
                }
            }
            portable($($arg),*)
        }
    };
}

dispatch! {
    /// `out = sigmoid(x)`.
    fn sigmoid(x: &[f32], out: &mut [MaybeUninit<f32>]) {
        check_output(out, x.len());
        for (o, &x) in out.iter_mut().zip(x) {
            o.write(sigmoid_of(x));
        }
    }
}

dispatch! {
    /// `out = x sigmoid(x)`.
    fn silu(x: &[f32], out: &mut [MaybeUninit<f32>]) {
        check_output(out, x.len());
        for (o, &x) in out.iter_mut().zip(x) {
            o.write(x * sigmoid_of(x));
        }
    }
}

dispatch! {
    /// `y = x sigmoid(x)` and `s = sigmoid(x)`.
    fn silu_with_sigmoid(x: &[f32], y: &mut [MaybeUninit<f32>], s: &mut [MaybeUninit<f32>]) {
        check_output(y, x.len());
        check_output(s, x.len());
        for ((y, s), &x) in y.iter_mut().zip(s.iter_mut()).zip(x) {
            let sig = sigmoid_of(x);
            s.write(sig);
            y.write(x * sig);
        }
    }
}

dispatch! {
    /// `out = grad s (1 + x (1 - s))`, SiLU's gradient.
    fn silu_backward(x: &[f32], s: &[f32], grad: &[f32], out: &mut [MaybeUninit<f32>]) {
        assert!(s.len() == x.len() && grad.len() == x.len(), "silu_backward: inputs of different sizes");
        check_output(out, x.len());
        for (((o, &x), &s), &g) in out.iter_mut().zip(x).zip(s).zip(grad) {
            o.write(g * s * (1.0 + x * (1.0 - s)));
        }
    }
}

dispatch! {
    /// `out = tanh(x) = 1 - 2 / (exp(2x) + 1)` (absolute error ~1e-7
    /// near 0, where the ratio cancels).
    fn tanh(x: &[f32], out: &mut [MaybeUninit<f32>]) {
        check_output(out, x.len());
        for (o, &x) in out.iter_mut().zip(x) {
            o.write(1.0 - 2.0 / (exp(2.0 * x) + 1.0));
        }
    }
}

dispatch! {
    /// `out = grad (1 - y^2)`, tanh's gradient from its output.
    fn tanh_backward(y: &[f32], grad: &[f32], out: &mut [MaybeUninit<f32>]) {
        assert_eq!(grad.len(), y.len(), "tanh_backward: inputs of different sizes");
        check_output(out, y.len());
        for ((o, &y), &g) in out.iter_mut().zip(y).zip(grad) {
            o.write(g * (1.0 - y * y));
        }
    }
}

/// Lanes of the reductions below: independent partial sums, so the
/// compiler can vectorise them without reordering a single sum.
const LANES: usize = 16;

#[inline(always)]
fn max_of(row: &[f32]) -> f32 {
    let mut lanes = [f32::NEG_INFINITY; LANES];
    let chunks = row.chunks_exact(LANES);
    let tail = chunks.remainder();
    for chunk in chunks {
        for (m, &x) in lanes.iter_mut().zip(chunk) {
            *m = m.max(x);
        }
    }
    tail.iter().chain(&lanes).fold(f32::NEG_INFINITY, |m, &x| m.max(x))
}

#[inline(always)]
fn sum_of(row: &[f32]) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let chunks = row.chunks_exact(LANES);
    let tail = chunks.remainder();
    for chunk in chunks {
        for (s, &x) in lanes.iter_mut().zip(chunk) {
            *s += x;
        }
    }
    tail.iter().chain(&lanes).sum()
}

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; LANES];
    let (a_chunks, b_chunks) = (a.chunks_exact(LANES), b.chunks_exact(LANES));
    let tail: f32 = a_chunks
        .remainder()
        .iter()
        .zip(b_chunks.remainder())
        .map(|(x, y)| x * y)
        .sum();
    for (ca, cb) in a_chunks.zip(b_chunks) {
        for ((s, &x), &y) in lanes.iter_mut().zip(ca).zip(cb) {
            *s += x * y;
        }
    }
    tail + lanes.iter().sum::<f32>()
}

dispatch! {
    /// The softmax of each row of `row` elements.
    fn softmax_rows(x: &[f32], out: &mut [MaybeUninit<f32>], row: usize) {
        rows_of(x.len(), row);
        check_output(out, x.len());
        for (x, out) in x.chunks_exact(row).zip(out.chunks_exact_mut(row)) {
            let max = max_of(x);
            for (o, &x) in out.iter_mut().zip(x) {
                o.write(exp(x - max));
            }
            // SAFETY: the loop above wrote every number of the row.
            let out = unsafe { written(out) };
            let scale = 1.0 / sum_of(out);
            for o in out.iter_mut() {
                *o *= scale;
            }
        }
    }
}

dispatch! {
    /// The log-softmax of each row: `x - max - ln(sum(exp(x - max)))`.
    fn log_softmax_rows(x: &[f32], out: &mut [MaybeUninit<f32>], row: usize) {
        rows_of(x.len(), row);
        check_output(out, x.len());
        for (x, out) in x.chunks_exact(row).zip(out.chunks_exact_mut(row)) {
            let max = max_of(x);
            for (o, &x) in out.iter_mut().zip(x) {
                o.write(exp(x - max));
            }
            // SAFETY: the loop above wrote every number of the row.
            let out = unsafe { written(out) };
            let shift = max + sum_of(out).ln();
            for (o, &x) in out.iter_mut().zip(x) {
                *o = x - shift;
            }
        }
    }
}

dispatch! {
    /// Per row: `s (grad - sum(grad s))`.
    fn softmax_backward_rows(s: &[f32], grad: &[f32], out: &mut [MaybeUninit<f32>], row: usize) {
        rows_of(s.len(), row);
        assert_eq!(grad.len(), s.len(), "softmax_backward_rows: inputs of different sizes");
        check_output(out, s.len());
        for ((s, g), out) in s.chunks_exact(row).zip(grad.chunks_exact(row)).zip(out.chunks_exact_mut(row)) {
            let d = dot(s, g);
            for ((o, &s), &g) in out.iter_mut().zip(s).zip(g) {
                o.write(s * (g - d));
            }
        }
    }
}

dispatch! {
    /// Per row: `grad - exp(y) sum(grad)`.
    fn log_softmax_backward_rows(y: &[f32], grad: &[f32], out: &mut [MaybeUninit<f32>], row: usize) {
        rows_of(y.len(), row);
        assert_eq!(grad.len(), y.len(), "log_softmax_backward_rows: inputs of different sizes");
        check_output(out, y.len());
        for ((y, g), out) in y.chunks_exact(row).zip(grad.chunks_exact(row)).zip(out.chunks_exact_mut(row)) {
            let total = sum_of(g);
            for ((o, &y), &g) in out.iter_mut().zip(y).zip(g) {
                o.write(g - exp(y) * total);
            }
        }
    }
}

dispatch! {
    /// Per row of `x` (rows of `values.len()`): the softmax's expectation of
    /// `values`, `mean = sum(exp(x - max) v) / sum(exp(x - max))`, and the
    /// row's log-sum-exp `lse = max + ln(sum(exp(x - max)))`, from which the
    /// backward pass recomputes the probabilities.
    fn softmax_expectation_rows(
        x: &[f32],
        values: &[f32],
        mean: &mut [MaybeUninit<f32>],
        lse: &mut [MaybeUninit<f32>]
    ) {
        let row = values.len();
        let rows = rows_of(x.len(), row);
        check_output(mean, rows);
        check_output(lse, rows);
        for ((x, mean), lse) in x.chunks_exact(row).zip(mean.iter_mut()).zip(lse.iter_mut()) {
            let max = max_of(x);
            let mut total = [0.0f32; LANES];
            let mut weighted = [0.0f32; LANES];
            let (chunks, value_chunks) = (x.chunks_exact(LANES), values.chunks_exact(LANES));
            let (mut tail_total, mut tail_weighted) = (0.0f32, 0.0f32);
            for (&x, &v) in chunks.remainder().iter().zip(value_chunks.remainder()) {
                let e = exp(x - max);
                tail_total += e;
                tail_weighted += e * v;
            }
            for (c, vc) in chunks.zip(value_chunks) {
                for (((t, w), &x), &v) in total.iter_mut().zip(weighted.iter_mut()).zip(c).zip(vc) {
                    let e = exp(x - max);
                    *t += e;
                    *w += e * v;
                }
            }
            let total = tail_total + total.iter().sum::<f32>();
            let weighted = tail_weighted + weighted.iter().sum::<f32>();
            mean.write(weighted / total);
            lse.write(max + total.ln());
        }
    }
}

dispatch! {
    /// The gradient of [`softmax_expectation_rows`] for the gradients
    /// `grad` of its means: `grad p (v - mean)` with `p = exp(x - lse)`.
    fn softmax_expectation_backward_rows(
        x: &[f32],
        values: &[f32],
        mean: &[f32],
        lse: &[f32],
        grad: &[f32],
        out: &mut [MaybeUninit<f32>]
    ) {
        let row = values.len();
        let rows = rows_of(x.len(), row);
        assert!(mean.len() == rows && lse.len() == rows && grad.len() == rows, "one mean, lse and gradient per row");
        check_output(out, x.len());
        for ((((x, out), &mean), &lse), &g) in
            x.chunks_exact(row).zip(out.chunks_exact_mut(row)).zip(mean).zip(lse).zip(grad)
        {
            for ((o, &x), &v) in out.iter_mut().zip(x).zip(values) {
                o.write(g * exp(x - lse) * (v - mean));
            }
        }
    }
}

dispatch! {
    /// Per row of `row` numbers: `out = sum((pred - target)^2)`.
    fn squared_error_rows(pred: &[f32], target: &[f32], out: &mut [MaybeUninit<f32>], row: usize) {
        let rows = rows_of(pred.len(), row);
        assert_eq!(target.len(), pred.len(), "squared_error_rows: inputs of different sizes");
        check_output(out, rows);
        for ((p, t), o) in pred.chunks_exact(row).zip(target.chunks_exact(row)).zip(out.iter_mut()) {
            let mut lanes = [0.0f32; LANES];
            let (p_chunks, t_chunks) = (p.chunks_exact(LANES), t.chunks_exact(LANES));
            let tail: f32 = p_chunks
                .remainder()
                .iter()
                .zip(t_chunks.remainder())
                .map(|(p, t)| (p - t) * (p - t))
                .sum();
            for (pc, tc) in p_chunks.zip(t_chunks) {
                for ((s, &p), &t) in lanes.iter_mut().zip(pc).zip(tc) {
                    *s += (p - t) * (p - t);
                }
            }
            o.write(tail + lanes.iter().sum::<f32>());
        }
    }
}

dispatch! {
    /// The gradient of [`squared_error_rows`] for the gradients `grad` of
    /// its row sums: `out = 2 (pred - target) grad`, `grad` one per row.
    fn squared_error_backward_rows(
        pred: &[f32],
        target: &[f32],
        grad: &[f32],
        out: &mut [MaybeUninit<f32>],
        row: usize
    ) {
        let rows = rows_of(pred.len(), row);
        assert!(target.len() == pred.len() && grad.len() == rows, "squared_error_backward_rows: input sizes");
        check_output(out, pred.len());
        let ins = pred.chunks_exact(row).zip(target.chunks_exact(row)).zip(grad);
        for (((p, t), &g), o) in ins.zip(out.chunks_exact_mut(row)) {
            let twice = 2.0 * g;
            for ((o, &p), &t) in o.iter_mut().zip(p).zip(t) {
                o.write(twice * (p - t));
            }
        }
    }
}

mod latent;
mod norm;
pub mod patches;
pub use latent::{action_scale, one_hot_sample_rows};
pub use norm::{
    norm_gru_backward_rows, norm_gru_rows, norm_gru_train_rows, norm_silu_backward_rows, norm_silu_rows,
    norm_silu_train_rows,
};

/// Output buffers for the kernels' tests.
#[cfg(test)]
pub(crate) mod buffers {
    use std::mem::MaybeUninit;

    /// `n` NaNs: initialised, so [`read`] may read them after a kernel, and
    /// a number the kernel failed to write stays NaN.
    pub fn nans(n: usize) -> Vec<MaybeUninit<f32>> {
        vec![MaybeUninit::new(f32::NAN); n]
    }

    /// The numbers of a buffer made by [`nans`].
    pub fn read(buffer: &[MaybeUninit<f32>]) -> Vec<f32> {
        // SAFETY: `nans` initialised every element.
        buffer.iter().map(|v| unsafe { v.assume_init() }).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::buffers::{nans, read};
    use super::*;

    #[test]
    fn the_polynomial_exp_is_within_a_few_ulp_of_the_library_exp() {
        let mut worst = 0.0f32;
        for i in -87_300..=88_300 {
            let x = i as f32 * 1e-3;
            let relative = ((exp(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(relative);
        }
        assert!(worst < 4.0 * f32::EPSILON, "worst relative error {worst:e}");
        assert_eq!(exp(0.0), 1.0);
        assert_eq!(exp(-90.0), 0.0);
        assert_eq!(exp(89.0), f32::INFINITY);
        assert!(exp(f32::NAN).is_nan());
    }

    #[test]
    fn sigmoid_saturates_and_propagates_nan() {
        let x = [
            -1e4,
            -100.0,
            0.0,
            100.0,
            1e4,
            f32::NAN,
            f32::NEG_INFINITY,
            f32::INFINITY,
        ];
        let mut out = nans(8);
        sigmoid(&x, &mut out);
        let out = read(&out);
        assert_eq!(&out[..5], &[0.0, 0.0, 0.5, 1.0, 1.0]);
        assert!(out[5].is_nan());
        assert_eq!(&out[6..], &[0.0, 1.0]);
    }

    /// The expectation and its gradient against the definitions in f64,
    /// for rows shorter than a lane block, with a tail, and with logits
    /// far apart (where a naive exp would overflow).
    #[test]
    fn the_softmax_expectation_and_its_gradient_are_the_definitions() {
        for row in [3usize, 16, 37, 255] {
            let rows = 4;
            let values: Vec<f32> = (0..row).map(|i| -20.0 + 40.0 * i as f32 / (row - 1) as f32).collect();
            let x: Vec<f32> = (0..rows * row)
                .map(|i| ((i * 7919 % 101) as f32 - 50.0) * if i % row == 1 { 3.0 } else { 0.2 })
                .collect();
            let grad: Vec<f32> = (0..rows).map(|r| 0.5 + r as f32).collect();
            let (mut mean, mut lse, mut dx) = (nans(rows), nans(rows), nans(rows * row));
            softmax_expectation_rows(&x, &values, &mut mean, &mut lse);
            let (mean, lse) = (read(&mean), read(&lse));
            softmax_expectation_backward_rows(&x, &values, &mean, &lse, &grad, &mut dx);
            let dx = read(&dx);
            for r in 0..rows {
                let xs = &x[r * row..(r + 1) * row];
                let max = xs.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v as f64));
                let e: Vec<f64> = xs.iter().map(|&v| (v as f64 - max).exp()).collect();
                let total: f64 = e.iter().sum();
                let want_mean = e.iter().zip(&values).map(|(e, &v)| e * v as f64).sum::<f64>() / total;
                let want_lse = max + total.ln();
                assert!(
                    (mean[r] as f64 - want_mean).abs() < 1e-5 * (1.0 + want_mean.abs()),
                    "row {row}: mean {} vs {want_mean}",
                    mean[r]
                );
                assert!(
                    (lse[r] as f64 - want_lse).abs() < 1e-5 * (1.0 + want_lse.abs()),
                    "row {row}: lse {} vs {want_lse}",
                    lse[r]
                );
                for i in 0..row {
                    let p = e[i] / total;
                    let want = grad[r] as f64 * p * (values[i] as f64 - want_mean);
                    let got = dx[r * row + i] as f64;
                    assert!(
                        (got - want).abs() < 1e-5 * (1.0 + want.abs()),
                        "row {row}: dx[{i}] {got} vs {want}"
                    );
                }
            }
        }
    }

    /// The row sums of squared differences and their gradient against f64,
    /// for rows shorter than a lane block and with a tail.
    #[test]
    fn the_squared_error_and_its_gradient_are_the_definitions() {
        for row in [1usize, 5, 16, 37] {
            let rows = 3;
            let pred: Vec<f32> = (0..rows * row).map(|i| (i as f32 * 0.37).sin() * 3.0).collect();
            let target: Vec<f32> = (0..rows * row).map(|i| (i as f32 * 0.11).cos()).collect();
            let grad = [0.5, -1.0, 2.0];
            let (mut sums, mut dpred) = (nans(rows), nans(rows * row));
            squared_error_rows(&pred, &target, &mut sums, row);
            squared_error_backward_rows(&pred, &target, &grad, &mut dpred, row);
            let (sums, dpred) = (read(&sums), read(&dpred));
            for r in 0..rows {
                let span = r * row..(r + 1) * row;
                let want: f64 = pred[span.clone()]
                    .iter()
                    .zip(&target[span])
                    .map(|(&p, &t)| (p as f64 - t as f64).powi(2))
                    .sum();
                assert!(
                    (sums[r] as f64 - want).abs() < 1e-5 * (1.0 + want),
                    "row {row}: {} vs {want}",
                    sums[r]
                );
                for i in r * row..(r + 1) * row {
                    let want = 2.0 * (pred[i] as f64 - target[i] as f64) * grad[r] as f64;
                    assert!(
                        (dpred[i] as f64 - want).abs() < 1e-6 * (1.0 + want.abs()),
                        "row {row}: d[{i}]"
                    );
                }
            }
        }
    }

    #[test]
    fn the_dispatched_kernel_handles_the_tails_after_each_lane_width() {
        // Lengths that leave tails after 4, 8 and 16 lanes.
        let x: Vec<f32> = (0..37).map(|i| (i as f32 - 18.0) * 0.7).collect();
        let mut out = nans(x.len());
        silu(&x, &mut out);
        let out = read(&out);
        for (&x, &y) in x.iter().zip(&out) {
            assert!(
                (y - x / (1.0 + (-x).exp())).abs() <= 1e-6 * x.abs().max(1.0),
                "silu({x}) = {y}"
            );
        }
    }
}
