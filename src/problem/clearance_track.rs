//! Bounds carried from one configuration to the next along a pass over a
//! program (the verdict's), so that pairs far above their cutoff cost no
//! geometry. A pair's computed clearance changes by at most L times how far
//! its capsules' ends moved: L = 1 per capsule for planes, boxes and
//! capsule pairs (exact distances, the box's to its golden-section error),
//! the field's steepest slope for a mesh read at the same number of
//! samples. A pair whose last bound minus that change is at or above its
//! cutoff is skipped: the pass gives what visiting every pair gives.

use nalgebra::Point3;

use super::clearance::MAX_CAPSULES;

/// How far beyond its cutoff a pass resolves a pair, metres: the room its
/// bound has to shrink over the next configurations.
pub(super) const TRACK_RESERVE: f64 = 0.01;

/// Rounding and the box's golden-section search, metres, taken off every carried bound.
pub(super) const TRACK_TOLERANCE: f64 = 1e-9;

/// What one configuration left for the next: each capsule's ends and each
/// pair's lower bound on its computed clearance.
#[derive(Debug, Clone)]
pub struct PairTrack {
    pub(super) ends: [(Point3<f64>, Point3<f64>); MAX_CAPSULES],
    pub(super) bound: Vec<f64>,
    /// Per pair: where along its capsule it came closest, the fraction a field reads first.
    pub(super) first: Vec<f64>,
    pub(super) started: bool,
}

impl PairTrack {
    /// A pass over configurations of `pairs` pairs; the first visits every pair.
    pub fn new(pairs: usize) -> Self {
        Self {
            ends: [(Point3::origin(), Point3::origin()); MAX_CAPSULES],
            bound: vec![0.0; pairs],
            first: vec![1.0; pairs],
            started: false,
        }
    }

    /// How far capsule `c`'s ends moved since the last configuration.
    pub(super) fn moved(&self, c: usize, now: &(Point3<f64>, Point3<f64>)) -> f64 {
        let (a, b) = self.ends[c];
        (now.0 - a).norm().max((now.1 - b).norm())
    }
}
