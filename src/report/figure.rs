//! What the report's figures show, built from the runs and drawn by
//! [`super::draw`]: learning curves (the seed mean with a shaded
//! standard-error band, one panel per delay and observability), the final
//! return against delay as grouped bars with standard-error whiskers (as
//! the paper draws it), and the final return against the masked fraction
//! rho (one panel per delay). Series are keyed by strategy, so a strategy
//! keeps its colour in every figure.

use std::collections::BTreeMap;

use super::stats::mean_se;
use super::{DelayCell, RunRecord, delay_cell};
use crate::delay::Observability;
use crate::scenario::observability_label;
use crate::strategy::Strategy;

/// A value over seeds at one x.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub x: f64,
    pub mean: f64,
    pub se: f64,
    pub seeds: usize,
}

/// One strategy's line in a panel.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub strategy: Strategy,
    pub points: Vec<Point>,
}

/// How a line's spread is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Spread {
    /// A shaded band (learning curves: many x values).
    Band,
    /// Whiskers at each point (few x values).
    Whiskers,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    pub title: String,
    pub series: Vec<Series>,
}

/// A strategy's bars: its (mean, se) in each category, `None` where it
/// has no runs.
pub type StrategyBars = (Strategy, Vec<Option<(f64, f64)>>);

/// One bar group per category (a delay), one bar per strategy.
#[derive(Clone, Debug, PartialEq)]
pub struct Bars {
    pub categories: Vec<String>,
    pub bars: Vec<StrategyBars>,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Body {
    /// Panels of lines; all panels share the y axis.
    Lines {
        panels: Vec<Panel>,
        spread: Spread,
    },
    Bars(Bars),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// The file name, without extension.
    pub name: String,
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub body: Body,
}

impl Figure {
    /// The strategies it shows, in [`Strategy::ALL`]'s order (the legend).
    pub fn strategies(&self) -> Vec<Strategy> {
        let shown: Vec<Strategy> = match &self.body {
            Body::Lines { panels, .. } => panels
                .iter()
                .flat_map(|p| p.series.iter().map(|s| s.strategy))
                .collect(),
            Body::Bars(bars) => bars.bars.iter().map(|b| b.0).collect(),
        };
        Strategy::ALL.into_iter().filter(|s| shown.contains(s)).collect()
    }
}

/// Per strategy (in [`Strategy::ALL`]'s order), per x (scaled to an
/// integer), the seeds' values.
type ByStrategy = BTreeMap<(usize, Strategy), BTreeMap<i64, Vec<f64>>>;

fn order(strategy: Strategy) -> usize {
    Strategy::ALL.iter().position(|&s| s == strategy).unwrap_or(usize::MAX)
}

fn to_points(values: BTreeMap<i64, Vec<f64>>, scale: f64) -> Vec<Point> {
    values
        .into_iter()
        .map(|(x, ys)| {
            let (mean, se) = mean_se(&ys);
            Point {
                x: x as f64 / scale,
                mean,
                se,
                seeds: ys.len(),
            }
        })
        .collect()
}

fn panel_title(delay: &DelayCell, obs: &str) -> String {
    if obs == "full" {
        format!("d = {delay}")
    } else {
        format!("d = {delay}, {obs}")
    }
}

/// The learning curves of `task`: one panel per (delay, observability),
/// in each the evaluation return against agent steps per strategy.
pub fn curves(runs: &[RunRecord], task: &str, slug: &str) -> Option<Figure> {
    type PanelKey = (DelayCell, String);
    let mut by: BTreeMap<PanelKey, ByStrategy> = BTreeMap::new();
    for r in runs.iter().filter(|r| r.meta.task == task) {
        let key = (
            delay_cell(&r.meta.eval_delay),
            observability_label(&r.meta.observability),
        );
        let strategy = r.meta.strategy;
        let series = by
            .entry(key)
            .or_default()
            .entry((order(strategy), strategy))
            .or_default();
        for e in &r.meta.evaluations {
            series.entry(e.env_steps as i64).or_default().push(e.mean_return);
        }
    }
    let panels: Vec<Panel> = by
        .into_iter()
        .map(|((delay, obs), series)| Panel {
            title: panel_title(&delay, &obs),
            series: series
                .into_iter()
                .map(|((_, strategy), values)| Series {
                    strategy,
                    points: to_points(values, 1.0),
                })
                .collect(),
        })
        .collect();
    (!panels.is_empty()).then(|| Figure {
        name: format!("curves-{slug}"),
        title: format!("{task}: learning curves (seed mean, shaded: standard error)"),
        x_label: "agent steps".into(),
        y_label: "evaluation return".into(),
        body: Body::Lines {
            panels,
            spread: Spread::Band,
        },
    })
}

/// The final return of `task` against delay (runs with full
/// observability), as grouped bars: one group per delay, one bar per
/// strategy. `None` with fewer than two delays or no runs.
pub fn delay_bars(runs: &[RunRecord], task: &str, slug: &str) -> Option<Figure> {
    let mut by: BTreeMap<(usize, Strategy), BTreeMap<DelayCell, Vec<f64>>> = BTreeMap::new();
    for r in runs
        .iter()
        .filter(|r| r.meta.task == task && r.meta.observability == Observability::Full)
    {
        if let Some(ret) = r.final_return() {
            by.entry((order(r.meta.strategy), r.meta.strategy))
                .or_default()
                .entry(delay_cell(&r.meta.eval_delay))
                .or_default()
                .push(ret);
        }
    }
    let mut categories: Vec<DelayCell> = by.values().flat_map(|m| m.keys().cloned()).collect();
    categories.sort();
    categories.dedup();
    if categories.len() < 2 {
        return None;
    }
    let bars = by
        .into_iter()
        .map(|((_, strategy), cells)| {
            let values = categories.iter().map(|c| cells.get(c).map(|ys| mean_se(ys))).collect();
            (strategy, values)
        })
        .collect();
    Some(Figure {
        name: format!("delay-{slug}"),
        title: format!("{task}: final return against delay (mean, whiskers: standard error)"),
        x_label: "delay (steps)".into(),
        y_label: "final return".into(),
        body: Body::Bars(Bars {
            categories: categories.iter().map(ToString::to_string).collect(),
            bars,
        }),
    })
}

/// The final return of `task` against the masked fraction rho (0 for full
/// observability), one panel per delay. `None` unless some run masks.
pub fn masking(runs: &[RunRecord], task: &str, slug: &str) -> Option<Figure> {
    let of_task = || runs.iter().filter(|r| r.meta.task == task);
    if !of_task().any(|r| matches!(r.meta.observability, Observability::VelocityMask { .. })) {
        return None;
    }
    let mut by: BTreeMap<DelayCell, ByStrategy> = BTreeMap::new();
    for r in of_task() {
        let rho = match r.meta.observability {
            Observability::Full => 0.0,
            Observability::VelocityMask { rho, .. } => rho,
        };
        if let Some(ret) = r.final_return() {
            by.entry(delay_cell(&r.meta.eval_delay))
                .or_default()
                .entry((order(r.meta.strategy), r.meta.strategy))
                .or_default()
                .entry((rho * 1000.0).round() as i64)
                .or_default()
                .push(ret);
        }
    }
    let panels = by
        .into_iter()
        .map(|(delay, series)| Panel {
            title: format!("d = {delay}"),
            series: series
                .into_iter()
                .map(|((_, strategy), values)| Series {
                    strategy,
                    points: to_points(values, 1000.0),
                })
                .collect(),
        })
        .collect();
    Some(Figure {
        name: format!("masking-{slug}"),
        title: format!("{task}: final return against masked fraction (mean, whiskers: standard error)"),
        x_label: "rho (fraction of velocities masked)".into(),
        y_label: "final return".into(),
        body: Body::Lines {
            panels,
            spread: Spread::Whiskers,
        },
    })
}

/// The x and y ranges of line panels (shared by all panels): the points
/// with their standard errors, and room at the sides for whiskers.
pub fn line_ranges(panels: &[Panel], spread: Spread) -> ((f64, f64), (f64, f64)) {
    let points = || {
        panels
            .iter()
            .flat_map(|p| p.series.iter().flat_map(|s| s.points.iter()))
    };
    let (mut x0, mut x1, mut y0, mut y1) = (f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY);
    for p in points() {
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.mean - p.se);
        y1 = y1.max(p.mean + p.se);
    }
    let x_pad = match spread {
        Spread::Band => 0.0,
        Spread::Whiskers => 0.04,
    };
    (padded(x0, x1, x_pad), padded(y0, y1, 0.05))
}

/// The y range of bars: their tops with whiskers, and zero (bars stand on
/// it).
pub fn bar_range(bars: &Bars) -> (f64, f64) {
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for (_, values) in &bars.bars {
        for &(mean, se) in values.iter().flatten() {
            lo = lo.min(mean - se);
            hi = hi.max(mean + se);
        }
    }
    padded(lo, hi, 0.05)
}

/// `lo..hi` widened by `pad` of its span on each side; a unit span around
/// a single value; 0..1 where nothing is finite.
fn padded(lo: f64, hi: f64, pad: f64) -> (f64, f64) {
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    if (hi - lo).abs() < 1e-9 {
        return (lo - 1.0, hi + 1.0);
    }
    let p = (hi - lo) * pad;
    (lo - p, hi + p)
}
