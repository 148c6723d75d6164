//! Small raster drawing helpers: rectangles, lines, arrows and 8x8 bitmap
//! text, for pictures people look at.

use font8x8::UnicodeFonts;
use image::{Rgb, RgbImage};

pub const BLACK: Rgb<u8> = Rgb([0, 0, 0]);
pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);

pub fn fill_rect(img: &mut RgbImage, x: i64, y: i64, w: i64, h: i64, color: Rgb<u8>) {
    let (iw, ih) = (img.width() as i64, img.height() as i64);
    for yy in y.max(0)..(y + h).min(ih) {
        for xx in x.max(0)..(x + w).min(iw) {
            img.put_pixel(xx as u32, yy as u32, color);
        }
    }
}

fn plot(img: &mut RgbImage, x: i64, y: i64, thickness: i64, color: Rgb<u8>) {
    let r = thickness / 2;
    fill_rect(img, x - r, y - r, thickness, thickness, color);
}

/// A straight line of `thickness` pixels (Bresenham).
pub fn line(img: &mut RgbImage, (x0, y0): (i64, i64), (x1, y1): (i64, i64), thickness: i64, color: Rgb<u8>) {
    let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
    let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
    let (mut x, mut y, mut err) = (x0, y0, dx + dy);
    loop {
        plot(img, x, y, thickness, color);
        if x == x1 && y == y1 {
            break;
        }
        let e2 = 2 * err;
        if e2 >= dy {
            err += dy;
            x += sx;
        }
        if e2 <= dx {
            err += dx;
            y += sy;
        }
    }
}

/// A line from `from` to `to` with an arrowhead at `to`.
pub fn arrow(img: &mut RgbImage, from: (i64, i64), to: (i64, i64), head: f64, thickness: i64, color: Rgb<u8>) {
    line(img, from, to, thickness, color);
    let (dx, dy) = ((to.0 - from.0) as f64, (to.1 - from.1) as f64);
    let len = dx.hypot(dy).max(1e-9);
    let (ux, uy) = (dx / len, dy / len);
    for side in [-1.0, 1.0] {
        let (bx, by) = (-ux * head - side * uy * head * 0.6, -uy * head + side * ux * head * 0.6);
        line(img, to, (to.0 + bx.round() as i64, to.1 + by.round() as i64), thickness, color);
    }
}

/// Width in pixels of `text` drawn at `scale`.
pub fn text_width(text: &str, scale: u32) -> i64 {
    text.chars().count() as i64 * 8 * scale as i64
}

/// Draws `text` with its top-left corner at (x, y), each font pixel `scale` wide.
pub fn text(img: &mut RgbImage, x: i64, y: i64, scale: u32, text: &str, color: Rgb<u8>) {
    let s = scale as i64;
    for (i, ch) in text.chars().enumerate() {
        let glyph = font8x8::BASIC_FONTS.get(ch).unwrap_or([0; 8]);
        for (gy, bits) in glyph.iter().enumerate() {
            for gx in 0..8 {
                if bits & (1 << gx) != 0 {
                    fill_rect(img, x + (i as i64 * 8 + gx) * s, y + gy as i64 * s, s, s, color);
                }
            }
        }
    }
}
