//! The pipeline every command shares: plan -> problem -> solve -> retime ->
//! outputs, each step a typed value handed to the next. Commands (`run`,
//! `solve`, `repose`, `search-pose`, `bench`) differ only in which steps
//! they take and what they print.

pub mod bench;
mod cell;
mod check;
mod clearance;
mod device;
mod outputs;
mod plan;
mod report;
mod run;
pub mod search;
mod session;
mod solve;
mod surface_speed;
mod verdict;

pub use cell::{Cell, CellError, CellSummary, FieldReport};
pub use check::{CheckError, check_joints};
pub use clearance::{CLEARANCE_CAP_M, ClearanceVerdict};
pub use device::{
    DeviceError, default_backend, describe as describe_device, gpu, on_gpu, open_beside as open_device_beside,
};
#[cfg(feature = "rerun")]
pub use outputs::write_recording;
pub use outputs::{compare_picture, link_points, reversal_picture, write_run, write_solve};
pub use plan::{Plan, PlanError, PlanSettings, PlanSummary, Stretch, SurfaceFit, Timings};
pub use report::{Baseline, Report, Times};
pub use run::{RunError, RunOutput, RunSettings, check_rate_limits, finish, limits, rate_limits, run};
#[cfg(feature = "rerun")]
pub use session::SessionRecording;
pub use session::{Axis, Change, ReposeError, Session, SolveRecord};
pub use solve::{
    Evaluation, JobError, Solution, SolveFrom, SolveSettings, build_problem, evaluate_trajectory, gpu_settings,
    problem_with_rest, solve_plan, solve_plan_beside, solve_plan_from, solver, targets, windows,
};
pub use surface_speed::{SurfaceSpeed, surface_speed};
pub use verdict::{Closest, JointLimits, Pixel, Program, Tolerance, TrackedPixel, Tracking, Verdict};
