//! `check`: the verdict on a joint path made elsewhere (an earlier solve,
//! another tool) against a job's targets and cell, without solving.

use super::clearance::ClearanceVerdict;
use super::plan::Plan;
use super::solve::{JobError, build_problem, evaluate_trajectory};
use super::verdict::{JointLimits, Tolerance, Verdict};
use crate::problem::Weights;

/// Why a joint path cannot be checked against a plan.
#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error("the joints have {found} columns; the robot has {dofs} joints")]
    Joints { found: usize, dofs: usize },
    #[error("the joints have {found} frames; the job's program has {frames} (same raster, overscan and rate?)")]
    Frames { found: usize, frames: usize },
    #[error("joint value {value} at frame {frame}, joint {joint} is not a finite number")]
    NotFinite { frame: usize, joint: usize, value: f64 },
}

impl crate::error::Kinded for CheckError {
    fn kind(&self) -> crate::error::ErrorKind {
        match self {
            Self::Job(e) => e.kind(),
            _ => crate::error::ErrorKind::Input,
        }
    }
}

/// The verdict (tracking, joint limits, clearance) on `q` (frames x joints, rad).
pub fn check_joints(plan: &Plan, q: &[f64], columns: usize, tolerance: Tolerance) -> Result<Verdict, CheckError> {
    let dofs = plan.chain.dofs();
    if columns != dofs {
        return Err(CheckError::Joints { found: columns, dofs });
    }
    if q.len() != plan.frames() * dofs {
        return Err(CheckError::Frames { found: q.len() / dofs.max(1), frames: plan.frames() });
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(CheckError::NotFinite { frame: i / dofs, joint: i % dofs, value: q[i] });
    }
    crate::with_dofs!(dofs, verdict_of(plan, q, tolerance))
}

fn verdict_of<const N: usize>(plan: &Plan, q: &[f64], tolerance: Tolerance) -> Result<Verdict, CheckError> {
    let (problem, _) = build_problem::<N>(plan, &Weights::default())?;
    let map = plan.toolpath.map;
    let tracking = evaluate_trajectory(&problem, &plan.chain, q, 0, &map, tolerance).tracking;
    let clearance = problem.clearance.as_ref().map(|c| ClearanceVerdict::of(&problem.kin, c, q, &map));
    Ok(Verdict::new(tracking, JointLimits::of(q, &plan.chain, &map), clearance))
}
