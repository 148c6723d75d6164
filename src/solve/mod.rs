//! Solvers: the whole-trajectory Levenberg-Marquardt driver and its linear
//! backends, which all solve (A + lambda_b diag(A)) x = rhs on the canonical
//! block-tridiagonal shape.

mod direct;
mod frame_ik;
pub mod gpu;
mod init;
mod lm;
mod oracle;
mod pcg;
mod perframe;
mod spike;

pub use direct::Direct;
pub use frame_ik::solve_frame;
pub use init::{RasterLayout, initialize};
pub use lm::{LmReport, LmRule, LmSettings, levenberg_marquardt};
pub use oracle::DenseOracle;
pub use pcg::{Pcg, PcgSettings};
pub use perframe::{ITERATIONS_PER_FRAME, per_frame_baseline};
pub use spike::Spike;

use crate::band::BlockTridiagonal;

/// A linear system was not positive definite where it must be.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum SolveError {
    #[error(
        "the damped Gauss-Newton matrix is not positive definite: trajectory {trajectory}, frame {frame}, joint {joint} (pivot {pivot:e})"
    )]
    NotPositiveDefinite { trajectory: usize, frame: usize, joint: usize, pivot: f64 },
}

impl SolveError {
    pub(crate) fn pivot(a: &BlockTridiagonal, trajectory: usize, block: usize, row: usize, pivot: f64) -> Self {
        let frames_per_block = a.m / a.dofs;
        SolveError::NotPositiveDefinite {
            trajectory,
            frame: block * frames_per_block + row / a.dofs,
            joint: row % a.dofs,
            pivot,
        }
    }
}

/// What a backend's solve returns.
pub type Solved = Result<(), SolveError>;

/// A linear backend: solves (A + lambda_b diag(A)) x = rhs for every
/// trajectory b. Direct backends factor in place, so `a` may be
/// overwritten (the LM driver assembles it anew each iteration).
pub trait LinearSolver: Send {
    fn name(&self) -> &'static str;
    fn solve(&mut self, a: &mut BlockTridiagonal, lambda: &[f64], rhs: &[f64], x: &mut [f64]) -> Solved;

    /// The direct backend, which can also assemble while it factors.
    fn as_pipelined(&mut self) -> Option<&mut Direct> {
        None
    }
}
