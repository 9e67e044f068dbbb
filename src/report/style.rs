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
