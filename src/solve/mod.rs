//! Solvers: the whole-trajectory Levenberg-Marquardt driver and its linear
//! backends, which all solve (A + lambda_b diag(A)) x = rhs on the canonical
//! block-tridiagonal shape.

mod choice;
mod direct;
mod entry;
mod frame_ik;
pub mod gpu;
mod init;
mod lm;
mod oracle;
mod pcg;
mod perframe;
mod spike;
mod twisted;

pub use choice::{Backend, DeviceChoice, Precision};
pub use direct::Direct;
pub use entry::{GpuRun, Replays, SolveOutput, Solver, SolverError, Start, solve};
pub use frame_ik::solve_frame;
pub use init::{carried_share, initialize, warm_start};
pub use lm::{BACKTRACK_STEPS, LmReport, LmRule, LmSettings, Stop, levenberg_marquardt, predicted_decrease};
pub use oracle::DenseOracle;
pub use pcg::{Pcg, PcgSettings};
pub use perframe::{ITERATIONS_PER_FRAME, per_frame_baseline};
pub use spike::Spike;

use crate::band::BlockTridiagonal;

/// A linear system was not positive definite where it must be, or a solver
/// was set up with a setting out of its range.
#[derive(Debug, Clone, thiserror::Error, PartialEq)]
pub enum SolveError {
    #[error(
        "the damped Gauss-Newton matrix is not positive definite: trajectory {trajectory}, frame {frame}, joint {joint} (pivot {pivot:e})"
    )]
    NotPositiveDefinite { trajectory: usize, frame: usize, joint: usize, pivot: f64 },
    #[error("solver setting {name} = {value}: must be {range}")]
    Setting { name: &'static str, value: String, range: String },
}

/// `Ok` where `ok`, else the error naming setting `name`, its value and its range.
pub(crate) fn check_setting(
    ok: bool,
    name: &'static str,
    value: impl std::fmt::Display,
    range: impl Into<String>,
) -> Result<(), SolveError> {
    if ok { Ok(()) } else { Err(SolveError::Setting { name, value: value.to_string(), range: range.into() }) }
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

#[cfg(test)]
mod tests {
    use super::*;
    use gpu::{GpuBackend, GpuSettings};

    fn setting(result: Result<(), SolveError>) -> Option<&'static str> {
        match result {
            Err(SolveError::Setting { name, .. }) => Some(name),
            _ => None,
        }
    }

    #[test]
    fn settings_out_of_range_are_errors_that_name_them() {
        let lm = LmSettings::default();
        assert_eq!(lm.validate(), Ok(()));
        assert_eq!(
            LmSettings { iterations: 0, ..lm }.validate().unwrap_err().to_string(),
            "solver setting lm.iterations = 0: must be at least 1"
        );
        assert_eq!(setting(LmSettings { tolerance: Some(0.0), ..lm }.validate()), Some("lm.tolerance"));
        assert_eq!(setting(LmSettings { initial_damping: 0.0, ..lm }.validate()), Some("lm.initial_damping"));

        let mut a = BlockTridiagonal::zeros(1, 4, 1, 1);
        let (rhs, mut x) = (vec![0.0; 4], vec![0.0; 4]);
        let mut solve = |solver: &mut dyn LinearSolver| solver.solve(&mut a, &[0.0], &rhs, &mut x);
        assert_eq!(setting(solve(&mut Spike::new(Some(0)))), Some("spike.partitions"));
        let pcg = PcgSettings::default();
        assert_eq!(setting(solve(&mut Pcg::new(PcgSettings { tolerance: 0.0, ..pcg }))), Some("pcg.tolerance"));
        assert_eq!(setting(solve(&mut Pcg::new(PcgSettings { max_iterations: 0, ..pcg }))), Some("pcg.max_iterations"));

        let spike = GpuSettings::new(GpuBackend::Spike);
        assert_eq!(spike.validate(), Ok(()));
        assert_eq!(setting(GpuSettings { segment_length: 1, ..spike }.validate()), Some("gpu.segment_length"));
        assert_eq!(
            setting(GpuSettings { deep_segment_length: 0, ..spike }.validate()),
            Some("gpu.deep_segment_length")
        );
        // Direct has no segments to cut.
        assert_eq!(GpuSettings { segment_length: 1, ..GpuSettings::new(GpuBackend::Direct) }.validate(), Ok(()));
    }
}
