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
    fn sigmoid(x: &[f32], out: &mut [f32]) {
        for (o, &x) in out.iter_mut().zip(x) {
            *o = sigmoid_of(x);
        }
    }
}

dispatch! {
    /// `out = x sigmoid(x)`.
    fn silu(x: &[f32], out: &mut [f32]) {
        for (o, &x) in out.iter_mut().zip(x) {
            *o = x * sigmoid_of(x);
        }
    }
}

dispatch! {
    /// `y = x sigmoid(x)` and `s = sigmoid(x)`.
    fn silu_with_sigmoid(x: &[f32], y: &mut [f32], s: &mut [f32]) {
        for ((y, s), &x) in y.iter_mut().zip(s.iter_mut()).zip(x) {
            let sig = sigmoid_of(x);
            *s = sig;
            *y = x * sig;
        }
    }
}

dispatch! {
    /// `out = grad s (1 + x (1 - s))`, SiLU's gradient.
    fn silu_backward(x: &[f32], s: &[f32], grad: &[f32], out: &mut [f32]) {
        for (((o, &x), &s), &g) in out.iter_mut().zip(x).zip(s).zip(grad) {
            *o = g * s * (1.0 + x * (1.0 - s));
        }
    }
}

dispatch! {
    /// `out = tanh(x) = 1 - 2 / (exp(2x) + 1)` (absolute error ~1e-7
    /// near 0, where the ratio cancels).
    fn tanh(x: &[f32], out: &mut [f32]) {
        for (o, &x) in out.iter_mut().zip(x) {
            *o = 1.0 - 2.0 / (exp(2.0 * x) + 1.0);
        }
    }
}

dispatch! {
    /// `out = grad (1 - y^2)`, tanh's gradient from its output.
    fn tanh_backward(y: &[f32], grad: &[f32], out: &mut [f32]) {
        for ((o, &y), &g) in out.iter_mut().zip(y).zip(grad) {
            *o = g * (1.0 - y * y);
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
    fn softmax_rows(x: &[f32], out: &mut [f32], row: usize) {
        for (x, out) in x.chunks_exact(row).zip(out.chunks_exact_mut(row)) {
            let max = max_of(x);
            for (o, &x) in out.iter_mut().zip(x) {
                *o = exp(x - max);
            }
            let scale = 1.0 / sum_of(out);
            for o in out.iter_mut() {
                *o *= scale;
            }
        }
    }
}

dispatch! {
    /// The log-softmax of each row: `x - max - ln(sum(exp(x - max)))`.
    fn log_softmax_rows(x: &[f32], out: &mut [f32], row: usize) {
        for (x, out) in x.chunks_exact(row).zip(out.chunks_exact_mut(row)) {
            let max = max_of(x);
            for (o, &x) in out.iter_mut().zip(x) {
                *o = exp(x - max);
            }
            let shift = max + sum_of(out).ln();
            for (o, &x) in out.iter_mut().zip(x) {
                *o = x - shift;
            }
        }
    }
}

dispatch! {
    /// Per row: `s (grad - sum(grad s))`.
    fn softmax_backward_rows(s: &[f32], grad: &[f32], out: &mut [f32], row: usize) {
        for ((s, g), out) in s.chunks_exact(row).zip(grad.chunks_exact(row)).zip(out.chunks_exact_mut(row)) {
            let d = dot(s, g);
            for ((o, &s), &g) in out.iter_mut().zip(s).zip(g) {
                *o = s * (g - d);
            }
        }
    }
}

dispatch! {
    /// Per row: `grad - exp(y) sum(grad)`.
    fn log_softmax_backward_rows(y: &[f32], grad: &[f32], out: &mut [f32], row: usize) {
        for ((y, g), out) in y.chunks_exact(row).zip(grad.chunks_exact(row)).zip(out.chunks_exact_mut(row)) {
            let total = sum_of(g);
            for ((o, &y), &g) in out.iter_mut().zip(y).zip(g) {
                *o = g - exp(y) * total;
            }
        }
    }
}

dispatch! {
    /// Per row of `x` (rows of `values.len()`): the softmax's expectation of
    /// `values`, `mean = sum(exp(x - max) v) / sum(exp(x - max))`, and the
    /// row's log-sum-exp `lse = max + ln(sum(exp(x - max)))`, from which the
    /// backward pass recomputes the probabilities.
    fn softmax_expectation_rows(x: &[f32], values: &[f32], mean: &mut [f32], lse: &mut [f32]) {
        let row = values.len();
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
            *mean = weighted / total;
            *lse = max + total.ln();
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
        out: &mut [f32]
    ) {
        let row = values.len();
        for ((((x, out), &mean), &lse), &g) in
            x.chunks_exact(row).zip(out.chunks_exact_mut(row)).zip(mean).zip(lse).zip(grad)
        {
            for ((o, &x), &v) in out.iter_mut().zip(x).zip(values) {
                *o = g * exp(x - lse) * (v - mean);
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

#[cfg(test)]
mod tests {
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
        let mut out = [0.0; 8];
        sigmoid(&x, &mut out);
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
            let (mut mean, mut lse, mut dx) = (vec![0.0; rows], vec![0.0; rows], vec![0.0; rows * row]);
            softmax_expectation_rows(&x, &values, &mut mean, &mut lse);
            softmax_expectation_backward_rows(&x, &values, &mean, &lse, &grad, &mut dx);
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

    #[test]
    fn the_dispatched_kernel_handles_the_tails_after_each_lane_width() {
        // Lengths that leave tails after 4, 8 and 16 lanes.
        let x: Vec<f32> = (0..37).map(|i| (i as f32 - 18.0) * 0.7).collect();
        let mut out = vec![0.0; x.len()];
        silu(&x, &mut out);
        for (&x, &y) in x.iter().zip(&out) {
            assert!(
                (y - x / (1.0 + (-x).exp())).abs() <= 1e-6 * x.abs().max(1.0),
                "silu({x}) = {y}"
            );
        }
    }
}
