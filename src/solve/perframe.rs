//! The baseline today's tools use: sequential, warm-started per-frame LM
//! on the same per-frame objectives and no temporal terms, 16 iterations
//! per frame, frame 0 solved to convergence. Trajectories run in parallel;
//! frames within one cannot.

use nalgebra::SVector;
use rayon::prelude::*;

use super::frame_ik::{set_frame_q, solve_frame};
use crate::problem::Problem;
use crate::progress::Progress;

pub const ITERATIONS_PER_FRAME: usize = 16;

/// Solves every frame in order from `seed`; returns q (B*T*N) and the
/// final per-frame cost summed per trajectory.
pub fn per_frame_baseline<const N: usize>(
    problem: &Problem<N>,
    seed: &SVector<f64, N>,
    progress: &dyn Progress,
) -> (Vec<f64>, Vec<f64>) {
    let t = problem.frames();
    let mut q = vec![0.0; problem.batch() * t * N];
    let mut costs = vec![0.0; problem.batch()];
    progress.start("per-frame IK", (problem.batch() * t) as u64);
    let done = std::sync::atomic::AtomicU64::new(0);
    q.par_chunks_mut(t * N).zip(costs.par_iter_mut()).enumerate().for_each(|(b, (qb, cost))| {
        let mut current = *seed;
        *cost = solve_frame(problem, b * t, &mut current, 500, true);
        set_frame_q(qb, 0, &current);
        for f in 1..t {
            *cost += solve_frame(problem, b * t + f, &mut current, ITERATIONS_PER_FRAME, false);
            set_frame_q(qb, f, &current);
            if f % 65536 == 0 {
                progress.advance(done.fetch_add(65536, std::sync::atomic::Ordering::Relaxed) + 65536);
            }
        }
    });
    progress.finish();
    (q, costs)
}
