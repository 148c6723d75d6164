//! Each frame's closest approaches up to a cap, what the verdict's
//! clearance and clearance.png report: the smallest clearance and its pair,
//! the pair deepest inside its margin, and the map's value. The CPU pass
//! here and the device's `approaches` kernel (kernels/lm.cu) visit the
//! pairs in the same order against the same thresholds.

use std::cell::Cell;

use nalgebra::SVector;
use rayon::prelude::*;

use super::{Clearance, Pair, PairTrack};
use crate::robot::Kinematics;

/// Clearances above this are reported as "at least", metres: the pairs
/// beyond it are skipped, which keeps a million-frame check fast.
pub const APPROACH_CAP_M: f64 = 0.1;

/// One frame's closest approaches.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameApproach {
    /// The smallest clearance of any pair (at most the cap), metres, and which pair.
    pub min: f64,
    pub pair: Option<usize>,
    /// How deep the pair deepest inside its margin is inside it (0 if none), and which.
    pub inside: f64,
    pub inside_pair: Option<usize>,
    /// The smallest clearance of every pair but the tool head against the
    /// part outside its margin (at most the cap): what the map draws.
    pub map: f64,
}

impl FrameApproach {
    /// Nothing within the cap yet.
    pub fn clear() -> Self {
        Self { min: APPROACH_CAP_M, pair: None, inside: 0.0, inside_pair: None, map: APPROACH_CAP_M }
    }
}

/// Frames a pass of the CPU check carries pair bounds along.
const PASS_FRAMES: usize = 2048;

impl Clearance {
    /// Below what clearance `pair` could still change `frame`'s record.
    fn telling(&self, pair: &Pair, frame: &FrameApproach) -> f64 {
        let map = if self.works_at_part(pair) { frame.map.min(pair.margin) } else { frame.map };
        frame.min.max(map).max(pair.margin - frame.inside).min(APPROACH_CAP_M)
    }

    /// `frame` with pair `index` at `clearance` taken in.
    fn take_in(&self, frame: &mut FrameApproach, index: usize, clearance: f64) {
        let pair = &self.pairs[index];
        if clearance < frame.min {
            (frame.min, frame.pair) = (clearance, Some(index));
        }
        if pair.margin - clearance > frame.inside {
            (frame.inside, frame.inside_pair) = (pair.margin - clearance, Some(index));
        }
        // The tool head works at the part: it shows only inside its margin.
        if !self.works_at_part(pair) || clearance < pair.margin {
            frame.map = frame.map.min(clearance);
        }
    }

    /// Every frame's approaches for `q` (frames x N), in runs of frames
    /// that carry their pairs' bounds (the same values as every pair
    /// visited to the cap, found sooner).
    pub fn approaches<const N: usize>(&self, kin: &Kinematics<N>, q: &[f64]) -> Vec<FrameApproach> {
        q.par_chunks(N * PASS_FRAMES)
            .flat_map_iter(|run| {
                let mut track = PairTrack::new(self.pairs.len());
                run.chunks_exact(N).map(move |qf| self.frame_approach(kin, qf, &mut track))
            })
            .collect()
    }

    fn frame_approach<const N: usize>(&self, kin: &Kinematics<N>, qf: &[f64], track: &mut PairTrack) -> FrameApproach {
        let body = kin.point_axis_body(&SVector::from_column_slice(qf)).2;
        let frame = Cell::new(FrameApproach::clear());
        self.visit_tracked::<N, false>(
            &body,
            |pair| self.telling(pair, &frame.get()),
            Some(track),
            |s| {
                let mut f = frame.get();
                self.take_in(&mut f, s.pair, s.clearance);
                frame.set(f);
            },
        );
        frame.into_inner()
    }
}
