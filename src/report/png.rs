//! The report's line charts as PNG images (plotters' bitmap backend drawing
//! into memory, encoded with the `png` crate the pixel observations use, so
//! that plotters' own encoder and the `image` crate stay out of the build),
//! with the same layout and colours as the SVG ones. Text is drawn with the
//! bundled DejaVu Sans, so the images do not depend on system fonts.

use std::path::Path;
use std::sync::Once;

use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use super::{COLOURS, Series, chart_ranges};

const FONT: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Why a figure could not be drawn.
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

fn colour(hex: &str) -> RGBColor {
    let channel = |i: usize| u8::from_str_radix(&hex[i..i + 2], 16).unwrap_or(0);
    RGBColor(channel(1), channel(3), channel(5))
}

/// Draws `series` into a 720 x 440 PNG at `path`.
pub fn line_chart_png(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
) -> Result<(), FigureError> {
    register();
    let fail = |e: &dyn std::fmt::Display| FigureError {
        path: path.display().to_string(),
        message: e.to_string(),
    };
    let ((x0, x1), (y0, y1)) = chart_ranges(series);
    let mut pixels = vec![0u8; WIDTH as usize * HEIGHT as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| fail(&e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, (FAMILY, 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(|e| fail(&e))?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FAMILY, 12))
            .light_line_style(WHITE)
            .x_labels(5)
            .y_labels(5)
            .draw()
            .map_err(|e| fail(&e))?;
        for (i, s) in series.iter().enumerate() {
            let c = colour(COLOURS[i % COLOURS.len()]);
            chart
                .draw_series(LineSeries::new(s.points.iter().copied(), c.stroke_width(2)))
                .map_err(|e| fail(&e))?
                .label(s.label.clone())
                .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], c.filled()));
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 3, c.filled())))
                .map_err(|e| fail(&e))?;
        }
        chart
            .configure_series_labels()
            .label_font((FAMILY, 12))
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()
            .map_err(|e| fail(&e))?;
        root.present().map_err(|e| fail(&e))?;
    }
    let shape = crate::env::FrameShape {
        height: HEIGHT as usize,
        width: WIDTH as usize,
    };
    crate::env::pixels::write_png(path, &pixels, shape).map_err(|e| fail(&e))
}

/// The chart's size in pixels.
const WIDTH: u32 = 720;
const HEIGHT: u32 = 440;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_chart_is_a_png_of_the_stated_size_with_its_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("chart.png");
        let series = vec![
            Series {
                label: "extended d=2".into(),
                points: vec![(0.0, -1200.0), (2000.0, -800.0), (4000.0, -300.0)],
            },
            Series {
                label: "latent d=2".into(),
                points: vec![(0.0, -1250.0), (4000.0, -900.0)],
            },
        ];
        line_chart_png(&path, "toy/pendulum: learning curves", "env steps", "return", &series).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // IHDR: width and height, big-endian.
        assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 720);
        assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 440);
        // Not a blank image: it compresses worse than white alone would.
        assert!(bytes.len() > 5_000, "{} bytes", bytes.len());
    }

    #[test]
    fn an_unwritable_path_is_an_error_that_names_it() {
        let e = line_chart_png(Path::new("/no/such/dir/x.png"), "t", "x", "y", &[]).unwrap_err();
        assert!(e.to_string().contains("/no/such/dir/x.png"), "{e}");
    }
}
