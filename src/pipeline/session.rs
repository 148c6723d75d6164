//! `engrave repose`: solve a job once, then move, turn or place the part by
//! line commands and re-solve after each change, warm-started from the
//! solution before it.
//!
//! A change re-plans by [`Plan::reposed`] (no ray casts) and starts LM from
//! the previous solution carried over to the new targets
//! ([`SolveFrom::warm`]), with an early-stop tolerance. Every solve of a session
//! keeps the rest pose of its first solve (the per-frame IK at the raster
//! centre of the starting pose): re-computing it for each pose would move the
//! weakly held null-space motion (elbow, spin) everywhere, the slowest mode
//! of LM, and a warm start would spend its iterations there. With one rest
//! pose a solve's result depends on the pose (and the session's start) only,
//! not on the moves that led there, and `solve cold` solves exactly the
//! problem a warm re-solve solves.

use std::time::Instant;

use nalgebra::{UnitQuaternion, Vector3};

use super::plan::{Plan, PlanError, PlanSettings};
use super::solve::{self, JobError, Solution, SolveFrom, SolveSettings};
use crate::config::{JobFile, JobFileError};
use crate::error::{ErrorKind, Kinded};
use crate::part::{Pose, PoseText};
use crate::progress::Progress;
use crate::report::metrics::TrajectoryMetrics;
use crate::solve::gpu::KeptSolve;

/// A world-frame axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
    Z,
}

impl Axis {
    fn unit(self) -> nalgebra::Unit<Vector3<f64>> {
        match self {
            Axis::X => Vector3::x_axis(),
            Axis::Y => Vector3::y_axis(),
            Axis::Z => Vector3::z_axis(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Axis::X => "x",
            Axis::Y => "y",
            Axis::Z => "z",
        }
    }
}

/// A change of the part's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Change {
    /// Translate by (dx, dy, dz) millimetres in the world frame.
    Move([f64; 3]),
    /// Turn by `degrees` about a world-frame axis through the part origin.
    Rotate(Axis, f64),
    /// Place the part here.
    Pose(Pose),
}

impl Change {
    /// The pose after this change of `pose`.
    pub fn apply(&self, pose: &Pose) -> Pose {
        match *self {
            Change::Move([dx, dy, dz]) => {
                Pose { x: pose.x + dx * 1e-3, y: pose.y + dy * 1e-3, z: pose.z + dz * 1e-3, ..*pose }
            }
            Change::Rotate(axis, degrees) => {
                let turn = UnitQuaternion::from_axis_angle(&axis.unit(), degrees.to_radians());
                let (roll, pitch, yaw) = (turn * pose.isometry().rotation).euler_angles();
                Pose { roll, pitch, yaw, ..*pose }
            }
            Change::Pose(to) => to,
        }
    }
}

impl std::fmt::Display for Change {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Change::Move([dx, dy, dz]) => write!(f, "move {dx} {dy} {dz} mm"),
            Change::Rotate(axis, degrees) => write!(f, "rotate {} {degrees} deg", axis.name()),
            Change::Pose(pose) => write!(f, "pose {}", PoseText(pose)),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ReposeError {
    #[error(transparent)]
    JobFile(#[from] JobFileError),
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Job(#[from] JobError),
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Recording(#[from] crate::report::recording::RecordingError),
}

impl Kinded for ReposeError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::JobFile(e) => e.kind(),
            Self::Plan(e) => e.kind(),
            Self::Job(e) => e.kind(),
            #[cfg(feature = "rerun")]
            Self::Recording(_) => ErrorKind::Failure,
        }
    }
}

/// What one solve of the session did, and how good its result is.
#[derive(Debug, Clone)]
pub struct SolveRecord {
    /// 1 for the first solve of the session.
    pub index: usize,
    /// What led to it: `start`, a change, `solve` or `solve cold`.
    pub cause: String,
    pub warm: bool,
    /// Re-planning (or, for the first solve, planning) seconds.
    pub plan_s: f64,
    pub solve_s: f64,
    /// Of `solve_s`: the initial guess (the per-frame initialization).
    pub init_s: f64,
    /// Of `solve_s`, on a GPU: the device's part (set-up or reload, run,
    /// read-back), and whether the session's device solve was reused.
    pub device: Option<(f64, bool)>,
    pub iterations: usize,
    /// LM iterations of the session's last cold solve.
    pub cold_iterations: usize,
    /// A warm start that ended outside tolerance, so the pose was solved
    /// cold too (the better of the two is this record's): its iterations.
    pub warm_miss: Option<usize>,
    pub final_cost: f64,
    pub metrics: TrajectoryMetrics,
    pub joints: Vec<String>,
}

impl std::fmt::Display for SolveRecord {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let (image, all) = (&self.metrics.image, &self.metrics.all);
        let joint = |j: usize| self.joints.get(j).map_or("?", String::as_str);
        write!(
            f,
            "solve {} ({}): plan {:.2} s, solve {:.2} s (initial guess {:.2} s",
            self.index, self.cause, self.plan_s, self.solve_s, self.init_s
        )?;
        if let Some((device_s, reused)) = self.device {
            let set_up = if reused { "reused" } else { "set up" };
            write!(f, ", on the card {device_s:.3} s, its solve {set_up}")?;
        }
        write!(f, "), {} iterations ", self.iterations)?;
        match (self.warm, self.warm_miss) {
            (true, _) => write!(f, "warm (cold took {})", self.cold_iterations)?,
            (false, Some(warm)) => write!(f, "cold (the warm start ended outside tolerance after {warm})")?,
            (false, None) => write!(f, "cold")?,
        }
        write!(
            f,
            ", pos max {:.2e} mm, axis max {:.2e} deg, peak jerk {:.1} rad/s^3 ({}), limit margin {:.3} rad ({}), cost {:.6e}",
            image.pos_err_mm.max,
            image.axis_err_deg.max,
            all.qddd_max,
            joint(all.qddd_max_joint),
            all.limit_margin_rad,
            joint(all.limit_margin_joint),
            self.final_cost
        )
    }
}

/// A job being re-posed: its current plan and solution.
pub struct Session {
    job: JobFile,
    settings: SolveSettings,
    plan: Plan,
    solution: Solution,
    last: SolveRecord,
    /// The device solve, kept between re-solves (on the GPU).
    kept: KeptSolve,
}

impl Session {
    /// Plans `job` and solves it cold (with the job's `solver.tolerance`,
    /// like every re-solve of the session), without timed GPU replays.
    pub fn start(job: JobFile, mut settings: SolveSettings, progress: &dyn Progress) -> Result<Self, ReposeError> {
        settings.replays = None;
        let start = Instant::now();
        let plan = Plan::new(PlanSettings::of(&job)?, progress)?;
        let plan_s = start.elapsed().as_secs_f64();
        let kept = KeptSolve::default();
        let from = SolveFrom { kept: Some(&kept), ..SolveFrom::default() };
        let solution = solve::solve_plan_from(&plan, &settings, from, progress)?;
        let last = record(1, "start".into(), (false, None), plan_s, &solution, solution.lm.iterations, &plan);
        Ok(Self { job, settings, plan, solution, last, kept })
    }

    /// Changes the pose and re-solves warm. On an error (e.g. targets out of
    /// reach) the session keeps its pose and solution.
    pub fn change(&mut self, change: &Change, progress: &dyn Progress) -> Result<&SolveRecord, ReposeError> {
        let pose = change.apply(&self.plan.settings.pose);
        self.solve_at(pose, change.to_string(), false, progress)
    }

    /// Re-solves the current pose, warm from the current solution or cold.
    pub fn resolve(&mut self, cold: bool, progress: &dyn Progress) -> Result<&SolveRecord, ReposeError> {
        let cause = if cold { "solve cold" } else { "solve" };
        self.solve_at(self.plan.settings.pose, cause.into(), cold, progress)
    }

    fn solve_at(
        &mut self,
        pose: Pose,
        cause: String,
        cold: bool,
        progress: &dyn Progress,
    ) -> Result<&SolveRecord, ReposeError> {
        let start = Instant::now();
        let moved = if pose == self.plan.settings.pose { None } else { Some(self.plan.reposed(pose)?) };
        let plan_s = start.elapsed().as_secs_f64();
        let plan = moved.as_ref().unwrap_or(&self.plan);
        let rest = Some(self.solution.rest.as_slice());
        let kept = Some(&self.kept);
        let from = SolveFrom { rest, warm: (!cold).then_some(&self.solution), kept };
        let mut solution = solve::solve_plan_from(plan, &self.settings, from, progress)?;
        // A warm start can lead into a worse minimum (beside a clamp, after a turn): one that
        // ends outside tolerance is solved again cold, and the better result is kept.
        let mut warm_miss = None;
        if !cold && !solution.verdict.tracking.ok {
            let again = solve::solve_plan_from(plan, &self.settings, SolveFrom { rest, warm: None, kept }, progress)?;
            warm_miss = Some(solution.lm.iterations);
            let spent = solution.time_solve_s + again.time_solve_s;
            if keep_cold(&solution, &again) {
                solution = again;
            }
            solution.time_solve_s = spent;
        }
        let warm = !cold && warm_miss.is_none();
        let cold_iterations = if warm { self.last.cold_iterations } else { solution.lm.iterations };
        let index = self.last.index + 1;
        self.last = record(index, cause, (warm, warm_miss), plan_s, &solution, cold_iterations, plan);
        if let Some(plan) = moved {
            self.plan = plan;
        }
        self.job.part.pose = pose;
        self.solution = solution;
        Ok(&self.last)
    }

    /// The job at the current pose.
    pub fn job(&self) -> &JobFile {
        &self.job
    }

    pub fn pose(&self) -> Pose {
        self.plan.settings.pose
    }

    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The plan, mutably (writing its files records their timings).
    pub fn plan_mut(&mut self) -> &mut Plan {
        &mut self.plan
    }

    pub fn solution(&self) -> &Solution {
        &self.solution
    }

    pub fn last(&self) -> &SolveRecord {
        &self.last
    }
}

/// Every solve of a session in a rerun recording (cargo feature `rerun`).
#[cfg(feature = "rerun")]
pub struct SessionRecording {
    log: crate::report::recording::PoseLog,
    mesh: crate::part::Mesh,
}

#[cfg(feature = "rerun")]
impl SessionRecording {
    /// Points of the toolpath drawn per solve (the frames are thinned to this).
    const PATH_POINTS: usize = 100_000;
    /// Robot configurations drawn per solve, spread over the program.
    const ROBOTS: usize = 5;

    /// Creates the .rrd file at `path` and records the session's first solve.
    pub fn create(path: &std::path::Path, session: &Session) -> Result<Self, ReposeError> {
        let mesh = crate::part::Mesh::load(&session.plan.settings.part).map_err(PlanError::from)?;
        let recording = Self { log: crate::report::recording::PoseLog::create(path)?, mesh };
        recording.log(session)?;
        Ok(recording)
    }

    /// Records the session's last solve.
    pub fn log(&self, session: &Session) -> Result<(), ReposeError> {
        use crate::report::metrics::Derivatives;
        let (plan, solution, last) = (&session.plan, &session.solution, &session.last);
        let f32s = |p: &nalgebra::Point3<f64>| -> [f32; 3] { p.coords.map(|v| v as f32).into() };
        let placement = plan.settings.pose.isometry();
        let frames = plan.frames();
        let stride = frames.div_ceil(Self::PATH_POINTS).max(1);
        let jerk = Derivatives::of(&solution.q, solution.dofs, plan.settings.dt).qddd;
        let n = solution.dofs;
        let robots = (0..Self::ROBOTS)
            .map(|k| k * (frames - 1) / (Self::ROBOTS - 1).max(1))
            .map(|f| super::outputs::link_points(&plan.chain, &solution.q[f * n..(f + 1) * n]))
            .collect();
        let (image, all) = (&last.metrics.image, &last.metrics.all);
        let scene = crate::report::recording::PoseScene {
            step: last.index as i64,
            vertices: self.mesh.vertices.iter().map(|v| f32s(&(placement * v))).collect(),
            triangles: &self.mesh.triangles,
            path: plan.toolpath.position.iter().step_by(stride).map(f32s).collect(),
            path_jerk: jerk.iter().step_by(stride).copied().collect(),
            robots,
            scalars: vec![
                ("iterations", last.iterations as f64),
                ("solve_s", last.solve_s),
                ("pos_max_mm", image.pos_err_mm.max),
                ("axis_max_deg", image.axis_err_deg.max),
                ("peak_jerk", all.qddd_max),
                ("limit_margin_rad", all.limit_margin_rad),
            ],
        };
        Ok(self.log.log(&scene)?)
    }

    pub fn finish(self) -> Result<(), ReposeError> {
        Ok(self.log.finish()?)
    }
}

/// One solve's record; `start` is (a warm start kept, the iterations of a warm start that missed).
fn record(
    index: usize,
    cause: String,
    (warm, warm_miss): (bool, Option<usize>),
    plan_s: f64,
    solution: &Solution,
    cold_iterations: usize,
    plan: &Plan,
) -> SolveRecord {
    SolveRecord {
        index,
        cause,
        warm,
        plan_s,
        solve_s: solution.time_solve_s,
        init_s: solution.time_init_s,
        device: solution.gpu.as_ref().map(|g| (g.cold_s, g.reused)),
        iterations: solution.lm.iterations,
        cold_iterations,
        warm_miss,
        final_cost: solution.final_cost,
        metrics: solution.metrics.clone(),
        joints: plan.chain.joint_names().into_iter().map(String::from).collect(),
    }
}

/// Whether the cold solve's result beats the warm one's: inside tolerance
/// first, then the lower cost.
fn keep_cold(warm: &Solution, cold: &Solution) -> bool {
    prefer_second((warm.verdict.tracking.ok, warm.final_cost), (cold.verdict.tracking.ok, cold.final_cost))
}

/// (inside tolerance, cost) pairs: is the second the better result.
fn prefer_second(first: (bool, f64), second: (bool, f64)) -> bool {
    match (first.0, second.0) {
        (false, true) => true,
        (true, false) => false,
        _ => second.1 < first.1,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_result_inside_tolerance_wins_then_the_lower_cost() {
        assert!(prefer_second((false, 10.0), (true, 40.0)));
        assert!(!prefer_second((true, 40.0), (false, 10.0)));
        assert!(prefer_second((false, 40.0), (false, 30.0)));
        assert!(!prefer_second((true, 29.0), (true, 30.0)));
    }

    #[test]
    fn changes_move_and_turn_the_pose() {
        let pose = crate::config::SAMPLE_POSE;
        let moved = Change::Move([5.0, -2.0, 1.0]).apply(&pose);
        assert!((moved.x - 0.505).abs() < 1e-15 && (moved.y + 0.002).abs() < 1e-15 && (moved.z - 0.251).abs() < 1e-15);
        // Rz is the outermost rotation of roll-pitch-yaw: a turn about base z adds to the yaw.
        let turned = Change::Rotate(Axis::Z, 2.0).apply(&pose);
        assert!((turned.yaw - pose.yaw - 2f64.to_radians()).abs() < 1e-12);
        assert!((turned.roll - pose.roll).abs() < 1e-12 && turned.pitch.abs() < 1e-12);
        assert_eq!((turned.x, turned.y, turned.z), (pose.x, pose.y, pose.z));
        // About x through the part origin: the rotation changes, the origin stays.
        let tilted = Change::Rotate(Axis::X, 10.0).apply(&pose);
        let expected =
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 10f64.to_radians()) * pose.isometry().rotation;
        assert!(tilted.isometry().rotation.angle_to(&expected) < 1e-12);
    }
}
