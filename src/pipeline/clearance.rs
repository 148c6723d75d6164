//! How close the arm comes to the part, the fixtures and itself over a
//! whole program: the verdict's clearance part and the per-frame values
//! that clearance.png draws.

use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;

use super::verdict::Pixel;
use crate::problem::Clearance;
use crate::robot::Kinematics;
use crate::toolpath::FrameMap;

/// Clearances above this are reported as "at least": the pairs beyond it
/// are skipped, which keeps a million-frame check fast.
pub const CLEARANCE_CAP_M: f64 = 0.1;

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
    /// Frames with a pair inside its margin, and below zero.
    pub frames_below_margin: usize,
    pub frames_colliding: usize,
    pub frames: usize,
    pub cap_m: f64,
    /// The smallest margin of any pair, metres (for the map).
    pub margin_m: f64,
    /// Per frame: the smallest clearance (at most the cap), metres.
    #[serde(skip)]
    pub per_frame: Vec<f64>,
}

impl ClearanceVerdict {
    /// Checks every frame of `q` (frames x N).
    pub fn of<const N: usize>(kin: &Kinematics<N>, clearance: &Clearance, q: &[f64], map: &FrameMap) -> Self {
        let per: Vec<(f64, Option<usize>, bool)> = q
            .par_chunks_exact(N)
            .map(|qf| {
                let body = kin.body_state(&SVector::from_column_slice(qf)).1;
                let (d, pair) = clearance.closest(&body, CLEARANCE_CAP_M);
                // Inside a margin: some pair below its own margin.
                let mut inside = false;
                clearance.visit(&body, |p| p.margin, |_| inside = true);
                (d, pair, inside)
            })
            .collect();
        let (mut best, mut at) = (CLEARANCE_CAP_M, None);
        for (f, &(d, pair, _)) in per.iter().enumerate() {
            if d < best || (d.is_nan() && !best.is_nan()) {
                best = d;
                at = Some((f, pair));
            }
        }
        let frames_colliding = per.iter().filter(|(d, _, _)| d.is_nan() || *d < 0.0).count();
        Self {
            ok: frames_colliding == 0,
            min_m: best,
            pixel: Pixel::of(map, at.map_or(0, |(f, _)| f)),
            pair: at.and_then(|(_, p)| p).map(|p| clearance.pair_name(p)),
            frames_below_margin: per.iter().filter(|(_, _, inside)| *inside).count(),
            frames_colliding,
            frames: per.len(),
            cap_m: CLEARANCE_CAP_M,
            margin_m: clearance.pairs.iter().map(|p| p.margin).fold(f64::INFINITY, f64::min),
            per_frame: per.into_iter().map(|(d, _, _)| d).collect(),
        }
    }

    pub fn line(&self) -> String {
        let pair = self.pair.as_deref().unwrap_or("nothing within 100 mm");
        let at = format!("row {}, column {}", self.pixel.row, self.pixel.column);
        if self.ok {
            let min = if self.pair.is_some() { format!("min {:.1} mm", 1e3 * self.min_m) } else { "min >= 100 mm".into() };
            let inside = if self.frames_below_margin > 0 {
                format!("; {} frames inside a margin", self.frames_below_margin)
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
