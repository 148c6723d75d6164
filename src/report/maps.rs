//! Vibration-excitation maps: a per-frame quantity (peak joint jerk or
//! acceleration) drawn over the raster, one cell per image pixel, overscan
//! margins beside it, on a log colour scale with a labelled colour bar.
//! Side-by-side panels share one scale.

use image::{Rgb, RgbImage};

use super::canvas::{self, BLACK, WHITE};
use crate::toolpath::FrameMap;

/// One panel: a name and one value per frame.
pub struct Panel<'a> {
    pub name: &'a str,
    pub values: &'a [f64],
}

/// A log colour scale shared by every panel of a picture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogScale {
    pub lo: f64,
    pub hi: f64,
}

impl LogScale {
    /// Covers the positive values of every panel (2nd to 99.9th percentile of
    /// the pooled values, so that a few extreme frames do not wash it out).
    pub fn spanning(panels: &[Panel]) -> Self {
        let mut v: Vec<f64> =
            panels.iter().flat_map(|p| p.values.iter().copied()).filter(|x| x.is_finite() && *x > 0.0).collect();
        if v.is_empty() {
            return Self { lo: 1e-3, hi: 1.0 };
        }
        v.sort_by(f64::total_cmp);
        let pick = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
        let (lo, hi) = (pick(0.02), pick(0.999));
        if hi > lo { Self { lo, hi } } else { Self { lo: lo / 10.0, hi: lo * 10.0 } }
    }

    /// Position in [0, 1] of `value` on the scale (clamped).
    pub fn unit(&self, value: f64) -> f64 {
        // Zero, negative and NaN values sit at the bottom of the scale.
        if value.is_nan() || value <= 0.0 {
            return 0.0;
        }
        ((value.ln() - self.lo.ln()) / (self.hi.ln() - self.lo.ln())).clamp(0.0, 1.0)
    }
}

/// An approximation of matplotlib's "inferno": dark for low, bright for high.
pub fn inferno(u: f64) -> Rgb<u8> {
    const STOPS: [(f64, [f64; 3]); 6] = [
        (0.0, [0.0, 0.0, 4.0]),
        (0.2, [40.0, 11.0, 84.0]),
        (0.4, [101.0, 21.0, 110.0]),
        (0.6, [159.0, 42.0, 99.0]),
        (0.8, [240.0, 112.0, 30.0]),
        (1.0, [252.0, 255.0, 164.0]),
    ];
    let u = u.clamp(0.0, 1.0);
    let i = STOPS.iter().position(|s| s.0 >= u).unwrap_or(STOPS.len() - 1).max(1);
    let ((a, ca), (b, cb)) = (STOPS[i - 1], STOPS[i]);
    let f = (u - a) / (b - a);
    Rgb(std::array::from_fn(|k| (ca[k] + f * (cb[k] - ca[k])).round() as u8))
}

const GAP: Rgb<u8> = Rgb([200, 200, 200]);
const MARGIN: i64 = 40;
const HEADER: i64 = 56;
const FOOTER: i64 = 44;
const BAR: i64 = 150;

/// Panels side by side on one scale, with title, axis labels and colour bar.
pub fn excitation_map(cells: &FrameMap, panels: &[Panel], scale: LogScale, title: &str, units: &str) -> RgbImage {
    let cols = cells.frames_per_row() as i64;
    let rows = cells.height as i64;
    // Small rasters are magnified so that they stay readable; large ones are drawn one cell per pixel.
    let zoom = (640 / cols.max(rows)).clamp(1, 12);
    let panel_w = cols * zoom;
    let panel_h = rows * zoom;
    let n = panels.len() as i64;
    let w = MARGIN + n * (panel_w + MARGIN) + BAR;
    let w = w.max(canvas::text_width(title, 2) + 2 * MARGIN);
    let h = HEADER + panel_h + FOOTER;
    let mut img = RgbImage::from_pixel(w as u32, h as u32, WHITE);
    canvas::text(&mut img, MARGIN, 12, 2, title, BLACK);
    for (p, panel) in panels.iter().enumerate() {
        let x0 = MARGIN + p as i64 * (panel_w + MARGIN);
        canvas::text(&mut img, x0, HEADER - 14, 1, panel.name, BLACK);
        canvas::fill_rect(&mut img, x0, HEADER, panel_w, panel_h, GAP);
        for (f, &v) in panel.values.iter().enumerate() {
            let (row, col) = cells.cell(f);
            let (col, row) = (col + cells.overscan as i64, row as i64);
            canvas::fill_rect(&mut img, x0 + col * zoom, HEADER + row * zoom, zoom, zoom, inferno(scale.unit(v)));
        }
        // The image's edges, so the overscan margins read as margins.
        let (left, right) = (x0 + cells.overscan as i64 * zoom, x0 + (cells.overscan + cells.width) as i64 * zoom);
        for x in [left, right] {
            canvas::line(&mut img, (x, HEADER), (x, HEADER + panel_h - 1), 1, WHITE);
        }
        let label = format!("column (pixel), 0..{}; margins: {} overscan frames", cells.width - 1, cells.overscan);
        canvas::text(&mut img, x0, HEADER + panel_h + 8, 1, &label, BLACK);
        canvas::text(&mut img, x0, HEADER + panel_h + 22, 1, &format!("row 0 (top) .. {}", cells.height - 1), BLACK);
    }
    colour_bar(&mut img, w - BAR + 16, HEADER, panel_h.max(120), scale, units);
    img
}

fn colour_bar(img: &mut RgbImage, x: i64, y: i64, h: i64, scale: LogScale, units: &str) {
    for i in 0..h {
        canvas::fill_rect(img, x, y + i, 18, 1, inferno(1.0 - i as f64 / (h - 1).max(1) as f64));
    }
    let decades = (scale.lo.log10().floor() as i32)..=(scale.hi.log10().ceil() as i32);
    for d in decades {
        let v = 10f64.powi(d);
        if v < scale.lo * 0.999 || v > scale.hi * 1.001 {
            continue;
        }
        let ty = y + ((1.0 - scale.unit(v)) * (h - 1) as f64).round() as i64;
        canvas::line(img, (x + 18, ty), (x + 22, ty), 1, BLACK);
        canvas::text(img, x + 26, ty - 4, 1, &format!("1e{d}"), BLACK);
    }
    canvas::text(img, x, y + h + 8, 1, units, BLACK);
    canvas::text(img, x, y + h + 22, 1, "(log scale)", BLACK);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn side_by_side_panels_share_one_scale_and_the_picture_fits_the_raster() {
        let cells = FrameMap { width: 8, height: 6, overscan: 2 };
        let (row, col): (Vec<u32>, Vec<i64>) = (0..cells.frames()).map(|f| cells.cell(f)).unzip();
        let low: Vec<f64> = (0..row.len()).map(|i| 1.0 + i as f64).collect();
        let high: Vec<f64> = low.iter().map(|v| v * 1000.0).collect();
        let panels = [Panel { name: "a", values: &low }, Panel { name: "b", values: &high }];
        let scale = LogScale::spanning(&panels);
        let img = excitation_map(&cells, &panels, scale, "t", "u");
        let zoom = (640 / 12i64).clamp(1, 12);
        assert_eq!(img.height() as i64, HEADER + 6 * zoom + FOOTER);
        // The same value in either panel gets the same colour; different values do not.
        let at = |panel: i64, f: usize| {
            let x = MARGIN + panel * (12 * zoom + MARGIN) + (col[f] + 2) * zoom + zoom / 2;
            *img.get_pixel(x as u32, (HEADER + row[f] as i64 * zoom + zoom / 2) as u32)
        };
        let same = panels[1].values.iter().position(|&v| v >= 1000.0 * 60.0).unwrap();
        let twin = low.iter().position(|&v| (v - panels[1].values[same] / 1000.0).abs() < 1e-9).unwrap();
        assert_eq!(inferno(scale.unit(low[twin] * 1000.0)), at(1, same));
        assert_ne!(at(0, twin), at(1, same), "a 1000x larger value must look different on a shared scale");
        assert_eq!(at(0, 0), inferno(scale.unit(low[0])));
    }

    #[test]
    fn the_scale_is_monotone_and_the_colour_map_runs_dark_to_bright() {
        let s = LogScale { lo: 1e-2, hi: 1e2 };
        assert_eq!(s.unit(1e-2), 0.0);
        assert_eq!(s.unit(1e2), 1.0);
        assert!((s.unit(1.0) - 0.5).abs() < 1e-12);
        let luma = |c: Rgb<u8>| c.0.iter().map(|&v| v as u32).sum::<u32>();
        assert!((0..10).all(|i| luma(inferno(i as f64 / 10.0)) < luma(inferno((i + 1) as f64 / 10.0))));
    }
}
