//! The live screen: what the agent sees beside the truth, the pending
//! actions, the rewards and the body.

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CanvasLine};
use ratatui::widgets::{Block, Paragraph, Row, Sparkline, Table};

use super::super::app::App;
use super::super::picture::Picture;
use super::super::theme;
use crate::session::Snapshot;
use crate::strategy::Strategy;

use super::*;

pub(super) fn draw_live(frame: &mut Frame, area: Rect, app: &App) {
    if app.loaded.is_none() {
        welcome(frame, area, app);
        return;
    }
    let s = &app.snapshot;
    let [left, right] = Layout::horizontal([Constraint::Percentage(55), Constraint::Percentage(45)]).areas(area);
    let [info, reward, table] =
        Layout::vertical([Constraint::Length(6), Constraint::Length(3), Constraint::Min(3)]).areas(left);

    let width = info.width.saturating_sub(12) as usize;
    let adim = app.loaded.as_ref().map_or(1, |(_, m)| m.action_dim.max(1));
    let pending: Vec<String> = s
        .pending
        .chunks(adim)
        .map(|a| format!("[{}]", vector(a, 40).trim_end()))
        .collect();
    let mut pending_text = pending.join(" ");
    if pending_text.chars().count() > width {
        pending_text = pending_text.chars().take(width.saturating_sub(1)).collect::<String>() + "…";
    }
    // The strategies of the loaded checkpoint's kind of agent (another
    // kind's could never act with its networks).
    let learner = app.loaded.as_ref().map(|(_, meta)| meta.strategy.learner());
    let strategies: Vec<Span> = Strategy::ALL
        .iter()
        .filter(|s| learner.is_none_or(|l| s.learner() == l))
        .flat_map(|&strategy| {
            let style = match app.availability(strategy) {
                Ok(()) if s.strategy == Some(strategy) => theme::current(),
                Ok(()) => Style::new(),
                Err(_) => theme::unavailable(),
            };
            [Span::styled(strategy.name(), style), Span::raw(" ")]
        })
        .collect();
    let over = if s.over { "  (episode over)" } else { "" };
    let lines = vec![
        Line::from(format!(
            "t {}  sees o_{} ({} late){over}",
            s.t,
            s.obs_time,
            s.t - s.obs_time
        )),
        Line::from(format!(
            "return {:.2}  last reward {:+.3}",
            s.episode_return, s.last_reward
        )),
        Line::from(format!(
            "pending: {}",
            if pending.is_empty() {
                "none".to_string()
            } else {
                pending_text
            }
        )),
        Line::from(strategies),
    ];
    frame.render_widget(Paragraph::new(lines).block(Block::bordered().title(" Episode ")), info);

    // Rewards, shifted to be non-negative for the sparkline's bars.
    let shown = reward.width.saturating_sub(2) as usize;
    let recent = &s.rewards[s.rewards.len().saturating_sub(shown)..];
    let low = recent.iter().copied().fold(f64::INFINITY, f64::min).min(0.0);
    let bars: Vec<u64> = recent.iter().map(|r| ((r - low) * 1000.0).round() as u64).collect();
    frame.render_widget(
        Sparkline::default()
            .data(&bars)
            .style(theme::fg(theme::TRUTH))
            .block(Block::bordered().title(" Reward per step ")),
        reward,
    );

    if let Some(shape) = s.frame {
        let [seen, truth] = Layout::horizontal([Constraint::Ratio(1, 2); 2]).areas(table);
        let picture = |pixels, title: String| Picture {
            pixels,
            shape,
            block: Block::bordered().title(title),
        };
        frame.render_widget(picture(&s.seen_frame, format!(" sees o_{} ", s.obs_time)), seen);
        frame.render_widget(picture(&s.true_frame, format!(" truth o_{} ", s.t)), truth);
        draw_body(frame, right, s);
        return;
    }
    let rows: Vec<Row> = s
        .channels
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let seen = s.seen.get(i).copied().unwrap_or(f64::NAN);
            let truth = s.truth.get(i).copied().unwrap_or(f64::NAN);
            Row::new(vec![
                name.clone(),
                format!("{seen:+.3}"),
                format!("{truth:+.3}"),
                format!("{:+.3}", truth - seen),
            ])
        })
        .collect();
    let title = format!(" Observation: agent sees o_{} │ truth o_{} ", s.obs_time, s.t);
    frame.render_widget(
        Table::new(
            rows,
            [
                Constraint::Min(10),
                Constraint::Length(8),
                Constraint::Length(8),
                Constraint::Length(8),
            ],
        )
        .header(Row::new(vec!["channel", "sees", "truth", "diff"]).bold())
        .block(Block::bordered().title(title)),
        table,
    );

    draw_body(frame, right, s);
}

/// The side view, scaled to keep the body's proportions on the canvas
/// (a terminal cell is about twice as tall as wide; braille has 2 x 4 dots).
pub(super) fn draw_body(frame: &mut Frame, area: Rect, s: &Snapshot) {
    let block = Block::bordered().title(" Body (side view) ");
    if s.sketch.is_empty() {
        frame.render_widget(Paragraph::new("no body view for this task").dim().block(block), area);
        return;
    }
    let points = s.sketch.iter().flatten();
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in points {
        x0 = x0.min(p[0]);
        x1 = x1.max(p[0]);
        y0 = y0.min(p[1]);
        y1 = y1.max(p[1]);
    }
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let (cells_w, cells_h) = (
        f64::from(area.width.saturating_sub(2).max(1)),
        f64::from(area.height.saturating_sub(2).max(1)),
    );
    // Metres per cell column so that everything fits, with a margin.
    let per_column = ((x1 - x0) / cells_w).max((y1 - y0) / (cells_h * 2.0)).max(1e-3) * 1.15;
    let (half_w, half_h) = (per_column * cells_w / 2.0, per_column * cells_h);
    let segments = s.sketch.clone();
    frame.render_widget(
        Canvas::default()
            .block(block)
            .marker(Marker::Braille)
            .x_bounds([cx - half_w, cx + half_w])
            .y_bounds([cy - half_h, cy + half_h])
            .paint(move |ctx| {
                for [a, b] in &segments {
                    ctx.draw(&CanvasLine {
                        x1: a[0],
                        y1: a[1],
                        x2: b[0],
                        y2: b[1],
                        color: theme::colour(theme::BODY),
                    });
                }
            }),
        area,
    );
}
