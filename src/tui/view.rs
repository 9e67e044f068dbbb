//! Drawing the app's state. Nothing here computes more than what is
//! needed to lay out numbers it was handed.

use ratatui::Frame;
use ratatui::layout::{Alignment, Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::canvas::{Canvas, Line as CanvasLine};
use ratatui::widgets::{
    Axis, Block, Chart, Clear, Dataset, Gauge, GraphType, List, ListItem, ListState, Paragraph, Row, Sparkline, Table,
    TableState, Tabs, Wrap,
};

use super::app::{App, SPEEDS, SessionsFocus, Tab};
use super::picture::{Picture, to_bytes};
use crate::agent::probe::LatentTrace;
use crate::command::ImagineMode;
use crate::env::FrameShape;
use crate::session::{JobState, Snapshot};
use crate::strategy::Strategy;

/// Every key, for the help screen (man/delaylab.1 lists the same).
pub const KEYS: [(&str, &str); 19] = [
    ("1 2 3 4, Tab", "screens: live, latent, sessions, checkpoints"),
    ("?", "this help (any key closes it)"),
    ("q, Ctrl-C", "quit (running sessions stop cleanly)"),
    (":", "type a command (the REPL's language; Tab completes)"),
    ("space", "play / pause the episode"),
    ("n, .", "one step"),
    ("+ -", "faster / slower playback"),
    ("r", "new episode"),
    ("] [, \u{2192} \u{2190}", "delay one step longer / shorter"),
    ("s, E M L A", "next strategy; Extended Memoryless Latent Agnostic"),
    ("v", "actions: sample / mean"),
    ("i, f", "imagination on / off; freeze here / follow"),
    ("\u{2191} \u{2193}", "select; the channel plotted on the latent screen"),
    ("\u{2190} \u{2192} (sessions)", "scenarios / sessions list"),
    ("Enter", "run the scenario (sessions); load (checkpoints)"),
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
    if app.help {
        draw_help(frame, body);
    } else if let Some(text) = &app.output {
        draw_window(frame, body, "Output (any key closes)", text);
    }
}

fn draw_tabs(frame: &mut Frame, area: Rect, app: &App) {
    let [left, right] = Layout::horizontal([Constraint::Min(0), Constraint::Length(20)]).areas(area);
    let titles = Tab::ALL
        .iter()
        .enumerate()
        .map(|(i, t)| format!("{} {}", i + 1, t.title()));
    let selected = Tab::ALL.iter().position(|&t| t == app.tab).unwrap_or(0);
    frame.render_widget(
        Tabs::new(titles)
            .select(selected)
            .highlight_style(Style::new().fg(Color::Yellow).add_modifier(Modifier::BOLD))
            .divider("│"),
        left,
    );
    frame.render_widget(
        Paragraph::new("? keys  q quit").alignment(Alignment::Right).dim(),
        right,
    );
}

fn strategy_name(s: Option<Strategy>) -> &'static str {
    s.map_or("-", Strategy::name)
}

fn status_line(app: &App) -> Paragraph<'static> {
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
            Style::new().fg(Color::Cyan),
        )),
        None => spans.push(Span::styled("no checkpoint ", Style::new().fg(Color::DarkGray))),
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

fn bottom_line(app: &App) -> Paragraph<'_> {
    if let Some(line) = &app.prompt {
        return Paragraph::new(Line::from(vec![
            Span::raw(":"),
            Span::raw(line.as_str()),
            Span::raw("█"),
        ]));
    }
    let style = if app.message.error {
        Style::new().fg(Color::Red)
    } else {
        Style::new().fg(Color::Gray)
    };
    Paragraph::new(Span::styled(app.message.text.as_str(), style))
}

fn welcome(frame: &mut Frame, area: Rect, app: &App) {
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

fn vector(values: &[f64], width: usize) -> String {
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

fn draw_live(frame: &mut Frame, area: Rect, app: &App) {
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
    let strategies: Vec<Span> = Strategy::ALL
        .iter()
        .flat_map(|&strategy| {
            let style = match app.availability(strategy) {
                Ok(()) if s.strategy == Some(strategy) => Style::new().fg(Color::Yellow).bold(),
                Ok(()) => Style::new(),
                Err(_) => Style::new().fg(Color::DarkGray).add_modifier(Modifier::CROSSED_OUT),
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
            .style(Style::new().fg(Color::Green))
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
fn draw_body(frame: &mut Frame, area: Rect, s: &Snapshot) {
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
                        color: Color::White,
                    });
                }
            }),
        area,
    );
}

fn bounds(values: impl Iterator<Item = f64>) -> [f64; 2] {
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

fn axis_labels(b: [f64; 2]) -> Vec<Line<'static>> {
    vec![Line::from(format!("{:.2}", b[0])), Line::from(format!("{:.2}", b[1]))]
}

fn draw_latent(frame: &mut Frame, area: Rect, app: &App) {
    if app.loaded.is_none() {
        welcome(frame, area, app);
        return;
    }
    let s = &app.snapshot;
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
fn draw_imagined_channel(frame: &mut Frame, area: Rect, app: &App, trace: &LatentTrace) {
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
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Magenta))
            .data(&imagined),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::Green))
            .data(&truth),
        Dataset::default()
            .marker(Marker::Braille)
            .graph_type(GraphType::Line)
            .style(Style::new().fg(Color::DarkGray))
            .data(&present),
    ];
    frame.render_widget(
        Chart::new(datasets)
            .block(Block::bordered().title(Line::from(vec![
                Span::raw(format!(" {name} ({}/{}, ↑↓): ", c + 1, s.channels.len())),
                Span::styled("imagined", Style::new().fg(Color::Magenta)),
                Span::raw(" "),
                Span::styled("truth", Style::new().fg(Color::Green)),
                Span::raw(" "),
                Span::styled("now ", Style::new().fg(Color::DarkGray)),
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
fn draw_imagined_pictures(frame: &mut Frame, area: Rect, s: &Snapshot, trace: &LatentTrace, shape: FrameShape) {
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
        block: Block::bordered().title(title).border_style(Style::new().fg(color)),
    };
    frame.render_widget(
        picture(&s.seen_frame, format!(" sees o_{} ", s.obs_time), Color::Reset),
        seen,
    );
    frame.render_widget(
        picture(&guess, format!(" imagined o_{} ", s.t), Color::Magenta),
        imagined,
    );
    frame.render_widget(
        picture(&s.true_frame, format!(" truth o_{} ", s.t), Color::Green),
        truth,
    );
}

/// The error of the decoded imagination against steps ahead: this
/// imagination's and the episode's mean.
fn draw_error_by_horizon(frame: &mut Frame, area: Rect, s: &Snapshot, trace: &LatentTrace) {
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
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(Color::Magenta))
                .data(&this),
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(Color::Cyan))
                .data(&mean),
        ])
        .block(Block::bordered().title(Line::from(vec![
            Span::raw(" Error by steps ahead: "),
            Span::styled("now", Style::new().fg(Color::Magenta)),
            Span::raw(" "),
            Span::styled("episode ", Style::new().fg(Color::Cyan)),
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

fn format_duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

fn state_text(state: &JobState) -> (String, Color) {
    let color = match state {
        JobState::Running(_) => Color::Yellow,
        JobState::Finished(_) => Color::Green,
        JobState::Failed(_) => Color::Red,
        JobState::Cancelled(_) => Color::DarkGray,
    };
    (state.to_string(), color)
}

/// A session's label with each path cut to its last two parts.
fn short_label(label: &str) -> String {
    label
        .split(' ')
        .map(|word| {
            let parts: Vec<&str> = word.split('/').filter(|p| !p.is_empty()).collect();
            if parts.len() > 2 {
                parts[parts.len() - 2..].join("/")
            } else {
                word.to_string()
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

fn draw_sessions(frame: &mut Frame, area: Rect, app: &App) {
    let [left, right] = Layout::horizontal([Constraint::Percentage(40), Constraint::Percentage(60)]).areas(area);
    let focus = |f| {
        if app.sessions_focus == f {
            Style::new().fg(Color::Yellow)
        } else {
            Style::new()
        }
    };
    let items: Vec<ListItem> = app
        .scenarios
        .iter()
        .map(|e| {
            let name = e
                .path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
            let what = match &e.summary {
                Ok((kind, runs)) => format!("{} · {runs} run{}", kind.name(), if *runs == 1 { "" } else { "s" }),
                Err(_) => "does not load".to_string(),
            };
            ListItem::new(vec![Line::from(name), Line::from(format!("  {what}")).dim()])
        })
        .collect();
    let mut state = ListState::default().with_selected((!app.scenarios.is_empty()).then_some(app.scenario_selected));
    frame.render_stateful_widget(
        List::new(items)
            .block(
                Block::bordered()
                    .title(" Scenarios (Enter runs) ")
                    .border_style(focus(SessionsFocus::Scenarios)),
            )
            .highlight_style(Style::new().add_modifier(Modifier::REVERSED)),
        left,
        &mut state,
    );

    let list_height = (app.jobs.len().clamp(1, 5) + 2) as u16;
    let [jobs_area, gauge_area, charts] = Layout::vertical([
        Constraint::Length(list_height),
        Constraint::Length(3),
        Constraint::Min(0),
    ])
    .areas(right);
    let jobs_block = Block::bordered()
        .title(" Sessions (c cancels) ")
        .border_style(focus(SessionsFocus::Jobs));
    if app.jobs.is_empty() {
        frame.render_widget(Paragraph::new("none yet").dim().block(jobs_block), jobs_area);
        return;
    }
    let items: Vec<ListItem> = app
        .jobs
        .iter()
        .map(|j| {
            let (text, color) = state_text(&j.status.state);
            ListItem::new(Line::from(vec![
                Span::raw(format!("{} ", j.id)),
                Span::styled(text, Style::new().fg(color)),
            ]))
        })
        .collect();
    let mut state = ListState::default().with_selected(Some(app.job_selected));
    frame.render_stateful_widget(
        List::new(items)
            .block(jobs_block)
            .highlight_style(Style::new().add_modifier(Modifier::REVERSED)),
        jobs_area,
        &mut state,
    );
    let Some(job) = app.jobs.get(app.job_selected) else {
        return;
    };
    let status = &job.status;
    let label = match (status.eta_seconds(), status.steps_per_second()) {
        (Some(eta), Some(rate)) if matches!(status.state, JobState::Running(_)) => {
            format!("{:.1} steps/s, ETA {}", rate, format_duration(eta))
        }
        _ => format!(
            "{} in {}",
            short_label(&job.label),
            format_duration(status.wall_seconds)
        ),
    };
    frame.render_widget(
        Gauge::default()
            .block(Block::bordered().title(format!(" {} ", short_label(&job.label))))
            .gauge_style(Style::new().fg(Color::Blue))
            .ratio(status.fraction().unwrap_or(0.0))
            .label(label),
        gauge_area,
    );
    if charts.height < 4 {
        return;
    }
    let [curve_area, loss_area] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(charts);
    let curve: Vec<(f64, f64)> = status.curve.iter().map(|&(x, y)| (x as f64, y)).collect();
    small_chart(frame, curve_area, " Evaluation return ", &curve, Color::Green);
    let losses: Vec<(f64, f64)> = status
        .losses
        .iter()
        .map(|&(x, wm, _, _)| (x as f64, f64::from(wm)))
        .collect();
    small_chart(frame, loss_area, " World model loss ", &losses, Color::Magenta);
}

fn small_chart(frame: &mut Frame, area: Rect, title: &str, points: &[(f64, f64)], color: Color) {
    let block = Block::bordered().title(title.to_string());
    if points.is_empty() {
        frame.render_widget(Paragraph::new("nothing yet").dim().block(block), area);
        return;
    }
    let x = bounds(points.iter().map(|p| p.0));
    let y = bounds(points.iter().map(|p| p.1));
    frame.render_widget(
        Chart::new(vec![
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::new().fg(color))
                .data(points),
        ])
        .block(block)
        .x_axis(Axis::default().bounds(x))
        .y_axis(Axis::default().bounds(y).labels(axis_labels(y))),
        area,
    );
}

fn draw_checkpoints(frame: &mut Frame, area: Rect, app: &App) {
    let block = Block::bordered().title(" Checkpoints in checkpoints/ and runs/ (Enter loads, R rescans) ");
    if app.checkpoints.is_empty() {
        frame.render_widget(
            Paragraph::new("No checkpoints found. Train one from the sessions screen (3).").block(block),
            area,
        );
        return;
    }
    let rows: Vec<Row> = app
        .checkpoints
        .iter()
        .map(|c| {
            let dir = c.label.clone();
            match &c.meta {
                Ok(m) => Row::new(vec![
                    dir,
                    m.task.clone(),
                    m.strategy.name().to_string(),
                    crate::scenario::delay_label(&m.train_delay),
                    m.preset.clone(),
                    m.env_steps.to_string(),
                    m.evaluations
                        .last()
                        .map_or_else(|| "-".to_string(), |e| format!("{:.1}", e.mean_return)),
                ]),
                Err(e) => Row::new(vec![dir, format!("unreadable: {e}")]).fg(Color::Red),
            }
        })
        .collect();
    let mut state = TableState::default().with_selected(Some(app.checkpoint_selected));
    frame.render_stateful_widget(
        Table::new(
            rows,
            [
                Constraint::Min(16),
                Constraint::Length(20),
                Constraint::Length(10),
                Constraint::Length(5),
                Constraint::Length(6),
                Constraint::Length(7),
                Constraint::Length(7),
            ],
        )
        .header(
            Row::new(vec![
                "directory",
                "task",
                "strategy",
                "delay",
                "preset",
                "steps",
                "return",
            ])
            .bold(),
        )
        .row_highlight_style(Style::new().add_modifier(Modifier::REVERSED))
        .block(block),
        area,
        &mut state,
    );
}

fn centered(area: Rect, width: u16, height: u16) -> Rect {
    let width = width.min(area.width);
    let height = height.min(area.height);
    Rect {
        x: area.x + (area.width - width) / 2,
        y: area.y + (area.height - height) / 2,
        width,
        height,
    }
}

fn draw_help(frame: &mut Frame, area: Rect) {
    let lines: Vec<Line> = KEYS
        .iter()
        .map(|(key, what)| {
            Line::from(vec![
                Span::styled(format!("{key:>18}  "), Style::new().fg(Color::Yellow)),
                Span::raw(*what),
            ])
        })
        .collect();
    let window = centered(area, 76, lines.len() as u16 + 2);
    frame.render_widget(Clear, window);
    frame.render_widget(Paragraph::new(lines).block(Block::bordered().title(" Keys ")), window);
}

fn draw_window(frame: &mut Frame, area: Rect, title: &str, text: &str) {
    let height = text.lines().count() as u16 + 2;
    let window = centered(area, area.width.saturating_sub(4), height);
    frame.render_widget(Clear, window);
    frame.render_widget(
        Paragraph::new(text.to_string()).block(Block::bordered().title(format!(" {title} "))),
        window,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_keep_the_last_two_parts_of_paths() {
        assert_eq!(short_label("train home/x/scenarios/a.ron"), "train scenarios/a.ron");
        assert_eq!(short_label("eval runs/a at delay 3"), "eval runs/a at delay 3");
    }

    #[test]
    fn durations_read_as_minutes_or_hours() {
        assert_eq!(format_duration(65.4), "1m05s");
        assert_eq!(format_duration(7322.0), "2h02m");
    }
}
