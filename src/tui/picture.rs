//! Camera pictures on a terminal: each cell shows two pixels, one above the
//! other, as an upper half block with the top pixel's colour in front and
//! the bottom one's behind. The picture is scaled (nearest pixel) to the
//! largest square that fits, keeping its proportions.

use ratatui::buffer::Buffer;
use ratatui::layout::Rect;
use ratatui::style::Color;
use ratatui::widgets::{Block, Widget};

use crate::env::FrameShape;
use crate::env::pixels::CHANNELS;

pub struct Picture<'a> {
    /// Height x width x RGB bytes; empty draws nothing.
    pub pixels: &'a [u8],
    pub shape: FrameShape,
    pub block: Block<'a>,
}

/// A decoded picture (floating point, 0 to 255, unclamped) as bytes.
pub fn to_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().map(|&v| v.round().clamp(0.0, 255.0) as u8).collect()
}

impl Widget for Picture<'_> {
    fn render(self, area: Rect, buf: &mut Buffer) {
        let inner = self.block.inner(area);
        self.block.render(area, buf);
        let FrameShape { height, width, .. } = self.shape;
        if self.pixels.len() != self.shape.len() || height == 0 || width == 0 || inner.is_empty() {
            return;
        }
        // Cells across and down such that the pixel grid (two per cell
        // vertically) keeps the picture's aspect.
        let scale = (f64::from(inner.width) / width as f64).min(f64::from(inner.height) * 2.0 / height as f64);
        let cols = ((width as f64 * scale).floor() as u16).max(1);
        let rows = ((height as f64 * scale / 2.0).floor() as u16).max(1);
        let left = inner.x + (inner.width - cols) / 2;
        let top = inner.y + (inner.height - rows) / 2;
        let pixel = |row: usize, col: usize| {
            let at = (row * width + col) * CHANNELS;
            Color::Rgb(self.pixels[at], self.pixels[at + 1], self.pixels[at + 2])
        };
        for cy in 0..rows {
            for cx in 0..cols {
                let col = (usize::from(cx) * width / usize::from(cols)).min(width - 1);
                let upper = (usize::from(cy) * 2 * height / (usize::from(rows) * 2)).min(height - 1);
                let lower = ((usize::from(cy) * 2 + 1) * height / (usize::from(rows) * 2)).min(height - 1);
                if let Some(cell) = buf.cell_mut((left + cx, top + cy)) {
                    cell.set_char('▀').set_fg(pixel(upper, col)).set_bg(pixel(lower, col));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_cell_holds_the_pixel_above_and_the_pixel_below() {
        // 2 x 2: red, green on top; blue, white below.
        let pixels = [255, 0, 0, 0, 255, 0, 0, 0, 255, 255, 255, 255];
        let shape = FrameShape::square(2);
        let mut buf = Buffer::empty(Rect::new(0, 0, 2, 1));
        Picture {
            pixels: &pixels,
            shape,
            block: Block::new(),
        }
        .render(buf.area, &mut buf);
        let cell = &buf[(0, 0)];
        assert_eq!(
            (cell.symbol(), cell.fg, cell.bg),
            ("▀", Color::Rgb(255, 0, 0), Color::Rgb(0, 0, 255))
        );
        let cell = &buf[(1, 0)];
        assert_eq!((cell.fg, cell.bg), (Color::Rgb(0, 255, 0), Color::Rgb(255, 255, 255)));
    }

    #[test]
    fn a_square_picture_stays_square_and_centred() {
        let shape = FrameShape::square(64);
        let pixels = vec![128; shape.len()];
        let mut buf = Buffer::empty(Rect::new(0, 0, 30, 10));
        Picture {
            pixels: &pixels,
            shape,
            block: Block::new(),
        }
        .render(buf.area, &mut buf);
        // 10 rows are 20 pixels: 20 columns wide, 5 blank columns each side.
        let drawn: Vec<u16> = (0..30).filter(|&x| buf[(x, 0)].symbol() == "▀").collect();
        assert_eq!(drawn, (5..25).collect::<Vec<u16>>());
    }

    #[test]
    fn decoded_values_are_clamped_to_bytes() {
        assert_eq!(to_bytes(&[-3.0, 12.4, 300.0]), [0, 12, 255]);
    }
}
