//! Initialization for whole-raster programs: per-frame IK on a coarse grid
//! of keyframes (continuation outward from the centre, each keyframe
//! warm-started from its neighbour), bilinear interpolation in joint space
//! for every pixel, linear extrapolation along the row for overscan.

use nalgebra::SVector;
use rayon::prelude::*;

use super::frame_ik::{frame_q, set_frame_q, solve_frame};
use crate::problem::Problem;
use crate::toolpath::FrameMap;

/// Keyframe spacing in pixels.
const SPACING: usize = 16;

fn grid(len: usize) -> Vec<usize> {
    let mut g: Vec<usize> = (0..len).step_by(SPACING).collect();
    if g.last() != Some(&(len - 1)) {
        g.push(len - 1);
    }
    g
}

/// Initial joint values for every trajectory of `problem` (B*T*N).
pub fn initialize<const N: usize>(problem: &Problem<N>, layout: FrameMap, seed: &SVector<f64, N>) -> Vec<f64> {
    let t = problem.frames();
    let mut q = vec![0.0; problem.batch() * t * N];
    q.par_chunks_mut(t * N).enumerate().for_each(|(b, qb)| initialize_one(problem, b, layout, seed, qb));
    q
}

fn initialize_one<const N: usize>(
    problem: &Problem<N>,
    b: usize,
    layout: FrameMap,
    seed: &SVector<f64, N>,
    q: &mut [f64],
) {
    let t = problem.frames();
    let index = |row: usize, col: usize| b * t + layout.frame(row, col);
    let (rows, cols) = (grid(layout.height), grid(layout.width));
    let (rc, cc) = (rows.len() / 2, cols.len() / 2);
    // The centre keyframe to convergence, then up and down its column.
    let mut key = vec![*seed; rows.len() * cols.len()];
    let mut centre = *seed;
    solve_frame(problem, index(rows[rc], cols[cc]), &mut centre, 200, true);
    key[rc * cols.len() + cc] = centre;
    for order in [(rc + 1..rows.len()).collect::<Vec<_>>(), (0..rc).rev().collect()] {
        let mut current = centre;
        for r in order {
            solve_frame(problem, index(rows[r], cols[cc]), &mut current, 40, true);
            key[r * cols.len() + cc] = current;
        }
    }
    // Each keyframe row outward from its centre column, rows in parallel.
    key.par_chunks_mut(cols.len()).enumerate().for_each(|(r, row_keys)| {
        let start = row_keys[cc];
        for order in [(cc + 1..cols.len()).collect::<Vec<_>>(), (0..cc).rev().collect()] {
            let mut current = start;
            for c in order {
                solve_frame(problem, index(rows[r], cols[c]), &mut current, 40, true);
                row_keys[c] = current;
            }
        }
    });
    // Bilinear interpolation between keyframes.
    let span = |grid: &[usize], v: usize| {
        let hi = grid.partition_point(|&g| g < v).clamp(1, grid.len().max(2) - 1).min(grid.len() - 1);
        let lo = hi.saturating_sub(1);
        let f = if grid[hi] == grid[lo] { 0.0 } else { (v - grid[lo]) as f64 / (grid[hi] - grid[lo]) as f64 };
        (lo, hi, f)
    };
    for row in 0..layout.height {
        let (r0, r1, fr) = span(&rows, row);
        for col in 0..layout.width {
            let (c0, c1, fc) = span(&cols, col);
            let k = |r: usize, c: usize| key[r * cols.len() + c];
            let value = k(r0, c0) * ((1.0 - fr) * (1.0 - fc))
                + k(r0, c1) * ((1.0 - fr) * fc)
                + k(r1, c0) * (fr * (1.0 - fc))
                + k(r1, c1) * (fr * fc);
            set_frame_q(q, layout.frame(row, col), &value);
        }
        // Overscan: continue each row end linearly in joint space.
        let per_row = layout.frames_per_row();
        let (first, last) = (row * per_row + layout.overscan, row * per_row + layout.overscan + layout.width - 1);
        let at = frame_q::<N>;
        let (lead, trail) = if layout.width > 1 {
            (at(q, first) - at(q, first + 1), at(q, last) - at(q, last - 1))
        } else {
            (SVector::zeros(), SVector::zeros())
        };
        for kf in 1..=layout.overscan {
            let v = at(q, first) + lead * kf as f64;
            set_frame_q(q, first - kf, &v);
            let v = at(q, last) + trail * kf as f64;
            set_frame_q(q, last + kf, &v);
        }
    }
}
