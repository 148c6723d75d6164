//! Line plots (PNG): axes with ticks and units, a legend, any number of
//! series; enough for the reversal plot without a plotting dependency.

use image::{Rgb, RgbImage};

use super::canvas::{self, BLACK, WHITE};

pub struct Series<'a> {
    pub name: String,
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub color: Rgb<u8>,
    /// Dashed lines tell a second group (e.g. the baseline) apart.
    pub dashed: bool,
}

pub struct Axes<'a> {
    pub title: &'a str,
    pub x_label: &'a str,
    pub y_label: &'a str,
    /// A fixed y range (to share one scale between plots), else the data's.
    pub y_range: Option<(f64, f64)>,
}

/// Distinct colours for up to 8 series (joints), cycled beyond.
pub fn palette(i: usize) -> Rgb<u8> {
    const COLORS: [[u8; 3]; 8] = [
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
        [140, 86, 75],
        [227, 119, 194],
        [23, 190, 207],
    ];
    Rgb(COLORS[i % COLORS.len()])
}

/// "Nice" tick positions covering [lo, hi].
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let span = (hi - lo).max(1e-12);
    let raw = span / 6.0;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let mut t = (lo / step).ceil() * step;
    let mut out = Vec::new();
    while t <= hi + 1e-9 * span {
        out.push(t);
        t += step;
    }
    out
}

fn label(v: f64) -> String {
    if v == 0.0 || (1e-2..1e4).contains(&v.abs()) {
        format!("{v:.3}").trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        format!("{v:.1e}")
    }
}

/// Smallest and largest finite value.
pub fn data_range<'a>(values: impl Iterator<Item = &'a f64>) -> (f64, f64) {
    values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)))
}

pub fn line_plot(axes: &Axes, series: &[Series], width: u32, height: u32) -> RgbImage {
    let mut img = RgbImage::from_pixel(width, height, WHITE);
    let (left, top, legend_w) = (90i64, 64i64, 300i64);
    let (right, bottom) = (width as i64 - legend_w, height as i64 - 60);
    let finite = |v: &&f64| v.is_finite();
    let xs = series.iter().flat_map(|s| s.x.iter()).filter(finite);
    let (x0, x1) = xs.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let ys = series.iter().flat_map(|s| s.y.iter()).filter(finite);
    let (y0, y1) = axes.y_range.unwrap_or_else(|| data_range(ys));
    let (x0, x1) = if x1 > x0 { (x0, x1) } else { (x0 - 1.0, x0 + 1.0) };
    let pad = 0.05 * (y1 - y0).max(1e-9);
    let (y0, y1) = if y1 > y0 { (y0 - pad, y1 + pad) } else { (y0 - 1.0, y0 + 1.0) };
    let px = |x: f64| left + ((x - x0) / (x1 - x0) * (right - left) as f64).round() as i64;
    let py = |y: f64| bottom - ((y - y0) / (y1 - y0) * (bottom - top) as f64).round() as i64;

    canvas::text(&mut img, left, 16, 2, axes.title, BLACK);
    let grid = Rgb([225, 225, 225]);
    for t in ticks(x0, x1) {
        canvas::line(&mut img, (px(t), top), (px(t), bottom), 1, grid);
        let s = label(t);
        canvas::text(&mut img, px(t) - canvas::text_width(&s, 1) / 2, bottom + 8, 1, &s, BLACK);
    }
    for t in ticks(y0, y1) {
        canvas::line(&mut img, (left, py(t)), (right, py(t)), 1, grid);
        let s = label(t);
        canvas::text(&mut img, left - 8 - canvas::text_width(&s, 1), py(t) - 4, 1, &s, BLACK);
    }
    canvas::line(&mut img, (left, top), (left, bottom), 1, BLACK);
    canvas::line(&mut img, (left, bottom), (right, bottom), 1, BLACK);
    let xl = axes.x_label;
    canvas::text(&mut img, (left + right) / 2 - canvas::text_width(xl, 1) / 2, bottom + 28, 1, xl, BLACK);
    canvas::text(&mut img, 8, top - 18, 1, axes.y_label, BLACK);

    for s in series {
        let mut last: Option<(i64, i64)> = None;
        for (i, (&x, &y)) in s.x.iter().zip(s.y).enumerate() {
            if !(x.is_finite() && y.is_finite()) {
                last = None;
                continue;
            }
            let p = (px(x), py(y).clamp(top, bottom));
            if let Some(q) = last
                && (!s.dashed || (i / 3) % 2 == 0)
            {
                canvas::line(&mut img, q, p, 2, s.color);
            }
            last = Some(p);
        }
    }
    for (i, s) in series.iter().enumerate() {
        let y = top + 10 + i as i64 * 16;
        let x = right + 16;
        for k in 0..6 {
            if !s.dashed || k % 2 == 0 {
                canvas::line(&mut img, (x + k * 5, y), (x + k * 5 + 4, y), 2, s.color);
            }
        }
        canvas::text(&mut img, x + 36, y - 4, 1, &s.name, BLACK);
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_cover_the_range() {
        let t = ticks(-0.37, 2.1);
        assert_eq!(t.first().copied(), Some(0.0));
        assert!(t.windows(2).all(|w| ((w[1] - w[0]) - 0.5).abs() < 1e-12));
        assert!(*t.last().unwrap() <= 2.1 && *t.last().unwrap() > 1.5);
    }
}
