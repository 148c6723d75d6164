//! Serpentine (boustrophedon) frame order with optional overscan frames.

use std::sync::atomic::{AtomicU64, Ordering};

use nalgebra::{Point3, Vector3};
use rayon::prelude::*;

use super::{FrameMap, OffPart, Placement, ProcessImage};
use crate::part::Surface;
use crate::progress::Progress;

/// What a pixel off the part may be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OffPartPolicy {
    /// Every pixel must lie on the part.
    #[default]
    Error,
    /// Pixels of power 0 may miss it (a logo over a hole): their frames
    /// follow the smooth surface's continuation there.
    White,
}

/// How the raster becomes frames.
#[derive(Debug, Clone, Copy)]
pub struct ToolpathSpec {
    /// Frames beyond each row end, on both sides.
    pub overscan: u32,
    /// Frame period in seconds.
    pub dt: f64,
    pub off_part: OffPartPolicy,
}

impl Default for ToolpathSpec {
    fn default() -> Self {
        Self { overscan: 0, dt: 1.0 / 120.0, off_part: OffPartPolicy::Error }
    }
}

/// Per-frame targets in the world frame, in execution order.
#[derive(Debug, Clone, Default)]
pub struct Toolpath {
    pub position: Vec<Point3<f64>>,
    /// Unit tool axis target: the inward surface normal.
    pub axis: Vec<Vector3<f64>>,
    pub power: Vec<f64>,
    pub dt: f64,
    /// Where each frame sits on the raster.
    pub map: FrameMap,
}

#[derive(Debug, thiserror::Error)]
pub enum ToolpathError {
    #[error("{0}")]
    OffPart(Box<OffPart>),
    #[error("frame period dt = {0} s must be positive and finite")]
    BadPeriod(f64),
}

/// One row's surface points and inward normals, and its missed rays.
type RowHits = (Vec<(Point3<f64>, Vector3<f64>)>, Miss);

struct Miss {
    first: Option<(u32, u32)>,
    /// Part-frame (x, y) of each missing pixel centre.
    points: Vec<[f64; 2]>,
}

impl Toolpath {
    pub fn len(&self) -> usize {
        self.position.len()
    }

    pub fn is_empty(&self) -> bool {
        self.position.is_empty()
    }

    pub fn time(&self, frame: usize) -> f64 {
        frame as f64 * self.dt
    }

    /// Projects each pixel centre of `image`, placed on the part by
    /// `placement`, onto `surface` along the part's up axis and orders the frames
    /// serpentine: even rows left to right, odd rows right to left.
    pub fn plan(
        image: &ProcessImage,
        surface: &Surface,
        placement: &Placement,
        spec: ToolpathSpec,
        progress: &dyn Progress,
    ) -> Result<Self, ToolpathError> {
        if !(spec.dt.is_finite() && spec.dt > 0.0) {
            return Err(ToolpathError::BadPeriod(spec.dt));
        }
        let (w, h) = (image.raster.width, image.raster.height);
        let local = |row: u32, col: u32| {
            let [x, y] = placement.point(row as f64, col as f64);
            (x, y)
        };
        let [step_x, step_y] = placement.column_step;
        let row_step = surface.placement().rotation * Vector3::new(step_x, step_y, 0.0);
        let n = spec.overscan as usize;
        let map = FrameMap { width: w as usize, height: h as usize, overscan: n };

        progress.start("ray casting", h as u64);
        let done = AtomicU64::new(0);
        let rows: Vec<RowHits> = (0..h)
            .into_par_iter()
            .map(|row| {
                let mut hits = Vec::with_capacity(w as usize);
                let mut miss = Miss { first: None, points: Vec::new() };
                for col in 0..w {
                    let (x, y) = local(row, col);
                    let white = spec.off_part == OffPartPolicy::White && image.value(row, col) == 0.0;
                    match surface.cast_down(x, y) {
                        Some(hit) => hits.push((hit.point, -hit.normal)),
                        None => match surface.extension(x, y).filter(|_| white) {
                            Some((point, normal)) => hits.push((point, -normal)),
                            None => {
                                miss.first.get_or_insert((row, col));
                                miss.points.push([x, y]);
                                // Keep the row's columns aligned; the plan fails anyway.
                                hits.push((Point3::origin(), Vector3::z()));
                            }
                        },
                    }
                }
                progress.advance(done.fetch_add(1, Ordering::Relaxed) + 1);
                (hits, miss)
            })
            .collect();
        progress.finish();

        if let Some(&first) = rows.iter().find_map(|(_, m)| m.first.as_ref()) {
            let missing = rows.iter().flat_map(|(_, m)| m.points.iter().copied()).collect();
            let off = OffPart::new(surface, placement, image.raster, first, missing);
            return Err(ToolpathError::OffPart(Box::new(off)));
        }

        let total = map.frames();
        let mut path = Toolpath {
            position: Vec::with_capacity(total),
            axis: Vec::with_capacity(total),
            power: Vec::with_capacity(total),
            dt: spec.dt,
            map,
        };
        // Frames in the order of `map`: each row's columns in travel order, between its two ends.
        for (row, (hits, _)) in rows.iter().enumerate() {
            let row = row as u32;
            let forward = row.is_multiple_of(2);
            let order: Vec<u32> = if forward { (0..w).collect() } else { (0..w).rev().collect() };
            let step_of = |end: usize, inner: usize, sign: f64| {
                if w > 1 { hits[end].0 - hits[inner].0 } else { row_step * sign }
            };
            let travel = if forward { 1.0 } else { -1.0 };
            let (first, last) = (order[0] as usize, order[order.len() - 1] as usize);
            let second = order.get(1).map_or(first, |&c| c as usize);
            let before_last = order.len().checked_sub(2).map_or(last, |i| order[i] as usize);
            let lead_step = step_of(first, second, -travel);
            let trail_step = step_of(last, before_last, travel);
            for k in (1..=n).rev() {
                path.push(hits[first].0 + lead_step * k as f64, hits[first].1, 0.0);
            }
            for &col in &order {
                let (p, a) = hits[col as usize];
                path.push(p, a, image.value(row, col));
            }
            for k in 1..=n {
                path.push(hits[last].0 + trail_step * k as f64, hits[last].1, 0.0);
            }
        }
        Ok(path)
    }

    fn push(&mut self, p: Point3<f64>, a: Vector3<f64>, power: f64) {
        self.position.push(p);
        self.axis.push(a);
        self.power.push(power);
    }
}
