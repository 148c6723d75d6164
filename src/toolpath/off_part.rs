//! Pixels that miss the part: where they are, what size of image would fit,
//! and a top view of the part, the image outline and the missing pixels.

use super::{Placement, Raster};
use crate::part::Surface;

/// Samples per side of the footprint view and of the fit search.
const VIEW_SIDE: usize = 400;
const SEARCH_SIDE: usize = 48;

/// A top view (part frame) of the part's footprint, the image outline and the missing pixels.
#[derive(Debug, Clone)]
pub struct OffPartView {
    /// [x_min, x_max, y_min, y_max] of the view, metres.
    pub bounds: [f64; 4],
    /// Whether each sample of a `columns` x `rows` grid over `bounds` (row 0 at y_max) lies on the part.
    pub on_part: Vec<bool>,
    pub columns: usize,
    pub rows: usize,
    pub outline: [[f64; 2]; 4],
    pub missing: Vec<[f64; 2]>,
}

/// Why a placed image does not fit on its part.
#[derive(Debug, Clone)]
pub struct OffPart {
    pub count: usize,
    pub total: usize,
    /// The first missing pixel in travel order.
    pub row: u32,
    pub col: u32,
    /// [x_min, x_max, y_min, y_max] of the missing pixel centres, part frame, mm.
    pub missing_mm: [f64; 4],
    pub hint: String,
    pub view: OffPartView,
}

impl std::fmt::Display for OffPart {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x0, x1, y0, y1] = self.missing_mm;
        write!(
            f,
            "{} of {} image pixels miss the part (first: row {}, column {}); they lie in x {x0:.1}..{x1:.1} mm, y {y0:.1}..{y1:.1} mm of the part frame; {}",
            self.count, self.total, self.row, self.col, self.hint
        )
    }
}

impl OffPart {
    /// The report for `missing` pixel centres (part frame, m) of `placement` on `surface`.
    pub fn new(
        surface: &Surface,
        placement: &Placement,
        raster: Raster,
        first: (u32, u32),
        missing: Vec<[f64; 2]>,
    ) -> Self {
        let bounds_of = |points: &mut dyn Iterator<Item = [f64; 2]>| {
            points.fold([f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY], |b, [x, y]| {
                [b[0].min(x), b[1].max(x), b[2].min(y), b[3].max(y)]
            })
        };
        let missing_mm = bounds_of(&mut missing.iter().copied()).map(|v| v * 1e3);
        let hint = fitting_hint(surface, placement, raster);
        // The view spans the footprint and the image outline, with a margin.
        let outline = placement.outline(raster);
        let f = surface.footprint();
        let corners = [[f.x_min, f.y_min], [f.x_max, f.y_max]];
        let [x0, x1, y0, y1] = bounds_of(&mut outline.iter().chain(&corners).copied());
        let margin = 0.05 * (x1 - x0).max(y1 - y0);
        let bounds = [x0 - margin, x1 + margin, y0 - margin, y1 + margin];
        let scale = VIEW_SIDE as f64 / (bounds[1] - bounds[0]).max(bounds[3] - bounds[2]);
        let columns = (((bounds[1] - bounds[0]) * scale).ceil() as usize).max(1);
        let rows = (((bounds[3] - bounds[2]) * scale).ceil() as usize).max(1);
        let on_part = (0..rows * columns)
            .map(|i| {
                let (r, c) = (i / columns, i % columns);
                let x = bounds[0] + (c as f64 + 0.5) / scale;
                let y = bounds[3] - (r as f64 + 0.5) / scale;
                surface.cast_down(x, y).is_some()
            })
            .collect();
        Self {
            count: missing.len(),
            total: raster.pixels(),
            row: first.0,
            col: first.1,
            missing_mm,
            hint,
            view: OffPartView { bounds, on_part, columns, rows, outline, missing },
        }
    }
}

/// A size that fits at the same centre and turn, if one does.
fn fitting_hint(surface: &Surface, placement: &Placement, raster: Raster) -> String {
    let fits = |scale: f64| {
        let scaled = placement.scaled(scale, raster);
        let (w, h) = (raster.width as f64, raster.height as f64);
        (0..SEARCH_SIDE * SEARCH_SIDE).all(|i| {
            let (r, c) = ((i / SEARCH_SIDE) as f64, (i % SEARCH_SIDE) as f64);
            let side = (SEARCH_SIDE - 1) as f64;
            let [x, y] = scaled.point(r / side * (h - 1.0), c / side * (w - 1.0));
            surface.cast_down(x, y).is_some()
        })
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if fits(mid) { lo = mid } else { hi = mid }
    }
    let [cx, cy] = placement.center.map(|v| v * 1e3);
    if lo < 1e-3 {
        let f = surface.footprint();
        return format!(
            "no size of the image fits around its centre ({cx:.1}, {cy:.1}) mm: move image.center well into the part, whose box spans x {:.1}..{:.1} mm, y {:.1}..{:.1} mm",
            f.x_min * 1e3,
            f.x_max * 1e3,
            f.y_min * 1e3,
            f.y_max * 1e3
        );
    }
    // A little inside the largest fit, so that every pixel centre lands.
    let scale = lo * 0.98;
    format!(
        "image.size = [{:.1}, {:.1}] fits at this centre ({cx:.1}, {cy:.1}) mm and rotation ({} deg), or move image.center",
        placement.width_m * scale * 1e3,
        placement.height_m * scale * 1e3,
        placement.rotation_deg
    )
}
