//! The built-in sample pictures, drawn by code so that anyone can remake
//! them: text, shapes, smooth gradients and fine detail, as a user would
//! engrave. White is no power, black is full power.

use std::f64::consts::PI;

use image::{DynamicImage, GrayImage, RgbImage};
use rayon::prelude::*;

use crate::report::canvas;

/// Luminance in [0, 1] at normalized (x, y); supersampled 3x3 per pixel.
fn render(width: u32, height: u32, shade: impl Fn(f64, f64) -> f64 + Sync) -> RgbImage {
    let mut img = RgbImage::new(width, height);
    let (w, h) = (width as f64, height as f64);
    img.par_chunks_mut(3 * width as usize).enumerate().for_each(|(row, pixels)| {
        for (col, px) in pixels.chunks_exact_mut(3).enumerate() {
            let mut sum = 0.0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let x = (col as f64 + (sx as f64 + 0.5) / 3.0) / w;
                    let y = (row as f64 + (sy as f64 + 0.5) / 3.0) / h;
                    sum += shade(x, y);
                }
            }
            let v = (255.0 * sum / 9.0).round().clamp(0.0, 255.0) as u8;
            px.copy_from_slice(&[v, v, v]);
        }
    });
    img
}

/// Draws `text` centred at height `y` (fraction of the image), shrunk to
/// fit 90% of the width.
fn centered_text(img: &mut RgbImage, y: f64, scale: u32, text: &str) {
    let fit = (0.9 * img.width() as f64 / canvas::text_width(text, 1) as f64) as u32;
    let scale = scale.min(fit).max(1);
    let x = (img.width() as i64 - canvas::text_width(text, scale)) / 2;
    canvas::text(img, x, (y * img.height() as f64) as i64, scale, text, canvas::BLACK);
}

fn gray(img: RgbImage) -> GrayImage {
    DynamicImage::ImageRgb8(img).to_luma8()
}

/// The main sample: title, a Siemens star, a shaded sphere with a rose
/// curve, line pairs of decreasing pitch, a gradient and a step wedge.
pub fn engraving_sample(width: u32, height: u32) -> GrayImage {
    let aspect = width as f64 / height as f64;
    let mut img = render(width, height, |x, y| {
        let ink = |inside: bool| if inside { 0.0 } else { 1.0 };
        // Double border.
        let edge = x.min(1.0 - x).min((y.min(1.0 - y)) / aspect);
        if (0.012..0.016).contains(&edge) || (0.022..0.024).contains(&edge) {
            return 0.0;
        }
        // Siemens star with 36 spoke pairs and a ring.
        let (cx, cy) = ((x - 0.25) * aspect, y - 0.5);
        let r = cx.hypot(cy);
        if r < 0.21 {
            if (0.195..0.205).contains(&r) {
                return 0.0;
            }
            if r < 0.18 {
                let a = cy.atan2(cx);
                return ink((a * 36.0 / PI).rem_euclid(2.0) < 1.0 && r > 0.01);
            }
            return 1.0;
        }
        // Shaded sphere lit from the upper left, with a rose curve cut out.
        let (sx, sy) = ((x - 0.75) * aspect / 0.2, (y - 0.5) / 0.2);
        let s2 = sx * sx + sy * sy;
        if s2 < 1.0 {
            let nz = (1.0 - s2).sqrt();
            let light = (-0.45 * sx - 0.5 * sy + 0.74 * nz).max(0.0);
            let (rr, ra) = (s2.sqrt(), sy.atan2(sx));
            let rose = (rr - 0.85 * (3.0 * ra).cos().abs()).abs() < 0.025;
            return if rose { 1.0 } else { 0.15 + 0.8 * light };
        }
        // Line pairs of 1/2/3/4-pixel-ish pitch between the two figures.
        if (0.465..0.535).contains(&x) && (0.3..0.7).contains(&y) {
            let group = ((y - 0.3) / 0.1).floor();
            let pitch = 0.0012 * (group + 1.0);
            return ink(((x - 0.465) / pitch).floor() as i64 % 2 == 0);
        }
        // Smooth gradient and an 11-step wedge along the bottom.
        if (0.06..0.94).contains(&x) {
            let t = (x - 0.06) / 0.88;
            if (0.79..0.85).contains(&y) {
                return 1.0 - t;
            }
            if (0.86..0.92).contains(&y) {
                return 1.0 - (t * 11.0).floor().min(10.0) / 10.0;
            }
        }
        1.0
    });
    let unit = (height / 114).max(1);
    centered_text(&mut img, 0.045, 2 * unit, "ENGRAVE");
    centered_text(&mut img, 0.19, unit.div_ceil(2).max(1), "FR3 ON A DOMED PANEL - ONE FRAME PER PIXEL");
    centered_text(&mut img, 0.935, unit.div_ceil(2).max(1), "POWER 0%  ..  100%");
    gray(img)
}

/// A power calibration chart: a 4x4 grid of fixed power levels with their
/// percentages, and a gradient.
pub fn calibration_chart(width: u32, height: u32) -> GrayImage {
    let mut img = render(width, height, |x, y| {
        if (0.1..0.9).contains(&y) && (0.06..0.14).contains(&x) {
            return (y - 0.1) / 0.8;
        }
        let (gx, gy) = ((x - 0.2) / 0.75, (y - 0.15) / 0.75);
        if (0.0..1.0).contains(&gx) && (0.0..1.0).contains(&gy) {
            let (i, j) = ((gx * 4.0).floor(), (gy * 4.0).floor());
            let (fx, fy) = (gx * 4.0 - i, gy * 4.0 - j);
            if (0.08..0.92).contains(&fx) && (0.08..0.72).contains(&fy) {
                let outline = !(0.09..0.91).contains(&fx) || !(0.095..0.705).contains(&fy);
                return if outline { 0.0 } else { 1.0 - (j * 4.0 + i) / 15.0 };
            }
        }
        1.0
    });
    let unit = (height / 228).max(1);
    centered_text(&mut img, 0.03, 2 * unit, "POWER CALIBRATION");
    for k in 0..16u32 {
        let (i, j) = (k % 4, k / 4);
        let label = format!("{}%", (k as f64 * 100.0 / 15.0).round());
        let x = ((0.2 + 0.75 * (i as f64 + 0.3) / 4.0) * width as f64) as i64;
        let y = ((0.15 + 0.75 * (j as f64 + 0.76) / 4.0) * height as f64) as i64;
        canvas::text(&mut img, x, y, unit, &label, canvas::BLACK);
    }
    gray(img)
}
