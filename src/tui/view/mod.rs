//! Drawing the app's state, one file per screen; every colour and style is
//! in `theme.rs`. Nothing here computes more than what is needed to lay out
//! numbers it was handed.

mod checkpoints;
mod latent;
mod live;
mod sessions;

use ratatui::Frame;
use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::Stylize;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Block, Clear, Paragraph, Tabs};

use super::app::{App, SPEEDS, Tab};
use super::theme;
use crate::strategy::Strategy;

use checkpoints::draw_checkpoints;
use latent::draw_latent;
use live::draw_live;
use sessions::draw_sessions;

/// Every key, for the help screen (man/delaylab.1 lists the same).
pub const KEYS: [(&str, &str); 20] = [
    ("1 2 3 4, Tab", "screens: live, latent, sessions, checkpoints"),
    ("?", "this help (\u{2191}\u{2193} scroll, any other key closes)"),
    ("m", "every message so far, the whole text (scrolls)"),
    ("q, Ctrl-C", "quit (running sessions stop cleanly)"),
    (":", "type a command (the REPL's language; Tab completes)"),
    ("space", "play / pause the episode"),
    ("n, .", "one step"),
    ("+ -", "faster / slower playback"),
    ("r", "new episode"),
    ("] [, \u{2192} \u{2190}", "delay one step longer / shorter"),
    (
        "s, E M L A S U C",
        "next strategy, or by initial (U SAC-augm., C DC/AC)",
    ),
    ("v", "actions: sample / mean"),
    ("i, f", "imagination on / off; freeze here / follow"),
    ("\u{2191} \u{2193}", "select; the channel plotted on the latent screen"),
    ("\u{2190} \u{2192} (sessions)", "scenarios / sessions list"),
    ("Enter", "start a scenario (asks first), a session's result; load"),
    ("e (sessions)", "evaluate the loaded checkpoint at this delay"),
    ("c (sessions)", "cancel the selected session (keeps its checkpoint)"),
    ("R (checkpoints)", "look for checkpoints again"),
    ("Esc", "close a window or the command line"),
];

pub fn draw(frame: &mut Frame, app: &App) {
    let [top, status, body, bottom] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(1),
        Constraint::Min(0),
        Constraint::Length(1),
    ])
    .areas(frame.area());
    draw_tabs(frame, top, app);
    frame.render_widget(status_line(app), status);
    match app.tab {
        Tab::Live => draw_live(frame, body, app),
        Tab::Latent => draw_latent(frame, body, app),
        Tab::Sessions => draw_sessions(frame, body, app),
        Tab::Checkpoints => draw_checkpoints(frame, body, app),
    }
    frame.render_widget(bottom_line(app), bottom);
    if let Some(confirm) = &app.confirm {
        let lines = confirm.text.lines().map(|l| Line::from(l.to_string())).collect();
        draw_scrolled(frame, body, app, "Start?", lines);
    } else if app.help {
        draw_help(frame, body, app);
    } else if let Some(text) = &app.output {
        let lines = text.lines().map(|l| Line::from(l.to_string())).collect();
        draw_scrolled(frame, body, app, "Output", lines);
    } else if app.log_open {
        let lines = if app.log.is_empty() {
            vec![Line::from("nothing said yet")]
        } else {
            app.log
                .iter()
                .map(|m| {
                    let style = if m.error {
                        theme::fg(theme::ERROR)
                    } else {
                        theme::fg(theme::MESSAGE)
                    };
                    Line::from(Span::styled(m.text.clone(), style))
                })
                .collect()
        };
        draw_scrolled(frame, body, app, "Messages", lines);
    }
}

pub(super) fn draw_tabs(frame: &mut Frame, area: Rect, app: &App) {
    let [left, right] = Layout::horizontal([Constraint::Min(0), Constraint::Length(20)]).areas(area);
    let titles = Tab::ALL
        .iter()
        .enumerate()
        .map(|(i, t)| format!("{} {}", i + 1, t.title()));
    let selected = Tab::ALL.iter().position(|&t| t == app.tab).unwrap_or(0);
    frame.render_widget(
        Tabs::new(titles)
            .select(selected)
            .highlight_style(theme::selected_tab())
            .divider("│"),
        left,
    );
    frame.render_widget(
        Paragraph::new("? keys  q quit").alignment(Alignment::Right).dim(),
        right,
    );
}

pub(super) fn strategy_name(s: Option<Strategy>) -> &'static str {
    s.map_or("-", Strategy::name)
}

pub(super) fn status_line(app: &App) -> Paragraph<'static> {
    let s = &app.snapshot;
    let mut spans = Vec::new();
    match &app.loaded {
        Some((_, meta)) => spans.push(Span::styled(
            format!(
                "{} ({}, {} d={}) ",
                meta.task,
                meta.preset,
                meta.strategy.name(),
                crate::scenario::delay_label(&meta.train_delay)
            ),
            theme::fg(theme::INFO),
        )),
        None => spans.push(Span::styled("no checkpoint ", theme::fg(theme::MUTED))),
    }
    spans.push(Span::raw(format!(
        "│ delay {} │ {} │ {} │ {} {}/s",
        s.delay,
        strategy_name(s.strategy),
        format!("{:?}", s.mode).to_lowercase(),
        if app.playing { "▶" } else { "⏸" },
        SPEEDS[app.speed]
    )));
    if app.busy() {
        spans.push(Span::raw(" …").dim());
    }
    Paragraph::new(Line::from(spans))
}

pub(super) fn bottom_line(app: &App) -> Paragraph<'_> {
    if let Some(line) = &app.prompt {
        return Paragraph::new(Line::from(vec![
            Span::raw(":"),
            Span::raw(line.as_str()),
            Span::raw("█"),
        ]));
    }
    let style = if app.message.error {
        theme::fg(theme::ERROR)
    } else {
        theme::fg(theme::MESSAGE)
    };
    Paragraph::new(Span::styled(app.message.text.as_str(), style))
}

pub(super) fn welcome(frame: &mut Frame, area: Rect, app: &App) {
    let mut lines = vec![
        Line::from("No checkpoint loaded.".bold()),
        Line::from(""),
        Line::from(format!(
            "The live episode will run at delay {} with strategy {}.",
            app.snapshot.delay,
            strategy_name(app.snapshot.strategy)
        )),
        Line::from(""),
        Line::from("  4       pick a checkpoint (checkpoints/ and runs/)"),
        Line::from("  3       train one from a scenario in scenarios/"),
        Line::from("  :load DIR   load one by its directory"),
        Line::from("  ?       all keys"),
    ];
    if !app.checkpoints.is_empty() {
        lines.push(Line::from(""));
        lines.push(Line::from(format!("{} checkpoints found.", app.checkpoints.len())).dim());
    }
    frame.render_widget(Paragraph::new(lines).block(Block::bordered().title(" delaylab ")), area);
}

pub(super) fn vector(values: &[f64], width: usize) -> String {
    let mut out = String::new();
    for v in values {
        let item = format!("{v:+.2} ");
        if out.len() + item.len() > width {
            out.push('…');
            break;
        }
        out.push_str(&item);
    }
    out
}

pub(super) fn bounds(values: impl Iterator<Item = f64>) -> [f64; 2] {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return [0.0, 1.0];
    }
    let pad = ((hi - lo) * 0.1).max(1e-3);
    [lo - pad, hi + pad]
}

pub(super) fn axis_labels(b: [f64; 2]) -> Vec<Line<'static>> {
    vec![Line::from(format!("{:.2}", b[0])), Line::from(format!("{:.2}", b[1]))]
}

pub(super) fn centered(area: Rect, width: u16, height: u16) -> Rect {
    let width = width.min(area.width);
    let height = height.min(area.height);
    Rect {
        x: area.x + (area.width - width) / 2,
        y: area.y + (area.height - height) / 2,
        width,
        height,
    }
}

pub(super) fn draw_help(frame: &mut Frame, area: Rect, app: &App) {
    // Keys in a column as wide as the widest, each description wrapped
    // beside it with a hanging indent (the window's inner width is the one
    // `draw_scrolled` gives it).
    let inner = area.width.saturating_sub(4).clamp(1, 110).saturating_sub(2) as usize;
    let key_width = KEYS.iter().map(|(k, _)| k.chars().count()).max().unwrap_or(0);
    let room = inner.saturating_sub(key_width + 2).max(10);
    let mut lines = Vec::new();
    for (key, what) in KEYS {
        let mut rows: Vec<String> = vec![String::new()];
        for word in what.split(' ') {
            let last = rows.last_mut().expect("one row at least");
            if !last.is_empty() && last.chars().count() + 1 + word.chars().count() > room {
                rows.push(word.to_string());
            } else {
                if !last.is_empty() {
                    last.push(' ');
                }
                last.push_str(word);
            }
        }
        for (i, row) in rows.into_iter().enumerate() {
            let key = if i == 0 { key } else { "" };
            lines.push(Line::from(vec![
                Span::styled(format!("{key:>key_width$}  "), theme::fg(theme::ACCENT)),
                Span::raw(row),
            ]));
        }
    }
    draw_scrolled(frame, area, app, "Keys", lines);
}

/// A window over the screen with `lines`, wrapped to its width and
/// scrolled by the app's `scroll` (clamped to what there is, which it
/// tells the app); its title says where it is and how to move.
pub(super) fn draw_scrolled(frame: &mut Frame, area: Rect, app: &App, title: &str, lines: Vec<Line>) {
    // How the window closes, when nothing scrolls and when it does.
    let (closes, closes_scrolled) = if app.confirm.is_some() {
        (
            "Enter or y: yes; any other key: no",
            "Enter or y: yes; any other key: no",
        )
    } else {
        ("any key closes", "other keys close")
    };
    use ratatui::widgets::Wrap;
    let width = area.width.saturating_sub(4).clamp(1, 110);
    let inner = width.saturating_sub(2).max(1) as usize;
    // Lines as the window wraps them.
    let rows: usize = lines.iter().map(|l| l.width().max(1).div_ceil(inner)).sum();
    let height = (rows as u16 + 2).min(area.height);
    let visible = height.saturating_sub(2) as usize;
    let limit = rows.saturating_sub(visible);
    app.scroll_limit.set(limit);
    let scroll = app.scroll.min(limit);
    let title = if limit == 0 {
        format!(" {title} ({closes}) ")
    } else {
        format!(
            " {title} {}-{}/{rows} (↑↓ PgUp PgDn scroll, {closes_scrolled}) ",
            scroll + 1,
            (scroll + visible).min(rows)
        )
    };
    let window = centered(area, width, height);
    frame.render_widget(Clear, window);
    frame.render_widget(
        Paragraph::new(lines)
            .wrap(Wrap { trim: false })
            .scroll((scroll.min(u16::MAX as usize) as u16, 0))
            .block(Block::bordered().title(title)),
        window,
    );
}
