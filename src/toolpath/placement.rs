//! Where the image lies on the part: a rectangle of a given size, centred
//! and turned about the projection axis in the part frame, or (by default)
//! the part's whole footprint; each pixel centre is a point (x, y) there.

use serde::Serialize;

use super::Raster;
use crate::part::Footprint;

/// The image's width and height on the part, mm; one may be left to the
/// raster's aspect ratio (square pixels).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImageSize {
    pub width_mm: Option<f64>,
    pub height_mm: Option<f64>,
}

/// How the job places the image (the `[image]` keys size, center, rotation).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct PlacementSpec {
    /// `None`: the footprint's size.
    pub size: Option<ImageSize>,
    /// Part-frame (x, y) of the image centre, mm; `None`: the footprint centre.
    pub center_mm: Option<[f64; 2]>,
    /// Turn about the projection axis (part +z), degrees, counter-clockwise seen from above.
    pub rotation_deg: f64,
}

/// Pixel centres as `corner + (col + 0.5) * column_step + (row + 0.5) * row_step`
/// (part frame, metres; row 0 at the image's top, toward +y before the turn).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Placement {
    pub corner: [f64; 2],
    pub column_step: [f64; 2],
    pub row_step: [f64; 2],
    pub width_m: f64,
    pub height_m: f64,
    pub center: [f64; 2],
    pub rotation_deg: f64,
}

impl Placement {
    pub fn new(spec: &PlacementSpec, footprint: &Footprint, raster: Raster) -> Self {
        let (w, h) = (raster.width as f64, raster.height as f64);
        let (width_m, height_m) = match spec.size {
            None => (footprint.width(), footprint.depth()),
            Some(ImageSize { width_mm: Some(width), height_mm: Some(height) }) => (width * 1e-3, height * 1e-3),
            Some(ImageSize { width_mm: Some(width), height_mm: None }) => (width * 1e-3, width * 1e-3 * h / w),
            Some(ImageSize { width_mm: None, height_mm: Some(height) }) => (height * 1e-3 * w / h, height * 1e-3),
            Some(ImageSize { width_mm: None, height_mm: None }) => (footprint.width(), footprint.depth()),
        };
        let default_center = [0.5 * (footprint.x_min + footprint.x_max), 0.5 * (footprint.y_min + footprint.y_max)];
        let center = spec.center_mm.map_or(default_center, |[x, y]| [x * 1e-3, y * 1e-3]);
        let (sin, cos) = spec.rotation_deg.to_radians().sin_cos();
        let (pitch_x, pitch_y) = (width_m / w, height_m / h);
        let column_step = [pitch_x * cos, pitch_x * sin];
        let row_step = [pitch_y * sin, -pitch_y * cos];
        // The filled footprint keeps its exact corner (x_min, y_max).
        let corner = if spec.size.is_none() && spec.center_mm.is_none() && spec.rotation_deg == 0.0 {
            [footprint.x_min, footprint.y_max]
        } else {
            corner_of(center, column_step, row_step, raster)
        };
        Self { corner, column_step, row_step, width_m, height_m, center, rotation_deg: spec.rotation_deg }
    }

    /// Part-frame (x, y) of a pixel centre; fractional rows and columns too.
    pub fn point(&self, row: f64, col: f64) -> [f64; 2] {
        let (u, v) = (col + 0.5, row + 0.5);
        [
            self.corner[0] + u * self.column_step[0] + v * self.row_step[0],
            self.corner[1] + u * self.column_step[1] + v * self.row_step[1],
        ]
    }

    /// Pixel pitch along the rows and down the columns, metres.
    pub fn pitch(&self) -> [f64; 2] {
        [self.column_step[0].hypot(self.column_step[1]), self.row_step[0].hypot(self.row_step[1])]
    }

    /// The image's corners (part frame, metres), in order around it.
    pub fn outline(&self, raster: Raster) -> [[f64; 2]; 4] {
        let (w, h) = (raster.width as f64, raster.height as f64);
        [self.point(-0.5, -0.5), self.point(-0.5, w - 0.5), self.point(h - 0.5, w - 0.5), self.point(h - 0.5, -0.5)]
    }

    /// The same placement at `scale` times the size, about the same centre.
    pub fn scaled(&self, scale: f64, raster: Raster) -> Self {
        let column_step = self.column_step.map(|c| c * scale);
        let row_step = self.row_step.map(|r| r * scale);
        let corner = corner_of(self.center, column_step, row_step, raster);
        Self { corner, column_step, row_step, width_m: self.width_m * scale, height_m: self.height_m * scale, ..*self }
    }
}

/// The corner from which `raster` pixels of these steps are centred on `center`.
fn corner_of(center: [f64; 2], column_step: [f64; 2], row_step: [f64; 2], raster: Raster) -> [f64; 2] {
    let (w, h) = (raster.width as f64, raster.height as f64);
    [center[0] - 0.5 * (w * column_step[0] + h * row_step[0]), center[1] - 0.5 * (w * column_step[1] + h * row_step[1])]
}

#[cfg(test)]
mod tests {
    use super::*;

    const FOOTPRINT: Footprint = Footprint { x_min: -0.2, x_max: 0.2, y_min: -0.16, y_max: 0.16, z_top: 0.0 };

    #[test]
    fn the_default_fills_the_footprint_exactly_as_before() {
        let raster = Raster { width: 8, height: 4 };
        let p = Placement::new(&PlacementSpec::default(), &FOOTPRINT, raster);
        let [x, y] = p.point(1.0, 2.0);
        assert_eq!(x, -0.2 + 2.5 * (0.4 / 8.0));
        assert_eq!(y, 0.16 - 1.5 * (0.32 / 4.0));
        assert_eq!(p.pitch(), [0.05, 0.08]);
    }

    #[test]
    fn a_sized_centred_turned_image_has_its_corners_where_asked() {
        let raster = Raster { width: 150, height: 100 };
        let spec = PlacementSpec {
            size: Some(ImageSize { width_mm: Some(150.0), height_mm: None }),
            center_mm: Some([10.0, -20.0]),
            rotation_deg: 90.0,
        };
        let p = Placement::new(&spec, &FOOTPRINT, raster);
        assert!((p.height_m - 0.1).abs() < 1e-15, "aspect kept: {}", p.height_m);
        let [a, b, c, _] = p.outline(raster);
        // Turned 90 deg counter-clockwise: the image's top edge (150 mm) runs along +y.
        let centre = [(a[0] + c[0]) / 2.0, (a[1] + c[1]) / 2.0];
        assert!((centre[0] - 0.01).abs() < 1e-12 && (centre[1] + 0.02).abs() < 1e-12, "{centre:?}");
        let top = [b[0] - a[0], b[1] - a[1]];
        assert!(top[0].abs() < 1e-12 && (top[1] - 0.15).abs() < 1e-12, "{top:?}");
        let half = p.scaled(0.5, raster);
        let [a2, _, c2, _] = half.outline(raster);
        assert!(((c2[0] - a2[0]) - 0.5 * (c[0] - a[0])).abs() < 1e-12);
        assert_eq!(half.center, p.center);
    }
}
