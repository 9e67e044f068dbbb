//! The figures drawn: layout, colours, ticks, titles, lines of reference.

use super::super::figure::{Point, ReferenceKind, Series};
use super::*;
use crate::strategy::Strategy;

fn point(x: f64, mean: f64) -> Point {
    Point {
        x,
        mean,
        se: 5.0,
        seeds: 3,
    }
}

fn curves(panels: usize) -> Figure {
    Figure {
        name: "curves-test".into(),
        title: "test: learning curves".into(),
        x_label: "agent steps".into(),
        y_label: "evaluation return".into(),
        body: Body::Lines {
            panels: (0..panels)
                .map(|d| Panel {
                    title: format!("d = {d}"),
                    series: vec![
                        Series {
                            strategy: Strategy::Extended,
                            points: vec![point(0.0, -900.0), point(2000.0, -400.0), point(4000.0, -200.0)],
                        },
                        Series {
                            strategy: Strategy::DcAc,
                            points: vec![point(0.0, -1000.0), point(4000.0, -600.0)],
                        },
                    ],
                })
                .collect(),
            spread: Spread::Band,
        },
        references: Vec::new(),
    }
}

fn pixel(png: &[u8], width: usize, x: usize, y: usize) -> [u8; 3] {
    let decoder = ::png::Decoder::new(std::io::Cursor::new(png));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    reader.next_frame(&mut buf).unwrap();
    let i = (y * width + x) * 3;
    [buf[i], buf[i + 1], buf[i + 2]]
}

#[test]
fn panels_are_laid_out_in_rows_of_three() {
    let head = style::TITLE_HEIGHT + style::LEGEND_HEIGHT;
    assert_eq!(size(&curves(1)), (style::CHART.0, head + style::CHART.1));
    assert_eq!(size(&curves(2)), (2 * style::PANEL.0, head + style::PANEL.1));
    assert_eq!(size(&curves(3)), (3 * style::PANEL.0, head + style::PANEL.1));
    assert_eq!(size(&curves(4)), (3 * style::PANEL.0, head + 2 * style::PANEL.1));
}

#[test]
fn the_svg_has_the_panels_titles_integer_ticks_and_the_strategies_colours() {
    let svg = svg(&curves(2)).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..80]);
    for text in ["d = 0", "d = 1", "Extended", "DC/AC", "2000", "agent steps"] {
        // plotters writes each text on a line of its own.
        assert!(svg.contains(&format!(">\n{text}\n</text>")), "{text} missing: {svg}");
    }
    assert!(!svg.contains("2000.0"), "ticks with decimals");
    let hex = |c: Rgb| format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
    for s in [Strategy::Extended, Strategy::DcAc] {
        assert!(svg.contains(&hex(style::colour(s))), "{s:?}'s colour");
    }
    // The same figure twice: the same bytes.
    assert_eq!(svg, super::svg(&curves(2)).unwrap());
}

#[test]
fn bars_are_drawn_in_the_strategies_colours() {
    let figure = Figure {
        name: "delay-test".into(),
        title: "test: final return against delay".into(),
        x_label: "delay (steps)".into(),
        y_label: "final return".into(),
        body: Body::Bars(Bars {
            categories: vec!["2".into(), "10".into()],
            bars: vec![
                (Strategy::Extended, vec![Some((800.0, 20.0)), Some((600.0, 30.0))]),
                (Strategy::Latent, vec![Some((700.0, 10.0)), None]),
            ],
        }),
        references: Vec::new(),
    };
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("bars.png");
    png(&path, &figure).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (width, height) = size(&figure);
    // Count the pixels of each strategy's colour: both have bars.
    let decoder = ::png::Decoder::new(std::io::Cursor::new(&bytes));
    let mut reader = decoder.read_info().unwrap();
    assert_eq!((reader.info().width, reader.info().height), (width, height));
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    reader.next_frame(&mut buf).unwrap();
    for s in [Strategy::Extended, Strategy::Latent] {
        let c = style::colour(s);
        let count = buf.chunks(3).filter(|p| p == &[c.0, c.1, c.2]).count();
        assert!(count > 1000, "{s:?}: {count} pixels");
    }
    // The top-left corner is the white background.
    assert_eq!(pixel(&bytes, width as usize, 1, 1), [255, 255, 255]);
}

#[test]
fn lines_of_reference_are_dashed_across_every_panel_and_named_once_in_a_legend_row_of_their_own() {
    let mut figure = curves(2);
    let plain = size(&figure);
    figure.references = vec![
        Reference {
            kind: ReferenceKind::Random,
            label: "random policy (-1100)".into(),
            value: -1100.0,
        },
        Reference {
            kind: ReferenceKind::Undelayed,
            label: "undelayed agent (-150)".into(),
            value: -150.0,
        },
    ];
    assert_eq!(size(&figure), (plain.0, plain.1 + style::LEGEND_HEIGHT));
    assert_ne!(
        style::reference_dash(ReferenceKind::Random),
        style::reference_dash(ReferenceKind::Undelayed)
    );
    let svg = svg(&figure).unwrap();
    for label in ["random policy (-1100)", "undelayed agent (-150)"] {
        assert_eq!(
            svg.matches(&format!(">\n{label}\n</text>")).count(),
            1,
            "{label}: once, in the legend"
        );
    }
    let hex = |c: Rgb| format!("#{:02X}{:02X}{:02X}", c.0, c.1, c.2);
    assert!(svg.contains(&hex(style::REFERENCE)), "the lines' colour");
    // Both lie outside the points (-1005 to -195 with their errors), so
    // the y axis grows to show them.
    let ((_, _), (y0, y1)) = match &figure.body {
        Body::Lines { panels, spread } => line_ranges(panels, *spread, &figure.references),
        Body::Bars(_) => unreachable!(),
    };
    assert!(y0 < -1100.0 && y1 > -150.0, "{y0}..{y1}");
    let (b0, b1) = bar_range(
        &Bars {
            categories: vec!["2".into()],
            bars: vec![(Strategy::Extended, vec![Some((400.0, 10.0))])],
        },
        &[Reference {
            kind: ReferenceKind::Undelayed,
            label: "undelayed agent (900)".into(),
            value: 900.0,
        }],
    );
    assert!(b0 <= 0.0 && b1 > 900.0, "{b0}..{b1}");
}

/// The columns of the PNG at `path` that hold any non-white pixel in
/// the title band: (first, last).
fn title_ink(path: &Path, width: usize) -> (usize, usize) {
    let bytes = std::fs::read(path).unwrap();
    let inked: Vec<usize> = (0..width)
        .filter(|&x| (2..style::TITLE_HEIGHT as usize - 2).any(|y| pixel(&bytes, width, x, y) != [255, 255, 255]))
        .collect();
    (*inked.first().unwrap(), *inked.last().unwrap())
}

#[test]
fn a_title_too_long_for_the_figure_is_shrunk_to_fit_and_a_short_one_is_not() {
    let tmp = tempfile::tempdir().unwrap();
    let mut figure = curves(1);
    figure.title =
        "gym/HumanoidStandup-v4: final return against masked fraction (mean, whiskers: standard error)".into();
    let width = size(&figure).0 as usize;
    let path = tmp.path().join("long.png");
    png(&path, &figure).unwrap();
    let (first, last) = title_ink(&path, width);
    let margin = style::TITLE_MARGIN as usize / 2;
    assert!(
        first >= margin && last < width - margin,
        "ink from {first} to {last} of {width}"
    );
    // The title is the first text of the SVG.
    let title_font = |figure: &Figure| -> f64 {
        let svg = svg(figure).unwrap();
        let at = svg.find("font-size=\"").unwrap() + "font-size=\"".len();
        svg[at..at + svg[at..].find('"').unwrap()].parse().unwrap()
    };
    let long = title_font(&figure);
    figure.title = "short".into();
    let short = title_font(&figure);
    assert!(long < short, "{long} against {short}");
}

#[test]
fn an_unwritable_path_is_an_error_that_names_it() {
    let err = png(Path::new("/nonexistent-dir/x.png"), &curves(1)).unwrap_err();
    assert!(err.to_string().contains("/nonexistent-dir/x.png"), "{err}");
}

/// Pixels of `strategy`'s colour in a PNG of `figure`.
fn colour_pixels(figure: &Figure, strategy: Strategy) -> usize {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("f.png");
    png(&path, figure).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let decoder = ::png::Decoder::new(std::io::Cursor::new(&bytes));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    reader.next_frame(&mut buf).unwrap();
    let c = style::colour(strategy);
    buf.chunks(3).filter(|p| p == &[c.0, c.1, c.2]).count()
}

fn bars(values: [(f64, f64); 2]) -> Figure {
    Figure {
        name: "bars-test".into(),
        title: "test".into(),
        x_label: "delay (steps)".into(),
        y_label: "final return".into(),
        body: Body::Bars(Bars {
            categories: vec!["5".into()],
            bars: vec![
                (Strategy::Extended, vec![Some(values[0])]),
                (Strategy::DcAc, vec![Some(values[1])]),
            ],
        }),
        references: Vec::new(),
    }
}

/// Bars rise from the axis' floor, so a longer bar is a better agent for
/// negative returns too (they once hung down from 0, the worse agent's
/// longer); the axis holds every whisker and has five ticks or more, each
/// labelled.
#[test]
fn the_better_agents_bar_is_the_longer_one_and_the_axis_holds_every_whisker() {
    for (better, worse) in [((-200.0, 20.0), (-900.0, 50.0)), ((900.0, 20.0), (300.0, 60.0))] {
        let figure = bars([better, worse]);
        let (extended, dcac) = (
            colour_pixels(&figure, Strategy::Extended),
            colour_pixels(&figure, Strategy::DcAc),
        );
        assert!(
            extended > dcac,
            "{better:?} against {worse:?}: {extended} and {dcac} pixels"
        );
        let Body::Bars(b) = &figure.body else { unreachable!() };
        let axis = style::axis(bar_range(b, &[]).0, bar_range(b, &[]).1);
        for (mean, se) in [better, worse] {
            assert!(axis.lo <= mean - se && axis.hi >= mean + se, "{axis:?}");
        }
        assert!(axis.ticks.len() >= style::MIN_TICKS, "{axis:?}");
        let svg = svg(&figure).unwrap();
        for tick in &axis.ticks {
            let label = style::tick(*tick, axis.decimals);
            assert!(svg.contains(&format!(">\n{label}\n</text>")), "the tick {label}: {svg}");
        }
    }
    // A whisker above the task's best (DC/AC once at 1000 with its whisker
    // hidden) is inside the axis.
    let figure = bars([(990.0, 30.0), (980.0, 25.0)]);
    let Body::Bars(b) = &figure.body else { unreachable!() };
    let (lo, hi) = bar_range(b, &[]);
    let axis = style::axis(lo, hi);
    assert!(axis.hi >= 1020.0 && axis.lo <= 0.0, "{axis:?}");
}
