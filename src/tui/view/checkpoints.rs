//! The checkpoints screen: a picker over the checkpoints found.

use ratatui::Frame;
use ratatui::layout::{Constraint, Rect};
use ratatui::style::Stylize;
use ratatui::widgets::{Block, Paragraph, Row, Table, TableState};

use super::super::app::App;
use super::super::theme;

pub(super) fn draw_checkpoints(frame: &mut Frame, area: Rect, app: &App) {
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
                Err(e) => Row::new(vec![dir, format!("unreadable: {e}")]).style(theme::fg(theme::ERROR)),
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
        .row_highlight_style(theme::highlight())
        .block(block),
        area,
        &mut state,
    );
}
