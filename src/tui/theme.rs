//! Every colour and style the screens use, by what it means. Change the
//! look here; the screens name a role, never a colour.

use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;

use crate::session::JobState;

/// What is selected or current: the tab, the strategy acted with, a key in
/// the help, a running session.
pub const ACCENT: Color = Color::Yellow;
/// The loaded checkpoint, and this episode's curve.
pub const INFO: Color = Color::Cyan;
/// What is absent or unavailable, and the "now" marker.
pub const MUTED: Color = Color::DarkGray;
/// An error.
pub const ERROR: Color = Color::Red;
/// A message that is not an error.
pub const MESSAGE: Color = Color::Gray;
/// The truth: true observations, finished sessions, evaluation returns.
pub const TRUTH: Color = Color::Green;
/// The world model's imagination, and its losses.
pub const IMAGINED: Color = Color::Magenta;
/// A progress gauge.
pub const PROGRESS: Color = Color::Blue;
/// The body's outline.
pub const BODY: Color = Color::White;
/// No colour of its own (the frame the agent sees).
pub const PLAIN: Color = Color::Reset;

/// The glyphs of the curves, so that they differ without colour
/// (`NO_COLOR`, a monochrome terminal, a printout): the imagination in
/// dots, the truth in Braille's fine line.
pub const IMAGINED_MARKER: Marker = Marker::Dot;
pub const TRUTH_MARKER: Marker = Marker::Braille;
/// Their samples in legends, in the same glyphs.
pub const IMAGINED_GLYPH: &str = "••";
pub const TRUTH_GLYPH: &str = "⠒⠒";

/// No colours at all (the `NO_COLOR` convention, no-color.org): every
/// style keeps its modifiers (bold, struck out, reversed) and the curves
/// their glyphs, so nothing is told by colour alone. Camera pictures keep
/// theirs: they are pictures.
static NO_COLOUR: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether the environment asks for no colour (`NO_COLOR` set, not empty).
pub fn no_colour_asked() -> bool {
    std::env::var_os("NO_COLOR").is_some_and(|v| !v.is_empty())
}

pub fn set_no_colour(on: bool) {
    NO_COLOUR.store(on, std::sync::atomic::Ordering::Relaxed);
}

/// Text in one colour (none with `NO_COLOR`).
pub fn fg(color: Color) -> Style {
    if NO_COLOUR.load(std::sync::atomic::Ordering::Relaxed) {
        Style::new()
    } else {
        Style::new().fg(color)
    }
}

/// A colour to draw with (a canvas' lines): `Reset` with `NO_COLOR`.
pub fn colour(color: Color) -> Color {
    if NO_COLOUR.load(std::sync::atomic::Ordering::Relaxed) {
        Color::Reset
    } else {
        color
    }
}

/// The selected tab.
pub fn selected_tab() -> Style {
    fg(ACCENT).add_modifier(Modifier::BOLD)
}

/// The strategy the episode acts with.
pub fn current() -> Style {
    fg(ACCENT).add_modifier(Modifier::BOLD)
}

/// A strategy the checkpoint cannot act with.
pub fn unavailable() -> Style {
    fg(MUTED).add_modifier(Modifier::CROSSED_OUT)
}

/// The highlighted row of a list or table.
pub fn highlight() -> Style {
    Style::new().add_modifier(Modifier::REVERSED)
}

/// The colour of a background session's state.
pub fn job_state(state: &JobState) -> Color {
    match state {
        JobState::Running(_) => ACCENT,
        JobState::Finished(_) => TRUTH,
        JobState::Failed(_) => ERROR,
        JobState::Cancelled(_) => MUTED,
    }
}
