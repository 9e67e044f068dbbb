//! The RSSM's small per-step operations: drawing a categorical latent from
//! uniform numbers, and the scale that clips imagined actions.

use std::mem::MaybeUninit;

use super::{check_output, rows_of};

/// For each row of `row` probabilities and its uniform draw `u`: the
/// one-hot of the first class whose running sum (from the first class, in
/// order, as burn's `cumsum` adds) exceeds `u`, or of the last class when
/// rounding leaves the total at or below `u`. Each output is
/// `one_hot + (p - p)`, so a NaN probability stays NaN, as it did when this
/// was composed of tensor operations. Writes every number of `out`.
pub fn one_hot_sample_rows(probs: &[f32], uniform: &[f32], out: &mut [MaybeUninit<f32>], row: usize) {
    let rows = rows_of(probs.len(), row);
    assert_eq!(uniform.len(), rows, "one uniform draw per row");
    check_output(out, probs.len());
    for ((p, &u), o) in probs.chunks_exact(row).zip(uniform).zip(out.chunks_exact_mut(row)) {
        let mut sum = 0.0f32;
        let mut index = row - 1;
        for (k, &pk) in p.iter().enumerate() {
            sum += pk;
            if sum > u {
                index = k;
                break;
            }
        }
        for (k, (o, &pk)) in o.iter_mut().zip(p).enumerate() {
            // `pk - pk` is 0, or NaN for a NaN probability (on purpose).
            #[allow(clippy::eq_op)]
            {
                o.write(f32::from(u8::from(k == index)) + (pk - pk));
            }
        }
    }
}

dispatch! {
    /// `out = 1 / max(1, |a|)`: the factor that brings an action inside
    /// [-1, 1] (1 where it is inside already).
    fn action_scale(a: &[f32], out: &mut [MaybeUninit<f32>]) {
        check_output(out, a.len());
        for (o, &a) in out.iter_mut().zip(a) {
            o.write(1.0 / a.abs().max(1.0));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::buffers::{nans, read};
    use super::*;

    #[test]
    fn a_draw_picks_the_first_class_whose_running_sum_exceeds_it() {
        let probs = [0.2, 0.3, 0.5, 0.25, 0.25, 0.5];
        let mut out = nans(6);
        one_hot_sample_rows(&probs, &[0.5, 0.0], &mut out, 3);
        // 0.2 + 0.3 = 0.5 is not above 0.5: the third class; 0.25 > 0.
        assert_eq!(read(&out), [0.0, 0.0, 1.0, 1.0, 0.0, 0.0]);
        // A total that rounds below the draw takes the last class.
        let mut out = nans(3);
        one_hot_sample_rows(&[0.3, 0.3, 0.3], &[0.95], &mut out, 3);
        assert_eq!(read(&out), [0.0, 0.0, 1.0]);
    }

    #[test]
    fn the_scale_clips_only_actions_outside_the_bounds() {
        let mut out = nans(5);
        action_scale(&[0.5, -1.0, 2.0, -4.0, 0.0], &mut out);
        assert_eq!(read(&out), [1.0, 1.0, 0.5, 0.25, 1.0]);
    }
}
