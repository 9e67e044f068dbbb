//! What the report's figures show, built from the runs and drawn by
//! [`super::draw`]: learning curves (the seed mean with a shaded
//! standard-error band, one panel per delay and observability), the final
//! return against delay as grouped bars with standard-error whiskers (as
//! the paper draws it), the final return against the masked fraction
//! rho (one panel per delay), and the Eval grids' returns by evaluated
//! delay (grouped bars, a figure per training delay). Series are keyed by
//! strategy, so a strategy keeps its colour in every figure. Each figure
//! can carry lines of reference across its charts: the random policy's
//! return and the undelayed agent's, the two ends of the normalised scale.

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

/// What a line of reference stands for (each is drawn in a dash of its
/// own, [`super::style::reference_dash`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceKind {
    /// The random policy's mean return: 0 on the normalised scale.
    Random,
    /// The undelayed agent's final return: 1 on the normalised scale.
    Undelayed,
}

/// A horizontal line across every chart of a figure, named in its legend.
#[derive(Clone, Debug, PartialEq)]
pub struct Reference {
    pub kind: ReferenceKind,
    pub label: String,
    pub value: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// The file name, without extension.
    pub name: String,
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub body: Body,
    pub references: Vec<Reference>,
}

/// The lines of reference for `task`'s figures: the random policy's mean
/// return (where it was measured) and the undelayed agent's final return
/// (where its runs are among `runs`: [`super::undelayed_return`]).
pub fn references(runs: &[RunRecord], task: &str, random: Option<f64>) -> Vec<Reference> {
    let random = random.map(|value| Reference {
        kind: ReferenceKind::Random,
        label: format!("random policy ({value:.0})"),
        value,
    });
    let undelayed = super::undelayed_return(runs, task).map(|value| Reference {
        kind: ReferenceKind::Undelayed,
        label: format!("undelayed agent ({value:.0})"),
        value,
    });
    random.into_iter().chain(undelayed).collect()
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
        references: Vec::new(),
    })
}

/// Each strategy's bars: the (mean, se) of its values in each of
/// `categories`, `None` where it has none.
fn strategy_bars<K: Ord>(
    cells: BTreeMap<(usize, Strategy), BTreeMap<K, Vec<f64>>>,
    categories: &[K],
) -> Vec<StrategyBars> {
    cells
        .into_iter()
        .map(|((_, strategy), values)| {
            let values = categories.iter().map(|c| values.get(c).map(|ys| mean_se(ys))).collect();
            (strategy, values)
        })
        .collect()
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
    let bars = strategy_bars(by, &categories);
    Some(Figure {
        name: format!("delay-{slug}"),
        title: format!("{task}: final return against delay (mean, whiskers: standard error)"),
        x_label: "delay (steps)".into(),
        y_label: "final return".into(),
        body: Body::Bars(Bars {
            categories: categories.iter().map(ToString::to_string).collect(),
            bars,
        }),
        references: Vec::new(),
    })
}

/// The final return of `task` against the masked fraction rho (0 for full
/// observability), one panel per delay that some run masks at. `None`
/// unless some run masks.
pub fn masking(runs: &[RunRecord], task: &str, slug: &str) -> Option<Figure> {
    let of_task = || runs.iter().filter(|r| r.meta.task == task);
    // A panel per delay that ran masked; a delay that did not (the
    // undelayed reference) is a line of reference, not a panel.
    let masked: Vec<DelayCell> = of_task()
        .filter(|r| r.meta.observability != Observability::Full)
        .map(|r| delay_cell(&r.meta.eval_delay))
        .collect();
    if masked.is_empty() {
        return None;
    }
    let mut by: BTreeMap<DelayCell, ByStrategy> = BTreeMap::new();
    for r in of_task().filter(|r| masked.contains(&delay_cell(&r.meta.eval_delay))) {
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
        references: Vec::new(),
    })
}

/// The evaluations of `task`'s checkpoints at other delays (Eval grids'
/// `eval.json`) as grouped bars, one figure per delay the checkpoints
/// trained at: a group per evaluated delay (and observability), a bar per
/// strategy, the mean over the evaluated checkpoints with its standard
/// error.
pub fn eval_bars(results: &[crate::eval::EvalResult], task: &str, slug: &str) -> Vec<Figure> {
    use super::evals::{Cell, Column, column_key, delay_size, gather};
    let Some(rows) = gather(results).remove(task) else {
        return Vec::new();
    };
    // A figure per training delay and way of evaluating (action mode,
    // episodes): bars average only like with like, as the table's cells.
    type Cells = BTreeMap<(usize, Strategy), BTreeMap<Column, Cell>>;
    let mut by: BTreeMap<(usize, String, String, usize), Cells> = BTreeMap::new();
    for (row, cells) in rows {
        by.entry((
            delay_size(&row.trained),
            row.trained.clone(),
            row.mode.clone(),
            row.episodes,
        ))
        .or_default()
        .insert((row.order, row.strategy), cells);
    }
    let kinds: std::collections::BTreeSet<(String, usize)> = by.keys().map(|(_, _, m, e)| (m.clone(), *e)).collect();
    by.into_iter()
        .map(|((_, trained, mode, episodes), cells)| {
            let mut categories: Vec<Column> = cells.values().flat_map(|c| c.keys().cloned()).collect();
            categories.sort_by_key(column_key);
            categories.dedup();
            let bars = cells
                .into_iter()
                .map(|((_, strategy), values)| {
                    let values = categories.iter().map(|c| values.get(c).map(Cell::mean_se)).collect();
                    (strategy, values)
                })
                .collect();
            // "uniform 0-10" names the file "...-trained-uniform-0-10".
            let file_part = trained
                .split(|c: char| !c.is_ascii_alphanumeric())
                .filter(|part| !part.is_empty())
                .collect::<Vec<_>>()
                .join("-");
            let kind = if kinds.len() > 1 {
                format!("-{mode}-{episodes}ep")
            } else {
                String::new()
            };
            Figure {
                name: format!("evals-{slug}-trained-{file_part}{kind}"),
                title: format!(
                    "{task} trained at d = {trained}: return by evaluated delay ({mode} actions, {episodes} episodes; mean over checkpoints, whiskers: standard error)"
                ),
                x_label: "evaluated delay (steps)".into(),
                y_label: "evaluation return".into(),
                body: Body::Bars(Bars {
                    categories: categories
                        .iter()
                        .map(|(delay, obs)| {
                            if obs == "full" {
                                delay.clone()
                            } else {
                                format!("{delay}, {obs}")
                            }
                        })
                        .collect(),
                    bars,
                }),
                references: Vec::new(),
            }
        })
        .collect()
}

/// The x and y ranges of line panels (shared by all panels): the points
/// with their standard errors and the lines of reference, and room at the
/// sides for whiskers.
pub fn line_ranges(panels: &[Panel], spread: Spread, references: &[Reference]) -> ((f64, f64), (f64, f64)) {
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
    for r in references {
        y0 = y0.min(r.value);
        y1 = y1.max(r.value);
    }
    let x_pad = match spread {
        Spread::Band => 0.0,
        Spread::Whiskers => 0.04,
    };
    (padded(x0, x1, x_pad), padded(y0, y1, 0.05))
}

/// The y range of bars: their tops with every whisker, the lines of
/// reference, and zero below positive returns (bars stand on the axis'
/// floor: 0 for positive returns, the lowest whisker's end below it for
/// negative ones, so that a longer bar is always the better agent).
pub fn bar_range(bars: &Bars, references: &[Reference]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in references {
        lo = lo.min(r.value);
        hi = hi.max(r.value);
    }
    for (_, values) in &bars.bars {
        for &(mean, se) in values.iter().flatten() {
            lo = lo.min(mean - se);
            hi = hi.max(mean + se);
        }
    }
    padded(lo.min(0.0), hi, 0.05)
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::{EvalRecord, read_meta};
    use crate::delay::DelaySpec;
    use crate::env::MaskMode;

    /// A finished run of `strategy` at delay `d` with `rho` of the
    /// velocities masked, whose last evaluation returned `ret`: the shipped
    /// pendulum checkpoint's meta, changed.
    fn run(strategy: Strategy, d: usize, rho: Option<f64>, ret: f64) -> RunRecord {
        let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("checkpoints/pendulum/checkpoint");
        let mut meta = read_meta(&shipped).unwrap();
        meta.strategy = strategy;
        meta.eval_delay = DelaySpec::Constant(d);
        meta.observability = rho.map_or(Observability::Full, |rho| Observability::VelocityMask {
            rho,
            mode: MaskMode::default(),
            seed: 0,
        });
        meta.evaluations = vec![EvalRecord {
            env_steps: meta.train.env_steps,
            episodes: 5,
            mean_return: ret,
            std_return: 1.0,
        }];
        RunRecord {
            dir: "run".into(),
            meta,
        }
    }

    #[test]
    fn masking_draws_a_panel_per_masked_delay_and_leaves_the_undelayed_runs_to_the_references() {
        let task = run(Strategy::Extended, 0, None, 0.0).meta.task;
        let runs = [
            // The undelayed reference: full observability only.
            run(Strategy::Agnostic, 0, None, 900.0),
            run(Strategy::Extended, 5, None, 800.0),
            run(Strategy::Extended, 5, Some(1.0), 600.0),
            run(Strategy::DcAc, 5, None, 850.0),
            run(Strategy::DcAc, 5, Some(1.0), 200.0),
        ];
        let figure = masking(&runs, &task, "t").unwrap();
        let Body::Lines { panels, .. } = &figure.body else {
            panic!("lines expected");
        };
        assert_eq!(panels.len(), 1, "{panels:?}");
        assert_eq!(panels[0].title, "d = 5");
        let xs = |s: &Series| s.points.iter().map(|p| (p.x, p.mean)).collect::<Vec<_>>();
        assert_eq!(panels[0].series.len(), 2);
        assert_eq!(xs(&panels[0].series[0]), [(0.0, 800.0), (1.0, 600.0)]);
        assert_eq!(xs(&panels[0].series[1]), [(0.0, 850.0), (1.0, 200.0)]);
        // Nothing masked, no figure.
        assert!(masking(&runs[..2], &task, "t").is_none());
        // The undelayed run is the reference line instead.
        let references = references(&runs, &task, Some(-10.0));
        assert_eq!(
            references.iter().map(|r| r.value).collect::<Vec<_>>(),
            [-10.0, 900.0],
            "{references:?}"
        );
    }
}
