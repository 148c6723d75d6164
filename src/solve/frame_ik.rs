//! Per-frame damped least squares on the per-frame objectives alone: the
//! building block of the initialization and of the per-frame baseline.

use nalgebra::SVector;

use crate::problem::Problem;

/// LM on frame `index`'s per-frame terms from `q`, `iterations` steps (or
/// until the step is negligible when `converge`). Returns the final cost.
pub fn solve_frame<const N: usize>(
    problem: &Problem<N>,
    index: usize,
    q: &mut SVector<f64, N>,
    iterations: usize,
    converge: bool,
) -> f64 {
    let mut lambda = 1e-3;
    let mut cost = problem.frame_cost(index, q);
    for _ in 0..iterations {
        let (h, g) = problem.frame_system(index, q);
        let mut damped = h;
        for j in 0..N {
            damped[(j, j)] *= 1.0 + lambda;
        }
        let Some(chol) = damped.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let step = chol.solve(&(-g));
        let trial = *q + step;
        let trial_cost = problem.frame_cost(index, &trial);
        if trial_cost.is_finite() && trial_cost < cost {
            let decrease = cost - trial_cost;
            *q = trial;
            cost = trial_cost;
            // Fall fast: the null space (spin, elbow) is held only by the weak rest term.
            lambda = (lambda / 10.0).max(1e-15);
            if converge && (decrease <= 1e-14 * cost.max(1e-300) || step.norm() < 1e-12) {
                break;
            }
        } else {
            lambda = (lambda * 4.0).min(1e9);
        }
    }
    cost
}

/// Frame `index`'s joint vector in a frame-major buffer.
pub fn frame_q<const N: usize>(q: &[f64], index: usize) -> SVector<f64, N> {
    SVector::from_column_slice(&q[index * N..(index + 1) * N])
}

pub fn set_frame_q<const N: usize>(q: &mut [f64], index: usize, value: &SVector<f64, N>) {
    q[index * N..(index + 1) * N].copy_from_slice(value.as_slice());
}
