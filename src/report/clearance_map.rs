//! Collision-clearance map: the arm's minimum clearance per frame drawn over
//! the raster in the layout of `maps::excitation_map`, on a linear scale in
//! millimetres. Collisions are pure red, which the colour map never uses.

use image::{Rgb, RgbImage};

use super::canvas::{self, BLACK, WHITE};
use crate::toolpath::FrameMap;

/// Frames in collision (clearance below zero).
pub const COLLISION: Rgb<u8> = Rgb([255, 0, 0]);

// Layout shared with `maps::excitation_map`; the bar is wider for its labels.
const GAP: Rgb<u8> = Rgb([200, 200, 200]);
const MARGIN: i64 = 40;
const HEADER: i64 = 56;
const FOOTER: i64 = 44;
const BAR: i64 = 180;
const BAR_X: i64 = 16;
// Short rasters would squeeze the bar's labels into each other.
const BAR_MIN_H: i64 = 160;

/// An approximation of matplotlib's "viridis": dark purple for low, yellow
/// for high, never red.
pub fn viridis(u: f64) -> Rgb<u8> {
    const STOPS: [[f64; 3]; 11] = [
        [68.0, 1.0, 84.0],
        [72.0, 36.0, 117.0],
        [65.0, 68.0, 135.0],
        [53.0, 95.0, 141.0],
        [42.0, 120.0, 142.0],
        [33.0, 145.0, 140.0],
        [34.0, 168.0, 132.0],
        [68.0, 191.0, 112.0],
        [122.0, 209.0, 81.0],
        [189.0, 223.0, 38.0],
        [253.0, 231.0, 37.0],
    ];
    let t = u.clamp(0.0, 1.0) * 10.0;
    let i = (t.floor() as usize).min(9);
    let (ca, cb, f) = (STOPS[i], STOPS[i + 1], t - i as f64);
    Rgb(std::array::from_fn(|k| (ca[k] + f * (cb[k] - ca[k])).round() as u8))
}

/// Colour of one clearance value (metres) on the 0..cap scale.
fn colour(v: f64, cap_m: f64) -> Rgb<u8> {
    if v.is_nan() {
        GAP
    } else if v < 0.0 {
        COLLISION
    } else if cap_m > 0.0 {
        viridis(v / cap_m)
    } else {
        viridis(1.0)
    }
}

/// Millimetres without trailing zeros: 25, 2.5.
fn mm(m: f64) -> String {
    let v = (m * 1e4).round() / 10.0;
    if v.fract() == 0.0 { format!("{v:.0}") } else { format!("{v}") }
}

/// The smallest 1-2-5 step (mm) giving at most 8 ticks on 0..=cap; this
/// leaves at least 4, and is 10, 20 or 50 mm for caps of 30..400 mm.
fn tick_step_mm(cap_mm: f64) -> f64 {
    let mut decade = 1e-3;
    loop {
        for s in [1.0, 2.0, 5.0] {
            let step = s * decade;
            if (cap_mm / step).floor() + 1.0 <= 8.0 {
                return step;
            }
        }
        decade *= 10.0;
    }
}

/// The minimum collision clearance (metres, one per frame; NaN = not checked)
/// over the raster, with overscan margins, axis labels and a colour bar that
/// marks `margin_m`, the cap and the collision colour.
pub fn clearance_picture(cells: &FrameMap, clearance_m: &[f64], margin_m: f64, cap_m: f64, title: &str) -> RgbImage {
    let cols = cells.frames_per_row() as i64;
    let rows = cells.height as i64;
    // Small rasters are magnified so that they stay readable; large ones are drawn one cell per pixel.
    let zoom = (640 / cols.max(rows)).clamp(1, 12);
    let panel_w = cols * zoom;
    let panel_h = rows * zoom;
    let bar_h = panel_h.max(BAR_MIN_H);
    let name = "minimum arm clearance per frame";
    let columns = format!("column (pixel), 0..{}; margins: {} overscan frames", cells.width - 1, cells.overscan);
    let rows_label = format!("row 0 (top) .. {}", cells.height - 1);
    // Labels under a narrow panel would run into the bar.
    let left = [name, &columns, &rows_label].iter().map(|s| canvas::text_width(s, 1)).fold(panel_w, i64::max);
    let w = (MARGIN + left + MARGIN + BAR).max(canvas::text_width(title, 2) + 2 * MARGIN);
    let h = HEADER + bar_h + FOOTER;
    let mut img = RgbImage::from_pixel(w as u32, h as u32, WHITE);
    canvas::text(&mut img, MARGIN, 12, 2, title, BLACK);
    canvas::text(&mut img, MARGIN, HEADER - 14, 1, name, BLACK);
    canvas::fill_rect(&mut img, MARGIN, HEADER, panel_w, panel_h, GAP);
    for (f, &v) in clearance_m.iter().enumerate().take(cells.frames()) {
        let (row, col) = cells.cell(f);
        let (col, row) = (col + cells.overscan as i64, row as i64);
        canvas::fill_rect(&mut img, MARGIN + col * zoom, HEADER + row * zoom, zoom, zoom, colour(v, cap_m));
    }
    // The image's edges, so the overscan margins read as margins.
    let (l, r) = (MARGIN + cells.overscan as i64 * zoom, MARGIN + (cells.overscan + cells.width) as i64 * zoom);
    for x in [l, r] {
        canvas::line(&mut img, (x, HEADER), (x, HEADER + panel_h - 1), 1, WHITE);
    }
    canvas::text(&mut img, MARGIN, HEADER + panel_h + 8, 1, &columns, BLACK);
    canvas::text(&mut img, MARGIN, HEADER + panel_h + 22, 1, &rows_label, BLACK);
    colour_bar(&mut img, w - BAR + BAR_X, HEADER, bar_h, margin_m, cap_m);
    img
}

fn colour_bar(img: &mut RgbImage, x: i64, y: i64, h: i64, margin_m: f64, cap_m: f64) {
    canvas::text(img, x, y - 14, 1, "clearance, mm", BLACK);
    for i in 0..h {
        canvas::fill_rect(img, x, y + i, 18, 1, viridis(1.0 - i as f64 / (h - 1).max(1) as f64));
    }
    let at = |v_m: f64| y + ((1.0 - (v_m / cap_m).clamp(0.0, 1.0)) * (h - 1) as f64).round() as i64;
    let mut labels = vec![(y, format!(">= {} mm", mm(cap_m)))];
    let show_margin = cap_m > 0.0 && margin_m > 0.0 && margin_m <= cap_m;
    if show_margin {
        labels.push((at(margin_m), format!("margin {} mm", mm(margin_m))));
    }
    if cap_m > 0.0 {
        let step = tick_step_mm(cap_m * 1e3);
        for k in 0..=((cap_m * 1e3 / step + 1e-9).floor() as i64) {
            let v_m = k as f64 * step * 1e-3;
            let ty = at(v_m);
            canvas::line(img, (x + 18, ty), (x + 22, ty), 1, BLACK);
            // Round labels give way to the cap and margin labels.
            if labels.iter().all(|(ly, _)| (ly - ty).abs() >= 10) {
                labels.push((ty, format!("{} mm", mm(v_m))));
            }
        }
    }
    if show_margin {
        let ty = at(margin_m);
        canvas::line(img, (x - 4, ty), (x + 22, ty), 1, BLACK);
    }
    canvas::line(img, (x + 18, y), (x + 22, y), 1, BLACK);
    for (ty, label) in &labels {
        canvas::text(img, x + 26, ty - 4, 1, label, BLACK);
    }
    canvas::fill_rect(img, x, y + h + 6, 18, 10, COLLISION);
    canvas::text(img, x + 26, y + h + 7, 1, "< 0: collision", BLACK);
    canvas::fill_rect(img, x, y + h + 22, 18, 10, GAP);
    canvas::text(img, x + 26, y + h + 23, 1, "not checked", BLACK);
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAP: f64 = 0.1;
    const BAR_LABELS: [&str; 4] = ["< 0: collision", ">= 100 mm", "margin 25 mm", "not checked"];

    fn zoom(cells: &FrameMap) -> i64 {
        (640 / (cells.frames_per_row() as i64).max(cells.height as i64)).clamp(1, 12)
    }

    fn pixel_of(img: &RgbImage, cells: &FrameMap, f: usize) -> Rgb<u8> {
        let (z, (row, col)) = (zoom(cells), cells.cell(f));
        let (x, y) = (MARGIN + (col + cells.overscan as i64) * z + z / 2, HEADER + row as i64 * z + z / 2);
        *img.get_pixel(x as u32, y as u32)
    }

    #[test]
    fn collisions_are_pure_red_and_the_scale_separates_clear_frames() {
        let cells = FrameMap { width: 8, height: 6, overscan: 2 };
        let mut v = vec![0.05; cells.frames()];
        let (hit, half, most, over, edge) =
            (cells.frame(1, 3), cells.frame(2, 0), cells.frame(4, 7), 0, cells.frame(0, 1));
        (v[hit], v[half], v[most], v[over], v[edge]) = (-0.01, 0.5 * CAP, 0.9 * CAP, 3.0 * CAP, CAP);
        let img = clearance_picture(&cells, &v, 0.025, CAP, "clearance");
        assert_eq!(pixel_of(&img, &cells, hit), COLLISION);
        assert_ne!(pixel_of(&img, &cells, half), COLLISION);
        assert_ne!(pixel_of(&img, &cells, half), pixel_of(&img, &cells, most));
        // Beyond the cap reads as the cap; overscan frames draw beside the image.
        assert!(!cells.in_image(over));
        assert_eq!(pixel_of(&img, &cells, over), pixel_of(&img, &cells, edge));
        // Red stays reserved for collisions across the whole scale.
        assert!((0..=100).map(|i| viridis(i as f64 / 100.0).0).all(|[r, g, b]| (r as i32) < g.max(b) as i32 + 60));
    }

    #[test]
    fn the_picture_follows_the_map_layout_and_fits_the_colour_bar() {
        let tall = FrameMap { width: 20, height: 16, overscan: 3 };
        let short = FrameMap { width: 8, height: 6, overscan: 2 };
        for cells in [tall, short] {
            let img = clearance_picture(&cells, &vec![0.03; cells.frames()], 0.025, CAP, "t");
            let panel_h = cells.height as i64 * zoom(&cells);
            assert_eq!(img.height() as i64, HEADER + panel_h.max(BAR_MIN_H) + FOOTER);
            let bar_x = img.width() as i64 - BAR + BAR_X;
            assert!(bar_x >= MARGIN + cells.frames_per_row() as i64 * zoom(&cells) + MARGIN);
            let widest = BAR_LABELS.iter().map(|s| canvas::text_width(s, 1)).max().unwrap();
            assert!(bar_x + 26 + widest <= img.width() as i64);
            let swatch_y = HEADER + panel_h.max(BAR_MIN_H) + 10;
            assert_eq!(*img.get_pixel(bar_x as u32 + 9, swatch_y as u32), COLLISION);
        }
        let tall_h = HEADER + 16 * zoom(&tall) + FOOTER;
        assert!(16 * zoom(&tall) >= BAR_MIN_H);
        assert_eq!(clearance_picture(&tall, &[], 0.025, CAP, "t").height() as i64, tall_h);
    }

    #[test]
    fn unchecked_frames_are_grey() {
        let cells = FrameMap { width: 5, height: 4, overscan: 1 };
        let mut v = vec![0.02; cells.frames()];
        let (unchecked, checked) = (cells.frame(2, 2), cells.frame(2, 3));
        v[unchecked] = f64::NAN;
        let img = clearance_picture(&cells, &v, 0.025, CAP, "t");
        assert_eq!(pixel_of(&img, &cells, unchecked), GAP);
        assert_ne!(pixel_of(&img, &cells, checked), GAP);
    }

    #[test]
    fn ticks_fall_on_round_steps() {
        assert_eq!(tick_step_mm(100.0), 20.0);
        assert_eq!(tick_step_mm(50.0), 10.0);
        assert_eq!(tick_step_mm(300.0), 50.0);
        assert_eq!((mm(0.025), mm(0.0025), mm(0.1)), ("25".into(), "2.5".into(), "100".into()));
    }
}
