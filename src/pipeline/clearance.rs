//! How close the arm comes to the part, the fixtures and itself over a
//! whole program: the verdict's clearance part and the per-frame values
//! that clearance.png draws.

use serde::Serialize;

use super::verdict::Pixel;
use crate::problem::{Clearance, FrameApproach};
use crate::robot::Kinematics;
use crate::toolpath::FrameMap;

/// Clearances above this are reported as "at least".
pub use crate::problem::APPROACH_CAP_M as CLEARANCE_CAP_M;

/// The closest approach over the program.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ClearanceVerdict {
    /// No frame has a pair below zero.
    pub ok: bool,
    /// The minimum clearance over the program, metres (at most the cap).
    pub min_m: f64,
    #[serde(flatten)]
    pub pixel: Pixel,
    /// "fr3_link6 vs fixture 'clamp'"; `None` when nothing comes within the cap.
    pub pair: Option<String>,
    /// How far the pair deepest inside its own margin is inside it, metres
    /// (0: every pair keeps its margin), which pair and where.
    pub inside_m: f64,
    pub inside_pair: Option<String>,
    pub inside_pixel: Pixel,
    /// Frames with a pair inside its margin, and below zero.
    pub frames_below_margin: usize,
    pub frames_colliding: usize,
    pub frames: usize,
    pub cap_m: f64,
    /// The smallest margin of any pair, metres (for the map).
    pub margin_m: f64,
    /// Per frame: the smallest clearance (at most the cap), metres, of
    /// every pair but the tool head against the part outside its margin.
    #[serde(skip)]
    pub per_frame: Vec<f64>,
}

impl ClearanceVerdict {
    /// Checks every frame of `q` (frames x N) on the CPU.
    pub fn of<const N: usize>(kin: &Kinematics<N>, clearance: &Clearance, q: &[f64], map: &FrameMap) -> Self {
        Self::from_approaches(clearance, &clearance.approaches(kin, q), map)
    }

    /// The verdict of every frame's approaches (measured here or on the device).
    pub fn from_approaches(clearance: &Clearance, per: &[FrameApproach], map: &FrameMap) -> Self {
        let (mut best, mut at) = (CLEARANCE_CAP_M, None);
        let (mut deepest, mut deepest_at) = (0.0, None);
        for (f, c) in per.iter().enumerate() {
            if c.min < best || (c.min.is_nan() && !best.is_nan()) {
                best = c.min;
                at = Some((f, c.pair));
            }
            if c.inside > deepest {
                (deepest, deepest_at) = (c.inside, Some((f, c.inside_pair)));
            }
        }
        let frames_colliding = per.iter().filter(|c| c.min.is_nan() || c.min < 0.0).count();
        Self {
            ok: frames_colliding == 0,
            min_m: best,
            pixel: Pixel::of(map, at.map_or(0, |(f, _)| f)),
            pair: at.and_then(|(_, p)| p).map(|p| clearance.pair_name(p)),
            inside_m: deepest,
            inside_pair: deepest_at.and_then(|(_, p)| p).map(|p| clearance.pair_name(p)),
            inside_pixel: Pixel::of(map, deepest_at.map_or(0, |(f, _)| f)),
            frames_below_margin: per.iter().filter(|c| c.inside_pair.is_some()).count(),
            frames_colliding,
            frames: per.len(),
            cap_m: CLEARANCE_CAP_M,
            margin_m: clearance.pairs.iter().map(|p| p.margin).fold(f64::INFINITY, f64::min),
            per_frame: per.iter().map(|c| c.map).collect(),
        }
    }

    /// clearance.png: the smallest clearance per frame over the raster.
    pub fn picture(&self, map: &FrameMap) -> image::RgbImage {
        let title = "smallest clearance of the arm to the part, fixtures and itself (the tool head: inside its margin)";
        crate::report::clearance_picture(map, &self.per_frame, self.margin_m, self.cap_m, title)
    }

    pub fn line(&self) -> String {
        let pair = self.pair.as_deref().unwrap_or("nothing within 100 mm");
        let at = format!("row {}, column {}", self.pixel.row, self.pixel.column);
        if self.ok {
            let min =
                if self.pair.is_some() { format!("min {:.1} mm", 1e3 * self.min_m) } else { "min >= 100 mm".into() };
            let inside = if let Some(pair) = self.inside_pair.as_deref().filter(|_| self.frames_below_margin > 0) {
                format!(
                    "; {} frames inside a margin, deepest {:.1} mm: {pair} at row {}, column {}",
                    self.frames_below_margin,
                    1e3 * self.inside_m,
                    self.inside_pixel.row,
                    self.inside_pixel.column
                )
            } else {
                String::new()
            };
            format!("clearance: ok ({min}, {pair} at {at}{inside})")
        } else {
            format!(
                "clearance: COLLISION at {} of {} frames (deepest {:.1} mm, {pair} at {at}); clearance.png shows where",
                self.frames_colliding,
                self.frames,
                -1e3 * self.min_m
            )
        }
    }
}
