//! The retiming step of `run`: a solved joint path -> a time scaling within
//! the arm's rate limits and the sampled program, with the per-frame
//! baseline beside it when the job asks for the comparison.

use std::time::Instant;

use rayon::prelude::*;

use super::plan::{Plan, PlanError};
use super::solve::{self, JobError, Solution, SolveSettings};
use crate::config::{JobFile, JobFileError};
use crate::error::{ErrorKind, Kinded};
use crate::progress::Progress;
use crate::report::OutputError;
use crate::retime::{
    self, ArcLength, JointRateLimits, LimitSettings, LimitsError, Program, RetimeError, RetimeInput, RetimeReport,
    TimeScaling,
};
use crate::robot::Chain;
use crate::solve::Backend;

#[derive(Debug, Clone)]
pub struct RunSettings {
    pub solve: SolveSettings,
    /// Feed inside the image, mm/s; `None`: the nominal pace (pixel pitch x frame rate).
    pub feed_mm_s: Option<f64>,
    pub dynamic_power: bool,
    /// Also solve the per-frame baseline, for the comparison pictures.
    pub compare: bool,
    /// Also write program_1khz.csv.
    pub csv_1khz: bool,
    /// Also write joints.csv and targets.csv.
    pub csv_tables: bool,
    /// Program sample rate, Hz.
    pub rate: f64,
    /// Write a rerun recording here (builds with the `rerun` feature).
    pub rerun: Option<std::path::PathBuf>,
    /// Derating of the URDF's rate limits for the retiming.
    pub limits: LimitSettings,
}

impl RunSettings {
    /// How `job` solves and retimes, checked.
    pub fn of(job: &JobFile) -> Result<Self, JobFileError> {
        Ok(Self {
            solve: SolveSettings::of(job)?,
            feed_mm_s: job.process.feed_mm_s,
            dynamic_power: job.process.dynamic_power,
            compare: job.output.compare,
            csv_1khz: job.output.csv_1khz,
            csv_tables: job.output.csv_tables,
            rate: job.path.rate,
            rerun: job.output.rerun.clone(),
            limits: job.limits.clone(),
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Job(#[from] JobError),
    #[error("retiming: {0}")]
    Retime(#[from] RetimeError),
    #[error("process.feed_mm_s = {0}: the feed must be a positive number of mm/s")]
    Feed(f64),
    #[error(
        "the retimed program needs a positive, finite velocity, acceleration and jerk limit for every joint; the robot has none for {}: give them with {} (rad/s, rad/s^2, rad/s^3; one value per joint, or one for all)",
        .missing.join(", "),
        .keys.join(" and ")
    )]
    Limits { missing: Vec<String>, keys: Vec<String> },
    #[error(transparent)]
    LimitCount(#[from] LimitsError),
    #[error("rerun recordings need a build with rerun support: `cargo build --release --features rerun`")]
    NoRerun,
    #[cfg(feature = "rerun")]
    #[error(transparent)]
    Recording(#[from] crate::report::recording::RecordingError),
    #[error("writing the rerun recording {path}: {error}")]
    RecordingFile { path: std::path::PathBuf, error: std::io::Error },
    #[error(transparent)]
    Output(#[from] OutputError),
    #[error(transparent)]
    Plan(#[from] PlanError),
}

impl Kinded for RunError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Job(e) => e.kind(),
            Self::Plan(e) => e.kind(),
            Self::Retime(_) => ErrorKind::Infeasible,
            Self::Feed(_) | Self::NoRerun => ErrorKind::Usage,
            Self::Limits { .. } | Self::LimitCount(_) => ErrorKind::Input,
            Self::RecordingFile { .. } | Self::Output(_) => ErrorKind::Output,
            #[cfg(feature = "rerun")]
            Self::Recording(_) => ErrorKind::Failure,
        }
    }
}

/// Everything a run produced.
pub struct RunOutput {
    pub solution: Solution,
    pub baseline: Option<Solution>,
    /// The time scaling of the path resampled by distance along the surface (`arc`).
    pub scaling: TimeScaling,
    pub arc: ArcLength,
    /// Its samples' `s` are frame parameters (mapped back from distance).
    pub program: Program,
    pub retime: RetimeReport,
    /// Nominal feed (one pixel per frame period), mm/s.
    pub nominal_feed_mm_s: f64,
    pub time_retime_s: f64,
}

/// Image pixel pitch along the rows, mm.
fn pitch_mm(plan: &Plan) -> f64 {
    1e3 * plan.placement.pitch()[0]
}

/// Solves and retimes a plan (the retiming while the solution's verdict is checked).
pub fn run(plan: &Plan, settings: &RunSettings, progress: &dyn Progress) -> Result<RunOutput, RunError> {
    let checked = check(plan, settings)?;
    let mut retimed = None;
    let solution = solve::solve_plan_beside(
        plan,
        &settings.solve,
        &mut |q| retimed = Some(retime_path(plan, settings, q, &checked, progress)),
        progress,
    )?;
    let retimed = retimed.expect("a solve hands its joints to the retiming")?;
    complete(plan, settings, solution, retimed, progress)
}

/// What the retiming takes from the settings, checked before any solve.
struct Checked {
    feed_mm_s: f64,
    limits: JointRateLimits,
}

/// Refuses settings that would fail only after the solve.
fn check(plan: &Plan, settings: &RunSettings) -> Result<Checked, RunError> {
    let nominal = pitch_mm(plan) / plan.settings.dt;
    let feed_mm_s = settings.feed_mm_s.unwrap_or(nominal);
    if !(feed_mm_s.is_finite() && feed_mm_s > 0.0) {
        return Err(RunError::Feed(feed_mm_s));
    }
    if settings.rerun.is_some() && !cfg!(feature = "rerun") {
        return Err(RunError::NoRerun);
    }
    let limits = rate_limits(&plan.chain, &settings.limits)?;
    Ok(Checked { feed_mm_s, limits })
}

/// The rest of a run for a solution of `plan` (e.g. a warm re-solve): the
/// per-frame baseline when `settings.compare` asks for it, and the retiming.
pub fn finish(
    plan: &Plan,
    settings: &RunSettings,
    solution: Solution,
    progress: &dyn Progress,
) -> Result<RunOutput, RunError> {
    let checked = check(plan, settings)?;
    let retimed = retime_path(plan, settings, &solution.q, &checked, progress)?;
    complete(plan, settings, solution, retimed, progress)
}

/// A solved path's retiming.
struct Retimed {
    scaling: TimeScaling,
    arc: ArcLength,
    program: Program,
    retime: RetimeReport,
    speed: Option<super::surface_speed::SurfaceSpeed>,
    seconds: f64,
}

/// The solution with its retimed program's verdict, and the baseline when asked for.
fn complete(
    plan: &Plan,
    settings: &RunSettings,
    mut solution: Solution,
    retimed: Retimed,
    progress: &dyn Progress,
) -> Result<RunOutput, RunError> {
    let nominal = pitch_mm(plan) / plan.settings.dt;
    let baseline = if settings.compare {
        let s = SolveSettings { backend: Backend::Perframe, ..settings.solve.clone() };
        Some(solve::solve_plan(plan, &s, progress)?)
    } else {
        None
    };
    let Retimed { scaling, arc, program, retime, speed, seconds } = retimed;
    solution.verdict.program = Some(super::verdict::Program::of(&retime, nominal, &plan.chain, speed));
    Ok(RunOutput {
        solution,
        baseline,
        scaling,
        arc,
        program,
        retime,
        nominal_feed_mm_s: nominal,
        time_retime_s: seconds,
    })
}

/// Times the joint path `q` of `plan` within the arm's limits and samples it.
fn retime_path(
    plan: &Plan,
    settings: &RunSettings,
    q: &[f64],
    Checked { feed_mm_s, limits }: &Checked,
    progress: &dyn Progress,
) -> Result<Retimed, RunError> {
    let nominal = pitch_mm(plan) / plan.settings.dt;
    let dofs = plan.chain.dofs();
    progress.start("retiming", 0);
    let start = Instant::now();
    // The feed is a speed over the surface: the path is timed by distance along it, one
    // pixel pitch per step, so that a constant pace is a constant speed on a curved part.
    let pitch = nominal * plan.settings.dt * 1e-3;
    let position = &plan.toolpath.position;
    let spacing: Vec<f64> = position.windows(2).map(|w| (w[1] - w[0]).norm() / pitch).collect();
    let arc = ArcLength::new(&spacing);
    let image = plan.toolpath.map.image_mask();
    let nearest = arc.nearest_frames();
    let in_image: Vec<bool> = nearest.par_iter().map(|&f| image[f]).collect();
    let power: Vec<f64> = nearest.par_iter().map(|&f| plan.toolpath.power[f]).collect();
    let q = arc.resample(q, dofs);
    let input = RetimeInput {
        q: &q,
        dofs,
        dt: plan.settings.dt,
        in_image: &in_image,
        power: &power,
        limits,
        feed: feed_mm_s / nominal,
        dynamic_power: settings.dynamic_power,
    };
    let (scaling, mut program, retime) = retime::retime(&input, settings.rate)?;
    arc.frames_at(&mut program.s);
    let speed = super::surface_speed::surface_speed(plan, &program)?;
    progress.finish();
    Ok(Retimed { scaling, arc, program, retime, speed, seconds: start.elapsed().as_secs_f64() })
}

/// The limits a program of `chain` may use under `settings`, each joint's
/// velocity, acceleration and jerk positive and finite, or the error naming
/// every joint without one and the keys that give them.
pub fn rate_limits(chain: &Chain, settings: &LimitSettings) -> Result<JointRateLimits, RunError> {
    let limits = settings.apply(chain_limits(chain))?;
    let names = chain.joint_names();
    let mut keys = Vec::new();
    let mut missing = Vec::new();
    for (what, values) in
        [("velocity", &limits.velocity), ("acceleration", &limits.acceleration), ("jerk", &limits.jerk)]
    {
        let before = missing.len();
        missing.extend(
            values
                .iter()
                .zip(&names)
                .filter(|(v, _)| !(v.is_finite() && **v > 0.0))
                .map(|(v, j)| format!("{j} {what} ({v})")),
        );
        if missing.len() > before {
            keys.push(format!("--set limits.{what}=[...]"));
        }
    }
    if missing.is_empty() { Ok(limits) } else { Err(RunError::Limits { missing, keys }) }
}

/// The rate limits of the job's robot, checked before anything is planned.
pub fn check_rate_limits(job: &JobFile) -> Result<(), RunError> {
    let chain = crate::robot::load_chain(&job.robot.urdf, job.robot.base.as_deref(), &job.tool.link)
        .map_err(PlanError::from)?;
    rate_limits(&chain, &job.limits).map(|_| ())
}

/// The plan's robot's velocity, acceleration and jerk limits.
pub fn limits(plan: &Plan) -> JointRateLimits {
    chain_limits(&plan.chain)
}

fn chain_limits(chain: &Chain) -> JointRateLimits {
    let j = &chain.joints;
    JointRateLimits {
        velocity: j.iter().map(|j| j.limits.velocity).collect(),
        acceleration: j.iter().map(|j| j.limits.acceleration).collect(),
        jerk: j.iter().map(|j| j.limits.jerk).collect(),
    }
}
