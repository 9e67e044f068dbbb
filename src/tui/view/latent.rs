//! The latent screen: the world model's imagination against the truth, and
//! its error against the number of steps ahead.

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, GraphType, Paragraph, Wrap};

use super::super::app::App;
use super::super::picture::{Picture, to_bytes};
use super::super::theme;
use crate::agent::probe::LatentTrace;
use crate::command::ImagineMode;
use crate::env::FrameShape;
use crate::session::Snapshot;

use super::*;

pub(super) fn draw_latent(frame: &mut Frame, area: Rect, app: &App) {
    if app.loaded.is_none() {
        welcome(frame, area, app);
        return;
    }
    let s = &app.snapshot;
    if let Some((_, meta)) = &app.loaded
        && !meta.strategy.has_world_model()
    {
        let text = format!(
            "{} is model-free: it has no world model, so there is no latent state and no imagined trajectory to show. \
             The live screen (1) shows how it acts under delay.",
            meta.strategy.title()
        );
        frame.render_widget(
            Paragraph::new(text)
                .wrap(Wrap { trim: true })
                .block(Block::bordered().title(" Latent ")),
            area,
        );
        return;
    }
    let Some(trace) = s.latent.as_ref().filter(|t| !t.imagined.is_empty()) else {
        frame.render_widget(
            Paragraph::new("The imagination is off: i turns it on.").block(Block::bordered().title(" Latent ")),
            area,
        );
        return;
    };
    let [charts, info] = Layout::vertical([Constraint::Min(8), Constraint::Length(5)]).areas(area);
    let [left, right] = Layout::horizontal([Constraint::Percentage(60), Constraint::Percentage(40)]).areas(charts);

    if let Some(shape) = s.frame {
        draw_imagined_pictures(frame, left, s, trace, shape);
    } else {
        draw_imagined_channel(frame, left, app, trace);
    }
    draw_error_by_horizon(frame, right, s, trace);

    let last_latent = trace.latent_error.iter().rev().find_map(|e| *e);
    let mode = match s.imagine {
        ImagineMode::Freeze => "frozen here (f follows again)",
        ImagineMode::Follow => "following the delivered observation (f freezes)",
        ImagineMode::Off => "off",
    };
    let lines = vec![
        Line::from(format!(
            "Imagined from o_{} at t {}: {} steps on executed actions, {} on the actor's.",
            trace.anchor,
            trace.present,
            trace.executed,
            trace.imagined.len() - trace.executed
        )),
        Line::from(format!(
            "Latent RMS error at the newest known step: {}; {mode}.",
            last_latent.map_or_else(|| "-".to_string(), |e| format!("{e:.4}"))
        )),
    ];
    frame.render_widget(
        Paragraph::new(lines).wrap(Wrap { trim: true }).block(Block::bordered()),
        info,
    );
}

/// One observation channel (↑↓ chooses), imagined against the truth.
pub(super) fn draw_imagined_channel(frame: &mut Frame, area: Rect, app: &App, trace: &LatentTrace) {
    let s = &app.snapshot;
    let c = app.channel.min(s.channels.len().saturating_sub(1));
    let name = s.channels.get(c).map_or("?", String::as_str);
    let time = |k: usize| (trace.anchor + k + 1) as f64;
    let imagined: Vec<(f64, f64)> = trace
        .imagined
        .iter()
        .enumerate()
        .map(|(k, o)| (time(k), f64::from(o[c])))
        .collect();
    let truth: Vec<(f64, f64)> = trace
        .truth
        .iter()
        .enumerate()
        .filter_map(|(k, o)| o.as_ref().map(|o| (time(k), f64::from(o[c]))))
        .collect();
    let y = bounds(imagined.iter().chain(&truth).map(|p| p.1));
    let present = [(trace.present as f64, y[0]), (trace.present as f64, y[1])];
    let x = [trace.anchor as f64, time(trace.imagined.len() - 1)];
    let datasets = vec![
        Dataset::default()
            .marker(theme::IMAGINED_MARKER)
            .graph_type(GraphType::Line)
            .style(theme::fg(theme::IMAGINED))
            .data(&imagined),
        Dataset::default()
            .marker(theme::TRUTH_MARKER)
            .graph_type(GraphType::Line)
            .style(theme::fg(theme::TRUTH))
            .data(&truth),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(theme::fg(theme::MUTED))
            .data(&present),
    ];
    frame.render_widget(
        Chart::new(datasets)
            .block(Block::bordered().title(Line::from(vec![
                Span::raw(format!(" {name} ({}/{}, ↑↓): ", c + 1, s.channels.len())),
                Span::styled(
                    format!("imagined {}", theme::IMAGINED_GLYPH),
                    theme::fg(theme::IMAGINED),
                ),
                Span::raw(" "),
                Span::styled(format!("truth {}", theme::TRUTH_GLYPH), theme::fg(theme::TRUTH)),
                Span::raw(" "),
                Span::styled("now ", theme::fg(theme::MUTED)),
            ])))
            .x_axis(Axis::default().title("t").bounds(x).labels(vec![
                Line::from(format!("{}", trace.anchor)),
                Line::from(format!("{}", trace.anchor + trace.imagined.len())),
            ]))
            .y_axis(Axis::default().bounds(y).labels(axis_labels(y))),
        area,
    );
}

/// For pictures: what the agent sees, the world model's picture of the
/// present (decoded from its imagination), and the present itself.
pub(super) fn draw_imagined_pictures(
    frame: &mut Frame,
    area: Rect,
    s: &Snapshot,
    trace: &LatentTrace,
    shape: FrameShape,
) {
    let [seen, imagined, truth] = Layout::horizontal([Constraint::Ratio(1, 3); 3]).areas(area);
    // imagined[k] is time anchor + k + 1; the present is t.
    let now = trace
        .present
        .checked_sub(trace.anchor + 1)
        .map(|k| k.min(trace.imagined.len() - 1));
    let guess = match now {
        Some(k) => to_bytes(&trace.imagined[k]),
        // The delivered observation is the present: nothing imagined yet.
        None => s.seen_frame.clone(),
    };
    let picture = |pixels, title: String, color| Picture {
        pixels,
        shape,
        block: Block::bordered().title(title).border_style(theme::fg(color)),
    };
    frame.render_widget(
        picture(&s.seen_frame, format!(" sees o_{} ", s.obs_time), theme::PLAIN),
        seen,
    );
    frame.render_widget(
        picture(&guess, format!(" imagined o_{} ", s.t), theme::IMAGINED),
        imagined,
    );
    frame.render_widget(
        picture(&s.true_frame, format!(" truth o_{} ", s.t), theme::TRUTH),
        truth,
    );
}

/// The error of the decoded imagination against steps ahead: this
/// imagination's and the episode's mean.
pub(super) fn draw_error_by_horizon(frame: &mut Frame, area: Rect, s: &Snapshot, trace: &LatentTrace) {
    let this: Vec<(f64, f64)> = trace
        .obs_error
        .iter()
        .enumerate()
        .filter_map(|(k, e)| e.map(|e| ((k + 1) as f64, f64::from(e))))
        .collect();
    let mean: Vec<(f64, f64)> = s
        .error_by_horizon
        .iter()
        .enumerate()
        .filter(|(_, e)| e.is_finite())
        .map(|(k, &e)| ((k + 1) as f64, e))
        .collect();
    let mut ey = bounds(this.iter().chain(&mean).map(|p| p.1).chain([0.0]));
    ey[0] = 0.0;
    let kmax = (trace.imagined.len().max(s.error_by_horizon.len())).max(1) as f64;
    frame.render_widget(
        Chart::new(vec![
            Dataset::default()
                .marker(theme::IMAGINED_MARKER)
                .graph_type(GraphType::Line)
                .style(theme::fg(theme::IMAGINED))
                .data(&this),
            Dataset::default()
                .marker(theme::TRUTH_MARKER)
                .graph_type(GraphType::Line)
                .style(theme::fg(theme::INFO))
                .data(&mean),
        ])
        .block(Block::bordered().title(Line::from(vec![
            Span::raw(" Error ahead: "),
            Span::styled(format!("now {}", theme::IMAGINED_GLYPH), theme::fg(theme::IMAGINED)),
            Span::raw(" "),
            Span::styled(format!("episode {} ", theme::TRUTH_GLYPH), theme::fg(theme::INFO)),
        ])))
        .x_axis(
            Axis::default()
                .bounds([1.0, kmax])
                .labels(vec![Line::from("1"), Line::from(format!("{kmax}"))]),
        )
        .y_axis(Axis::default().bounds(ey).labels(axis_labels(ey))),
        area,
    );
}
