//! The tool's real speed over the surface in a retimed program: forward
//! kinematics of consecutive samples while the process is on (the frames'
//! pace is constant, their spacing on a curved part is not).

use nalgebra::SVector;
use rayon::prelude::*;
use serde::Serialize;

use super::plan::Plan;
use super::solve::JobError;
use crate::retime::Program;
use crate::robot::Kinematics;

/// Quantiles of the working point's speed over powered samples, mm/s.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SurfaceSpeed {
    pub min: f64,
    pub p1: f64,
    pub median: f64,
    pub p99: f64,
    pub max: f64,
    /// Sample intervals measured (both ends powered).
    pub intervals: usize,
}

impl SurfaceSpeed {
    /// (p99 - p1) / median: how far the speed, and so the burn, varies.
    pub fn spread(&self) -> f64 {
        (self.p99 - self.p1) / self.median
    }
}

/// The surface speed of `program`, a retiming of `plan`'s solution; `None`
/// when fewer than two consecutive samples are powered.
pub fn surface_speed(plan: &Plan, program: &Program) -> Result<Option<SurfaceSpeed>, JobError> {
    crate::with_dofs!(plan.chain.dofs(), fixed(plan, program))
}

fn fixed<const N: usize>(plan: &Plan, program: &Program) -> Result<Option<SurfaceSpeed>, JobError> {
    let kin = Kinematics::<N>::new(&plan.chain)?;
    let points: Vec<_> =
        program.q.par_chunks_exact(N).map(|q| kin.tool_point_axis(&SVector::from_column_slice(q)).0).collect();
    let mut speeds: Vec<f64> = (0..points.len().saturating_sub(1))
        .into_par_iter()
        .filter(|&k| program.power[k] > 0.0 && program.power[k + 1] > 0.0)
        .map(|k| 1e3 * (points[k + 1] - points[k]).norm() * program.rate)
        .collect();
    if speeds.is_empty() {
        return Ok(None);
    }
    speeds.par_sort_unstable_by(f64::total_cmp);
    let at = |q: f64| speeds[((speeds.len() - 1) as f64 * q).round() as usize];
    Ok(Some(SurfaceSpeed {
        min: speeds[0],
        p1: at(0.01),
        median: at(0.5),
        p99: at(0.99),
        max: speeds[speeds.len() - 1],
        intervals: speeds.len(),
    }))
}
