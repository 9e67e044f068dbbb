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

/// Text in one colour.
pub fn fg(color: Color) -> Style {
    Style::new().fg(color)
}

/// The selected tab.
pub fn selected_tab() -> Style {
    Style::new().fg(ACCENT).add_modifier(Modifier::BOLD)
}

/// The strategy the episode acts with.
pub fn current() -> Style {
    Style::new().fg(ACCENT).add_modifier(Modifier::BOLD)
}

/// A strategy the checkpoint cannot act with.
pub fn unavailable() -> Style {
    Style::new().fg(MUTED).add_modifier(Modifier::CROSSED_OUT)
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
