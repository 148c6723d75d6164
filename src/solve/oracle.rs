//! The test oracle: a dense Cholesky of the whole damped matrix (small T only).

use super::{LinearSolver, SolveError, Solved};
use crate::band::{BlockTridiagonal, kernels};

#[derive(Default)]
pub struct DenseOracle;

impl LinearSolver for DenseOracle {
    fn name(&self) -> &'static str {
        "dense"
    }

    fn solve(&mut self, a: &mut BlockTridiagonal, lambda: &[f64], rhs: &[f64], x: &mut [f64]) -> Solved {
        let dim = a.dim();
        for b in 0..a.batch {
            // Symmetric, so the row-major dense form is also column-major.
            let mut dense = a.to_dense(b);
            kernels::damp_diagonal(dim, &mut dense, lambda[b]);
            kernels::cholesky(dim, &mut dense).map_err(|p| SolveError::pivot(a, b, 0, p.row, p.value))?;
            let xb = &mut x[b * dim..(b + 1) * dim];
            xb.copy_from_slice(&rhs[b * dim..(b + 1) * dim]);
            kernels::solve_lower(dim, &dense, xb);
            kernels::solve_lower_t(dim, &dense, xb);
        }
        Ok(())
    }
}
