//! Which frames surely have no clearance cost, so that most evaluations skip
//! the arm's geometry. Per frame it keeps a configuration q0 and a slack s:
//! at q0 every pair's clearance exceeds its margin by at least s. A capsule
//! moves at most sum_j lever_j |q_j - q0_j| (see `Body::levers`), a pair's
//! clearance then changes by at most twice that (both capsules of a self
//! pair move; the part's interpolated field changes by at most sqrt 3 per
//! metre), so while that stays below s the frame's hinges are all zero: the
//! same cost and system as a full evaluation, bit for bit.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering, fence};

/// How far beyond its margin a pair is resolved exactly when its frame is
/// evaluated, metres: the largest slack a frame can record.
pub const MEMO_RESERVE: f64 = 0.01;

/// Rounding and the box's golden-section search, metres.
const MEMO_TOLERANCE: f64 = 1e-9;

/// Per frame: a version (odd while written, 0 never), the slack, then q0.
/// A reader that sees the version change or odd does not trust the entry,
/// so threads evaluating one frame at once never mix two entries.
#[derive(Debug)]
pub struct Memo {
    levers: Vec<f64>,
    entries: OnceLock<Box<[AtomicU64]>>,
}

/// A copy starts empty: what a clone's geometry keeps is its own to learn.
impl Clone for Memo {
    fn clone(&self) -> Self {
        Self::new(self.levers.clone())
    }
}

impl Memo {
    pub fn new(levers: Vec<f64>) -> Self {
        Self { levers, entries: OnceLock::new() }
    }

    fn stride(&self) -> usize {
        2 + self.levers.len()
    }

    fn entry(&self, index: usize) -> Option<&[AtomicU64]> {
        let stride = self.stride();
        self.entries.get()?.get(index * stride..(index + 1) * stride)
    }

    /// True where frame `index` surely costs nothing at `q`.
    pub fn clear(&self, index: usize, q: &[f64]) -> bool {
        let Some(entry) = self.entry(index) else { return false };
        let version = entry[0].load(Ordering::Acquire);
        if version == 0 || version & 1 == 1 {
            return false;
        }
        let slack = f64::from_bits(entry[1].load(Ordering::Relaxed));
        let moved: f64 = self
            .levers
            .iter()
            .zip(q)
            .zip(&entry[2..])
            .map(|((lever, q), q0)| lever * (q - f64::from_bits(q0.load(Ordering::Relaxed))).abs())
            .sum();
        fence(Ordering::Acquire);
        // NaN in q or an infinite lever never passes.
        entry[0].load(Ordering::Relaxed) == version && 2.0 * moved + MEMO_TOLERANCE < slack
    }

    /// Records that at `q` frame `index` had `slack` (of `frames` in all).
    pub fn note(&self, index: usize, frames: usize, q: &[f64], slack: f64) {
        if slack <= MEMO_TOLERANCE {
            return;
        }
        let stride = self.stride();
        let entries = self.entries.get_or_init(|| (0..frames * stride).map(|_| AtomicU64::new(0)).collect());
        let Some(entry) = entries.get(index * stride..(index + 1) * stride) else { return };
        let version = entry[0].load(Ordering::Relaxed);
        // Another thread is writing it: its entry is as good as ours.
        if version & 1 == 1
            || entry[0].compare_exchange(version, version + 1, Ordering::Acquire, Ordering::Relaxed).is_err()
        {
            return;
        }
        entry[1].store(slack.to_bits(), Ordering::Relaxed);
        for (slot, q) in entry[2..].iter().zip(q) {
            slot.store(q.to_bits(), Ordering::Relaxed);
        }
        entry[0].store(version + 2, Ordering::Release);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_is_clear_while_the_arm_moves_less_than_half_its_slack() {
        let memo = Memo::new(vec![1.0, 0.5]);
        assert!(!memo.clear(3, &[0.0, 0.0]), "nothing is known before a note");
        memo.note(3, 8, &[0.0, 0.0], 0.01);
        assert!(memo.clear(3, &[0.004, 0.0]));
        assert!(memo.clear(3, &[0.0, -0.009]));
        assert!(!memo.clear(3, &[0.004, 0.003]), "2 (0.004 + 0.0015) > 0.01");
        assert!(!memo.clear(2, &[0.0, 0.0]), "another frame knows nothing");
        assert!(!memo.clear(3, &[f64::NAN, 0.0]));
        assert!(!memo.clear(9, &[0.0, 0.0]), "beyond the frames noted");
        memo.note(3, 8, &[1.0, 0.0], 0.0);
        assert!(memo.clear(3, &[0.0, 0.0]), "a frame inside its margin leaves the old entry");
        assert!(!memo.clone().clear(3, &[0.0, 0.0]), "a clone starts empty");
    }

    #[test]
    fn an_infinite_lever_never_skips() {
        let memo = Memo::new(vec![f64::INFINITY]);
        memo.note(0, 1, &[0.0], 0.01);
        assert!(!memo.clear(0, &[0.0]));
        assert!(!memo.clear(0, &[1e-6]));
    }
}
