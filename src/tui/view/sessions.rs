//! The sessions screen: the scenarios to run, the background sessions, and
//! the selected one's progress and curves.

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Style, Stylize};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Chart, Dataset, Gauge, GraphType, List, ListItem, ListState, Paragraph};

use super::super::app::{App, SessionsFocus};
use super::super::theme;
use crate::session::JobState;

use super::*;

pub(super) fn format_duration(seconds: f64) -> String {
    let s = seconds.round() as u64;
    if s >= 3600 {
        format!("{}h{:02}m", s / 3600, s % 3600 / 60)
    } else {
        format!("{}m{:02}s", s / 60, s % 60)
    }
}

/// A session's state on one line (the first of a result table; Enter
/// opens the whole of it).
pub(super) fn state_text(state: &JobState) -> (String, Color) {
    let text = state.to_string();
    let first = text.lines().next().unwrap_or("").to_string();
    let more = if text.lines().nth(1).is_some() {
        " (Enter: all)"
    } else {
        ""
    };
    (format!("{first}{more}"), theme::job_state(state))
}

/// A session's label with each path cut to its last two parts.
pub(super) fn short_label(label: &str) -> String {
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

pub(super) fn draw_sessions(frame: &mut Frame, area: Rect, app: &App) {
    let [left, right] = Layout::horizontal([Constraint::Percentage(40), Constraint::Percentage(60)]).areas(area);
    let focus = |f| {
        if app.sessions_focus == f {
            theme::fg(theme::ACCENT)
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
            let what = match (&e.summary, &e.runs) {
                (Ok(_), Some(r)) if r.all_finished() => format!("finished · {} runs", r.total),
                (Ok((kind, runs)), Some(r)) if r.finished + r.interrupted > 0 => format!(
                    "{} · {runs} runs, {} finished, {} interrupted",
                    kind.name(),
                    r.finished,
                    r.interrupted
                ),
                (Ok((kind, runs)), _) => format!("{} · {runs} run{}", kind.name(), if *runs == 1 { "" } else { "s" }),
                (Err(_), _) => "does not load".to_string(),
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
            .highlight_style(theme::highlight()),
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
                Span::styled(text, theme::fg(color)),
            ]))
        })
        .collect();
    let mut state = ListState::default().with_selected(Some(app.job_selected));
    frame.render_stateful_widget(
        List::new(items).block(jobs_block).highlight_style(theme::highlight()),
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
            .gauge_style(theme::fg(theme::PROGRESS))
            .ratio(status.fraction().unwrap_or(0.0))
            .label(label),
        gauge_area,
    );
    if charts.height < 4 {
        return;
    }
    // An evaluation has no losses to plot: its result instead (so too a
    // training session that ended before its first update).
    if job.label.starts_with("eval") || (status.losses.is_empty() && !matches!(status.state, JobState::Running(_))) {
        let text = status.state.to_string();
        frame.render_widget(
            Paragraph::new(text).block(Block::bordered().title(" Result (Enter: all of it) ")),
            charts,
        );
        return;
    }
    let [curve_area, loss_area] =
        Layout::horizontal([Constraint::Percentage(50), Constraint::Percentage(50)]).areas(charts);
    let curve: Vec<(f64, f64)> = status.curve.iter().map(|&(x, y)| (x as f64, y)).collect();
    small_chart(frame, curve_area, " Evaluation return ", &curve, theme::TRUTH);
    let losses: Vec<(f64, f64)> = status
        .losses
        .iter()
        .map(|&(x, wm, _, _)| (x as f64, f64::from(wm)))
        .collect();
    small_chart(frame, loss_area, " World model loss ", &losses, theme::IMAGINED);
}

pub(super) fn small_chart(frame: &mut Frame, area: Rect, title: &str, points: &[(f64, f64)], color: Color) {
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
                .style(theme::fg(color))
                .data(points),
        ])
        .block(block)
        .x_axis(Axis::default().bounds(x))
        .y_axis(Axis::default().bounds(y).labels(axis_labels(y))),
        area,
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
