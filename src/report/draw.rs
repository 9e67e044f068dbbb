//! Draws a [`Figure`] with plotters, once for both formats: SVG (plotters'
//! SVG backend into a string) and PNG (its bitmap backend into memory,
//! encoded with the `png` crate the pixel observations use, so that
//! plotters' own encoder and the `image` crate stay out of the build).
//! Text is measured with the bundled DejaVu Sans, so the layout does not
//! depend on system fonts. Every style comes from [`super::style`].

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;

use super::figure::{Bars, Body, Figure, Panel, Reference, Spread, bar_range, line_ranges};
use super::style::{self, Rgb};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Why a figure could not be drawn or written.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct FigureError {
    pub path: String,
    pub message: String,
}

fn register() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The font is bundled and valid; registering it cannot fail.
        let _ = register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

fn rgb(c: Rgb) -> RGBColor {
    RGBColor(c.0, c.1, c.2)
}

/// The figure's size in pixels: panels in rows of up to
/// [`style::MAX_COLUMNS`], or one chart, below the title and legend.
pub fn size(figure: &Figure) -> (u32, u32) {
    let head = head_height(figure);
    match &figure.body {
        // One panel is drawn at the size of a single chart.
        Body::Lines { panels, .. } if panels.len() <= 1 => (style::CHART.0, head + style::CHART.1),
        Body::Lines { panels, .. } => {
            let (cols, rows) = grid(panels.len());
            (style::PANEL.0 * cols as u32, head + style::PANEL.1 * rows as u32)
        }
        Body::Bars(_) => (style::CHART.0, head + style::CHART.1),
    }
}

/// The title and the legend's rows: one for the strategies, one for the
/// lines of reference where there are any.
fn head_height(figure: &Figure) -> u32 {
    let rows = if figure.references.is_empty() { 1 } else { 2 };
    style::TITLE_HEIGHT + rows * style::LEGEND_HEIGHT
}

fn grid(panels: usize) -> (usize, usize) {
    let cols = panels.clamp(1, style::MAX_COLUMNS);
    (cols, panels.max(1).div_ceil(cols))
}

/// The figure as an SVG document.
pub fn svg(figure: &Figure) -> Result<String, FigureError> {
    register();
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, size(figure)).into_drawing_area();
        draw(&root, figure).map_err(|message| error(&figure.name, "svg", message))?;
        root.present().map_err(|e| error(&figure.name, "svg", e.to_string()))?;
    }
    Ok(text)
}

/// The figure as a PNG image at `path`.
pub fn png(path: &Path, figure: &Figure) -> Result<(), FigureError> {
    register();
    let fail = |message: String| FigureError {
        path: path.display().to_string(),
        message,
    };
    let (width, height) = size(figure);
    let mut pixels = vec![0u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (width, height)).into_drawing_area();
        draw(&root, figure).map_err(fail)?;
        root.present().map_err(|e| fail(e.to_string()))?;
    }
    let shape = crate::env::FrameShape {
        height: height as usize,
        width: width as usize,
        quality: crate::env::RenderQuality::Fast,
    };
    crate::env::pixels::write_png(path, &pixels, shape).map_err(|e| fail(e.to_string()))
}

fn error(name: &str, ext: &str, message: String) -> FigureError {
    FigureError {
        path: format!("{name}.{ext}"),
        message,
    }
}

type Drawn = Result<(), String>;

fn text_style(size: u32, h: HPos, v: VPos) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size).into_font()).pos(Pos::new(h, v))
}

/// The title's font size: [`style::TITLE_SIZE`], or smaller (down to
/// [`style::MIN_TITLE_SIZE`]) where a long task name would run it past the
/// figure's edges.
fn title_size<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, width: u32) -> u32 {
    let room = width.saturating_sub(2 * style::TITLE_MARGIN);
    (style::MIN_TITLE_SIZE..=style::TITLE_SIZE)
        .rev()
        .find(|&size| {
            root.estimate_text_size(title, &text_style(size, HPos::Center, VPos::Top))
                .is_ok_and(|(w, _)| w <= room)
        })
        .unwrap_or(style::MIN_TITLE_SIZE)
}

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &Figure) -> Drawn {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    root.fill(&WHITE).map_err(e)?;
    let (width, _) = root.dim_in_pixel();
    let size = title_size(root, &figure.title, width);
    root.draw_text(
        &figure.title,
        &text_style(size, HPos::Center, VPos::Top),
        (width as i32 / 2, 8),
    )
    .map_err(e)?;
    legend(root, figure, width)?;
    let (_, body) = root.split_vertically(head_height(figure));
    match &figure.body {
        Body::Lines { panels, spread } => lines(&body, figure, panels, *spread),
        Body::Bars(bars) => bar_chart(root, &body, figure, bars),
    }
}

/// The legend, centred under the title: a row of coloured squares and
/// strategy names, then a row with a sample of each line of reference and
/// its name.
fn legend<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &Figure, width: u32) -> Drawn {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let font = TextStyle::from((FAMILY, style::TEXT_SIZE).into_font());
    let (square, sample, gap, spacing) = (12i32, 24i32, 5i32, 18i32);
    let text_width = |text: &str| root.estimate_text_size(text, &font).map_or(60, |(w, _)| w as i32);
    let row_start = |widths: &[i32]| {
        let total: i32 = widths.iter().map(|w| w + spacing).sum::<i32>() - spacing;
        (width as i32 - total).max(0) / 2
    };
    let strategies = figure.strategies();
    let widths: Vec<i32> = strategies
        .iter()
        .map(|s| square + gap + text_width(s.title()))
        .collect();
    let mut x = row_start(&widths);
    let y = style::TITLE_HEIGHT as i32 + 4;
    for (s, w) in strategies.iter().zip(&widths) {
        root.draw(&Rectangle::new(
            [(x, y), (x + square, y + square)],
            rgb(style::colour(*s)).filled(),
        ))
        .map_err(e)?;
        root.draw_text(
            s.title(),
            &text_style(style::TEXT_SIZE, HPos::Left, VPos::Center),
            (x + square + gap, y + square / 2),
        )
        .map_err(e)?;
        x += w + spacing;
    }
    let widths: Vec<i32> = figure
        .references
        .iter()
        .map(|r| sample + gap + text_width(&r.label))
        .collect();
    let mut x = row_start(&widths);
    let y = y + style::LEGEND_HEIGHT as i32;
    for (r, w) in figure.references.iter().zip(&widths) {
        let (dash, space) = style::reference_dash(r.kind);
        let mid = y + square / 2;
        root.draw(&DashedPathElement::new(
            vec![(x, mid), (x + sample, mid)],
            dash,
            space,
            rgb(style::REFERENCE).stroke_width(2),
        ))
        .map_err(e)?;
        root.draw_text(
            &r.label,
            &text_style(style::TEXT_SIZE, HPos::Left, VPos::Center),
            (x + sample + gap, mid),
        )
        .map_err(e)?;
        x += w + spacing;
    }
    Ok(())
}

fn lines<DB: DrawingBackend>(
    body: &DrawingArea<DB, Shift>,
    figure: &Figure,
    panels: &[Panel],
    spread: Spread,
) -> Drawn {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let (cols, rows) = grid(panels.len());
    let areas = body.split_evenly((rows, cols));
    let ((x0, x1), (y0, y1)) = line_ranges(panels, spread, &figure.references);
    let y_axis = style::axis(y0, y1);
    let (xd, yd) = (style::tick_decimals(x1 - x0), y_axis.decimals);
    let (x_format, y_format) = (move |v: &f64| style::tick(*v, xd), move |v: &f64| style::tick(*v, yd));
    for (area, panel) in areas.iter().zip(panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(&panel.title, (FAMILY, style::PANEL_TITLE_SIZE))
            .margin(10)
            // Room for the last x tick's label, centred on the axis' end.
            .margin_right(26)
            .x_label_area_size(36)
            .y_label_area_size(56)
            .build_cartesian_2d(x0..x1, TickedAxis::new(&y_axis))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc(figure.x_label.as_str())
            .y_desc(figure.y_label.as_str())
            .label_style((FAMILY, style::TEXT_SIZE))
            .max_light_lines(0)
            .bold_line_style(RGBColor(225, 225, 225))
            .x_labels(style::TICKS)
            .y_labels(y_axis.ticks.len())
            .x_label_formatter(&x_format)
            .y_label_formatter(&y_format)
            .draw()
            .map_err(e)?;
        let count = panel.series.len() as f64;
        for (j, series) in panel.series.iter().enumerate() {
            let c = rgb(style::colour(series.strategy));
            // Whiskers at the same x are set a little apart, so that none
            // hides another.
            let dodge = match spread {
                Spread::Band => 0.0,
                Spread::Whiskers => (j as f64 - (count - 1.0) / 2.0) * (x1 - x0) * 0.006,
            };
            let moved: Vec<super::figure::Point> = series
                .points
                .iter()
                .map(|p| super::figure::Point { x: p.x + dodge, ..*p })
                .collect();
            let points = &moved;
            match spread {
                Spread::Band if points.len() > 1 => {
                    let mut outline: Vec<(f64, f64)> = points.iter().map(|p| (p.x, p.mean + p.se)).collect();
                    outline.extend(points.iter().rev().map(|p| (p.x, p.mean - p.se)));
                    chart
                        .draw_series(std::iter::once(Polygon::new(
                            outline,
                            c.mix(style::BAND_OPACITY).filled(),
                        )))
                        .map_err(e)?;
                }
                Spread::Band => {}
                Spread::Whiskers => {
                    let cap = (x1 - x0) * 0.008;
                    for p in points.iter().filter(|p| p.se > 0.0) {
                        let (lo, hi) = (p.mean - p.se, p.mean + p.se);
                        let whisker = [
                            vec![(p.x, lo), (p.x, hi)],
                            vec![(p.x - cap, lo), (p.x + cap, lo)],
                            vec![(p.x - cap, hi), (p.x + cap, hi)],
                        ];
                        chart
                            .draw_series(
                                whisker
                                    .into_iter()
                                    .map(|path| PathElement::new(path, c.stroke_width(1))),
                            )
                            .map_err(e)?;
                    }
                }
            }
            chart
                .draw_series(std::iter::once(PathElement::new(
                    points.iter().map(|p| (p.x, p.mean)).collect::<Vec<_>>(),
                    c.stroke_width(2),
                )))
                .map_err(e)?;
            chart
                .draw_series(points.iter().map(|p| Circle::new((p.x, p.mean), 3, c.filled())))
                .map_err(e)?;
        }
        references(&mut chart, &figure.references, (x0, x1))?;
    }
    Ok(())
}

/// A value axis with our ticks ([`style::axis`]) rather than plotters' own
/// (which gave three for returns up to 1000).
struct TickedAxis {
    inner: RangedCoordf64,
    ticks: Vec<f64>,
}

impl TickedAxis {
    fn new(axis: &style::Axis) -> Self {
        Self {
            inner: (axis.lo..axis.hi).into(),
            ticks: axis.ticks.clone(),
        }
    }
}

impl Ranged for TickedAxis {
    // The labels come from the chart's formatter; this only makes the
    // axis one plotters can label.
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

/// The figure's lines of reference across a chart, each in its dash (the
/// legend names them).
fn references<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, TickedAxis>>,
    references: &[Reference],
    (x0, x1): (f64, f64),
) -> Drawn {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    for r in references {
        let (dash, space) = style::reference_dash(r.kind);
        chart
            .draw_series(std::iter::once(DashedPathElement::new(
                vec![(x0, r.value), (x1, r.value)],
                dash,
                space,
                rgb(style::REFERENCE).stroke_width(1),
            )))
            .map_err(e)?;
    }
    Ok(())
}

/// Grouped bars: one group per category, one bar per strategy, each with
/// its standard-error whisker; the categories' names under the groups.
fn bar_chart<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    body: &DrawingArea<DB, Shift>,
    figure: &Figure,
    bars: &Bars,
) -> Drawn {
    let e = |e: DrawingAreaErrorKind<DB::ErrorType>| e.to_string();
    let n = bars.categories.len();
    let (y0, y1) = bar_range(bars, &figure.references);
    let y_axis = style::axis(y0, y1);
    let (y0, y1) = (y_axis.lo, y_axis.hi);
    let yd = y_axis.decimals;
    let y_format = move |v: &f64| style::tick(*v, yd);
    // Bars rise from the axis' floor (0 for positive returns), so that a
    // longer bar is always a better agent, negative returns included.
    let floor = y0.min(0.0);
    let (x0, x1) = (-0.5, n as f64 - 0.5);
    let mut chart = ChartBuilder::on(body)
        .margin(12)
        .x_label_area_size(46)
        .y_label_area_size(64)
        .build_cartesian_2d(x0..x1, TickedAxis::new(&y_axis))
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(0)
        .x_desc(figure.x_label.as_str())
        .y_desc(figure.y_label.as_str())
        .label_style((FAMILY, style::TEXT_SIZE))
        .max_light_lines(0)
        .bold_line_style(RGBColor(225, 225, 225))
        .y_labels(y_axis.ticks.len())
        .y_label_formatter(&y_format)
        .draw()
        .map_err(e)?;
    let group = 0.8;
    let width = group / bars.bars.len().max(1) as f64;
    for (j, (strategy, values)) in bars.bars.iter().enumerate() {
        let c = rgb(style::colour(*strategy));
        for (i, value) in values.iter().enumerate() {
            let Some((mean, se)) = *value else { continue };
            let left = i as f64 - group / 2.0 + j as f64 * width;
            let right = left + width * 0.9;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(left, floor), (right, mean)],
                    c.filled(),
                )))
                .map_err(e)?;
            if se > 0.0 {
                let (mid, cap) = ((left + right) / 2.0, width * 0.2);
                let whisker = [
                    vec![(mid, mean - se), (mid, mean + se)],
                    vec![(mid - cap, mean - se), (mid + cap, mean - se)],
                    vec![(mid - cap, mean + se), (mid + cap, mean + se)],
                ];
                chart
                    .draw_series(
                        whisker
                            .into_iter()
                            .map(|path| PathElement::new(path, BLACK.stroke_width(1))),
                    )
                    .map_err(e)?;
            }
        }
    }
    if y0 < 0.0 && y1 > 0.0 {
        chart
            .draw_series(std::iter::once(PathElement::new(vec![(x0, 0.0), (x1, 0.0)], BLACK)))
            .map_err(e)?;
    }
    references(&mut chart, &figure.references, (x0, x1))?;
    for (i, label) in bars.categories.iter().enumerate() {
        let (x, y) = chart.backend_coord(&(i as f64, y0));
        root.draw_text(
            label,
            &text_style(style::TEXT_SIZE, HPos::Center, VPos::Top),
            (x, y + 6),
        )
        .map_err(e)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests;
