//! Every style of the report's figures: one colour per strategy and
//! baseline, the same in every figure and never shared (the Okabe-Ito
//! palette, which stays distinct under the common colour-vision
//! deficiencies, in the order of [`Strategy::ALL`]), the figures' sizes and
//! fonts, and how tick values are written.

use super::figure::ReferenceKind;
use crate::strategy::Strategy;

/// An RGB colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

/// The colours, in the order of [`Strategy::ALL`]: blue, orange, bluish
/// green, reddish purple, grey, vermillion, black.
const PALETTE: [Rgb; 7] = [
    Rgb(0x00, 0x72, 0xB2),
    Rgb(0xE6, 0x9F, 0x00),
    Rgb(0x00, 0x9E, 0x73),
    Rgb(0xCC, 0x79, 0xA7),
    Rgb(0x99, 0x99, 0x99),
    Rgb(0xD5, 0x5E, 0x00),
    Rgb(0x00, 0x00, 0x00),
];

const _: () = assert!(PALETTE.len() >= Strategy::ALL.len(), "a colour for every strategy");

/// The colour of `strategy` in every figure.
pub fn colour(strategy: Strategy) -> Rgb {
    let i = Strategy::ALL.iter().position(|&s| s == strategy).unwrap_or(0);
    PALETTE[i]
}

/// The lines of reference (random policy, undelayed agent): a dark grey
/// no strategy uses, each dashed in its own way, named in the legend.
pub const REFERENCE: Rgb = Rgb(0x55, 0x55, 0x55);

/// A line of reference's dash and gap, in pixels: the random policy's
/// short, the undelayed agent's long.
pub fn reference_dash(kind: ReferenceKind) -> (u32, u32) {
    match kind {
        ReferenceKind::Random => (3, 3),
        ReferenceKind::Undelayed => (10, 4),
    }
}

/// The shaded standard-error band: the line's colour at this opacity.
pub const BAND_OPACITY: f64 = 0.18;

/// One panel of a multi-panel figure, in pixels.
pub const PANEL: (u32, u32) = (420, 300);
/// A single-chart figure (bars, return against rho), in pixels.
pub const CHART: (u32, u32) = (760, 420);
/// The figure's title band and a row of its legend (the strategies; the
/// lines of reference below them, where it has any), in pixels.
pub const TITLE_HEIGHT: u32 = 34;
pub const LEGEND_HEIGHT: u32 = 26;
/// Panels side by side before a new row starts.
pub const MAX_COLUMNS: usize = 3;

/// Font sizes: the figure's title, a panel's title, tick and legend text.
pub const TITLE_SIZE: u32 = 20;
/// The smallest a figure's title is shrunk to, to fit its width.
pub const MIN_TITLE_SIZE: u32 = 12;
/// Pixels kept free of the title at each side.
pub const TITLE_MARGIN: u32 = 8;
pub const PANEL_TITLE_SIZE: u32 = 16;
pub const TEXT_SIZE: u32 = 14;

/// Ticks requested per axis.
pub const TICKS: usize = 5;

/// The fewest ticks a value axis (returns) shows.
pub const MIN_TICKS: usize = 5;

/// A value axis laid out by us rather than by plotters (which gave three
/// ticks, 0, 500 and 1000, for returns up to 1000): its range, widened to
/// whole steps, and its ticks.
#[derive(Clone, Debug, PartialEq)]
pub struct Axis {
    pub lo: f64,
    pub hi: f64,
    pub ticks: Vec<f64>,
    pub decimals: usize,
}

/// The axis over `lo..hi` with the largest step of 1, 2 or 5 times a power
/// of ten that still gives at least [`MIN_TICKS`] ticks; the range is
/// widened to the ticks around it (so it holds all of `lo..hi`).
pub fn axis(lo: f64, hi: f64) -> Axis {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let widest = (hi - lo) / (MIN_TICKS - 1) as f64;
    let power = 10f64.powf(widest.log10().floor());
    let step = [5.0, 2.0, 1.0, 0.5]
        .iter()
        .map(|m| m * power)
        .find(|&s| s <= widest * (1.0 + 1e-9))
        .unwrap_or(0.5 * power);
    // A bound within rounding of a tick is that tick.
    let first = (lo / step + 1e-9).floor();
    let last = (hi / step - 1e-9).ceil();
    let ticks: Vec<f64> = (0..=(last - first) as i64).map(|i| (first + i as f64) * step).collect();
    let decimals = if step >= 1.0 {
        0
    } else {
        (-(step.log10() + 1e-9).floor()) as usize
    };
    Axis {
        lo: first * step,
        hi: last * step,
        ticks,
        decimals,
    }
}

/// The decimals a tick needs on an axis spanning `span` with at most
/// about [`TICKS`] ticks at steps of 1, 2 or 5 times a power of ten (as
/// plotters places them): none where the step is 1 or more, else as many
/// as the step's first digit needs.
pub fn tick_decimals(span: f64) -> usize {
    let least = span.abs() / TICKS as f64;
    if !least.is_finite() || least <= 0.0 {
        return 0;
    }
    let power = 10f64.powf(least.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * power)
        .find(|&s| s >= least * (1.0 - 1e-9))
        .unwrap_or(10.0 * power);
    if step >= 1.0 {
        0
    } else {
        (-(step.log10() + 1e-9).floor()) as usize
    }
}

/// A tick value with `decimals` decimals, without a negative zero.
pub fn tick(value: f64, decimals: usize) -> String {
    let text = format!("{value:.decimals$}");
    if text.trim_start_matches('-').chars().all(|c| c == '0' || c == '.') {
        text.trim_start_matches('-').to_string()
    } else {
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_strategy_has_a_colour_of_its_own() {
        let colours: Vec<Rgb> = Strategy::ALL.iter().map(|&s| colour(s)).collect();
        for (i, a) in colours.iter().enumerate() {
            for b in &colours[i + 1..] {
                assert_ne!(a, b);
            }
        }
    }

    #[test]
    fn ticks_are_integers_where_the_step_is_one_or_more() {
        assert_eq!(tick_decimals(24_000.0), 0);
        // Returns up to about 1000: five ticks or more, never three.
        let a = axis(-10.0, 1050.0);
        assert!(a.ticks.len() >= MIN_TICKS, "{a:?}");
        assert_eq!(a.ticks[..3], [-200.0, 0.0, 200.0]);
        assert!(a.lo <= -10.0 && a.hi >= 1050.0, "{a:?}");
        for (lo, hi) in [
            (0.0, 1000.0),
            (-1500.0, -100.0),
            (0.0, 0.37),
            (-3.2, 7.9),
            (12.0, 13.0),
            (0.0, 1e6),
        ] {
            let a = axis(lo, hi);
            assert!((MIN_TICKS..=13).contains(&a.ticks.len()), "{lo}..{hi}: {a:?}");
            assert!(a.lo <= lo && a.hi >= hi, "{lo}..{hi}: {a:?}");
            assert_eq!(a.ticks.first(), Some(&a.lo));
            assert_eq!(a.ticks.last(), Some(&a.hi));
        }
        assert_eq!(axis(0.0, 0.37).decimals, 2);
        assert_eq!(axis(f64::NAN, 1.0).ticks.len(), 6);
        assert_eq!(tick_decimals(5.0), 0);
        // A span of 4.5 is ticked at steps of 1.
        assert_eq!(tick_decimals(4.5), 0);
        assert_eq!(tick(2000.0, tick_decimals(24_000.0)), "2000");
        assert_eq!(tick(-1250.0, 0), "-1250");
        // rho from 0 to 1: steps of 0.2.
        assert_eq!(tick_decimals(1.0), 1);
        assert_eq!(tick(0.4, 1), "0.4");
        // Normalised returns over 0.05: steps of 0.01.
        assert_eq!(tick_decimals(0.05), 2);
        assert_eq!(tick(-0.0001, 2), "0.00");
        assert_eq!(tick(-0.4, 0), "0");
    }
}
