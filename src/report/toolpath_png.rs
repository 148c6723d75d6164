//! toolpath.png: the raster as the tool will engrave it (darker = more
//! power), overscan frames in blue beside it, and arrows showing the
//! serpentine travel on a few row pairs.

use image::{Rgb, RgbImage};

use super::canvas::{self, BLACK, WHITE};
use crate::toolpath::{FrameKind, OffPartView, Toolpath};

const OVERSCAN: Rgb<u8> = Rgb([150, 190, 255]);
const TRAVEL: Rgb<u8> = Rgb([220, 30, 30]);

pub fn toolpath_picture(path: &Toolpath) -> RgbImage {
    let map = path.map;
    let (width, height, overscan) = (map.width, map.height, map.overscan);
    let cols = map.frames_per_row() as i64;
    let rows = height as i64;
    // Small rasters are magnified so that they stay readable.
    let scale = (720 / cols.max(rows)).clamp(1, 12);
    let margin = 24;
    let header = 48;
    let footer = 28;
    let (w, h) = (cols * scale + 2 * margin, rows * scale + header + footer);
    let footer_text = "red: travel direction on sample rows (even rows left to right, odd rows right to left)";
    let w = w.max(canvas::text_width(footer_text, 1) + 2 * margin);
    let mut img = RgbImage::from_pixel(w as u32, h as u32, WHITE);
    let origin_x = (w - cols * scale) / 2;
    let cell = |col: i64, row: i64| (origin_x + (col + overscan as i64) * scale, header + row * scale);

    for i in 0..path.len() {
        let (row, col) = map.cell(i);
        let (x, y) = cell(col, row as i64);
        let color = match map.kind(i) {
            FrameKind::Overscan => OVERSCAN,
            FrameKind::Pixel => {
                let v = (255.0 * (1.0 - path.power[i])).round().clamp(0.0, 255.0) as u8;
                Rgb([v, v, v])
            }
        };
        canvas::fill_rect(&mut img, x, y, scale, scale, color);
    }
    canvas::line(&mut img, (origin_x - 1, header - 1), (origin_x + cols * scale, header - 1), 1, BLACK);
    canvas::line(
        &mut img,
        (origin_x - 1, header + rows * scale),
        (origin_x + cols * scale, header + rows * scale),
        1,
        BLACK,
    );

    // Travel direction on a few rows of alternating parity: a line with
    // chevrons along it, so both directions of the serpentine are visible.
    let shown = rows.clamp(1, 8);
    let thickness = (scale / 3).clamp(1, 2);
    for i in 0..shown {
        let mut r = i * rows / shown;
        if r % 2 != i % 2 && r + 1 < rows {
            r += 1;
        }
        let y = cell(0, r).1 + scale / 2;
        let (left, right) = (cell(-(overscan as i64), r).0, cell(width as i64 + overscan as i64, r).0);
        canvas::line(&mut img, (left, y), (right, y), thickness, TRAVEL);
        let dir = if r % 2 == 0 { 1 } else { -1 };
        let spacing = 64;
        let mut x = left + spacing / 2;
        while x + 6 < right {
            canvas::arrow(&mut img, (x - 6 * dir, y), (x + 6 * dir, y), 6.0, thickness, TRAVEL);
            x += spacing;
        }
    }

    let title =
        format!("toolpath {width}x{height}, overscan {overscan}, {} frames at {:.0} Hz", path.len(), 1.0 / path.dt);
    canvas::text(&mut img, margin, 8, 1, &title, BLACK);
    canvas::text(&mut img, margin, 24, 1, "gray: power 0 (white) .. 1 (black)", BLACK);
    let legend_x = margin + canvas::text_width("gray: power 0 (white) .. 1 (black)  ", 1);
    canvas::fill_rect(&mut img, legend_x, 24, 8, 8, OVERSCAN);
    canvas::text(&mut img, legend_x + 12, 24, 1, "overscan", BLACK);
    canvas::text(&mut img, margin, h - 20, 1, footer_text, TRAVEL);
    img
}

const PART: Rgb<u8> = Rgb([200, 200, 200]);
const OUTLINE: Rgb<u8> = Rgb([30, 90, 220]);
const MISSING: Rgb<u8> = Rgb([220, 30, 30]);

/// toolpath_off_part.png: the part seen from above (grey), the image's
/// outline on it (blue) and the pixels that miss the part (red).
pub fn off_part_picture(view: &OffPartView) -> RgbImage {
    let (margin, header, footer) = (24i64, 40i64, 28i64);
    let scale = (720 / view.columns.max(view.rows) as i64).max(1);
    let (cols, rows) = (view.columns as i64 * scale, view.rows as i64 * scale);
    let footer_text = "grey: the part from above; blue: the image outline; red: pixels off the part";
    let w = (cols + 2 * margin).max(canvas::text_width(footer_text, 1) + 2 * margin);
    let mut img = RgbImage::from_pixel(w as u32, (rows + header + footer) as u32, WHITE);
    let origin_x = (w - cols) / 2;
    for (i, _) in view.on_part.iter().enumerate().filter(|(_, on)| **on) {
        let (r, c) = ((i / view.columns) as i64, (i % view.columns) as i64);
        canvas::fill_rect(&mut img, origin_x + c * scale, header + r * scale, scale, scale, PART);
    }
    let [x0, x1, y0, y1] = view.bounds;
    let to_pixel = |[x, y]: [f64; 2]| {
        let px = origin_x as f64 + (x - x0) / (x1 - x0) * cols as f64;
        let py = header as f64 + (y1 - y) / (y1 - y0) * rows as f64;
        (px.round() as i64, py.round() as i64)
    };
    for p in &view.missing {
        let (x, y) = to_pixel(*p);
        canvas::fill_rect(&mut img, x - 1, y - 1, 3, 3, MISSING);
    }
    for k in 0..4 {
        canvas::line(&mut img, to_pixel(view.outline[k]), to_pixel(view.outline[(k + 1) % 4]), 2, OUTLINE);
    }
    canvas::text(&mut img, margin, 12, 2, "image pixels off the part", BLACK);
    canvas::text(&mut img, margin, header + rows + 10, 1, footer_text, BLACK);
    img
}
