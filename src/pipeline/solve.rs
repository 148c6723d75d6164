//! The solve step of every job: a plan's targets -> the problem -> one call
//! of [`solve::solve`] on the device the job runs on -> a [`Solution`] with
//! its metrics.

use nalgebra::SVector;
use rayon::prelude::*;

use super::clearance::ClearanceVerdict;
use super::device::{self, DeviceError};
use super::plan::Plan;
use super::verdict::{JointLimits, Tolerance, Tracking, Verdict};
use crate::config::{JobFile, JobFileError};
use crate::error::{ErrorKind, Kinded};
use crate::memory::shortfall;
use crate::problem::{PathTargets, Problem, Targets, Weights};
use crate::progress::Progress;
use crate::report::metrics::{TrajectoryMetrics, trajectory_metrics};
use crate::robot::{Chain, RobotError};
use crate::solve::gpu::{GpuBackend, GpuSettings, KeptSolve};
use crate::solve::{
    self, Backend, DenseOracle, DeviceChoice, Direct, GpuRun, LinearSolver, LmReport, LmSettings, Pcg, PcgSettings,
    Precision, Replays, SolveError, Solver, SolverError, Spike, Start,
};
use crate::toolpath::{FrameMap, Toolpath};

/// How a job solves.
#[derive(Debug, Clone)]
pub struct SolveSettings {
    pub backend: Backend,
    pub device: DeviceChoice,
    pub lm: LmSettings,
    pub weights: Weights,
    pub spike_partitions: Option<usize>,
    pub pcg: PcgSettings,
    /// GPU: blocks per spike segment at the first level of the recursion.
    pub segment_length: usize,
    /// GPU: blocks per spike segment at the deeper (latency-bound) levels.
    pub deep_segment_length: usize,
    /// GPU: warm replays to time after the first solve (benchmarks).
    pub replays: Option<Replays>,
    /// GPU: band and factors in f32 (a measurement option).
    pub single: bool,
    /// What the verdict allows.
    pub tolerance: Tolerance,
    /// The feed the program will run at, mm/s (`None`: the nominal pace).
    pub feed_mm_s: Option<f64>,
}

impl Default for SolveSettings {
    fn default() -> Self {
        Self {
            backend: Backend::Direct,
            device: DeviceChoice::Cpu,
            lm: LmSettings::default(),
            weights: Weights::default(),
            spike_partitions: None,
            pcg: PcgSettings::default(),
            segment_length: crate::config::DEFAULT_SEGMENT_LENGTH,
            deep_segment_length: crate::config::DEFAULT_DEEP_SEGMENT_LENGTH,
            replays: None,
            single: false,
            tolerance: Tolerance::default(),
            feed_mm_s: None,
        }
    }
}

impl SolveSettings {
    /// How `job` solves, checked. A job without a backend gets spike where
    /// it will solve on a GPU and direct on the CPU (which opens the GPU to
    /// find out).
    pub fn of(job: &JobFile) -> Result<Self, JobFileError> {
        job.validate()?;
        let s = &job.solver;
        Ok(Self {
            backend: s.backend.unwrap_or_else(|| device::default_backend(s.device)),
            device: s.device,
            lm: LmSettings {
                iterations: s.iterations,
                tolerance: (s.tolerance > 0.0).then_some(s.tolerance),
                backtrack: s.backtrack,
                initial_damping: s.damping,
            },
            weights: job.weights.clone(),
            segment_length: s.segment_length,
            deep_segment_length: s.deep_segment_length,
            spike_partitions: s.partitions,
            pcg: PcgSettings { tolerance: s.cg_tolerance, max_iterations: s.cg_steps },
            single: s.precision == Precision::F32,
            replays: None,
            tolerance: Tolerance::of(&job.tolerance),
            feed_mm_s: job.process.feed_mm_s,
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("robots with {0} moving joints are not supported (1 to 8 are)")]
    Dofs(usize),
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    Solver(#[from] SolverError),
    #[error(
        "the dense oracle backend is for small problems; {frames} frames x {dofs} joints is too large (at most 4000 unknowns)"
    )]
    DenseTooLarge { frames: usize, dofs: usize },
    #[error("the per-frame baseline is not a linear backend of the whole-trajectory LM")]
    NotLm,
    #[error(transparent)]
    Device(#[from] DeviceError),
    #[error("weights.dof_scale has {got} values; the robot has {dofs} joints (give one per joint, or none)")]
    DofScale { got: usize, dofs: usize },
    #[error("a rest pose of {got} joint values does not fit a robot of {dofs} joints")]
    Rest { got: usize, dofs: usize },
    #[error(
        "solving {frames} frames x {dofs} joints needs about {need_mib} MiB, but only {available_mib} MiB of memory is available; use a smaller raster (image.raster)"
    )]
    TooLarge { frames: usize, dofs: usize, need_mib: u64, available_mib: u64 },
}

impl Kinded for JobError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Dofs(_) | Self::Robot(_) => ErrorKind::Input,
            Self::Solver(SolverError::Solve(SolveError::Setting { .. })) => ErrorKind::Usage,
            Self::Solver(SolverError::Solve(_)) | Self::TooLarge { .. } => ErrorKind::Infeasible,
            Self::Solver(SolverError::Gpu(e)) => device::gpu_kind(e),
            Self::Device(e) => e.kind(),
            Self::DenseTooLarge { .. } | Self::NotLm | Self::DofScale { .. } => ErrorKind::Usage,
            Self::Solver(_) | Self::Rest { .. } => ErrorKind::Failure,
        }
    }
}

impl From<SolveError> for JobError {
    fn from(e: SolveError) -> Self {
        Self::Solver(e.into())
    }
}

/// A solved trajectory.
#[derive(Debug, Clone)]
pub struct Solution {
    pub q: Vec<f64>,
    /// Where the initialization put the frames (frames x joints) before any
    /// warm-start correction: what a warm re-solve from this one subtracts.
    /// Empty for the per-frame baseline.
    pub init: Vec<f64>,
    /// The rest pose of the problem it solves.
    pub rest: Vec<f64>,
    pub dofs: usize,
    pub frames: usize,
    pub backend: Backend,
    /// LM record; empty for the per-frame baseline.
    pub lm: LmReport,
    pub time_init_s: f64,
    /// The solve, initialization included.
    pub time_solve_s: f64,
    /// Seconds the solver and the problem took to set up (before the solve).
    pub time_problem_s: f64,
    /// Seconds the verdict's checks took (tracking, joint limits, clearance).
    pub time_verdict_s: f64,
    pub metrics: TrajectoryMetrics,
    pub verdict: Verdict,
    pub final_cost: f64,
    /// Present when the solve ran on a GPU.
    pub gpu: Option<GpuRun>,
}

impl Solution {
    /// "cpu" or the GPU's name.
    pub fn device_name(&self) -> &str {
        self.gpu.as_ref().map_or("cpu", |g| g.device_name.as_str())
    }
}

/// How a solve of a plan starts. The default: the plan's own rest pose and
/// the initialization.
#[derive(Clone, Copy, Default)]
pub struct SolveFrom<'a> {
    /// The rest pose, one value per joint (e.g. an earlier solve's
    /// [`Solution::rest`]); `None`: the per-frame IK at the raster centre.
    pub rest: Option<&'a [f64]>,
    /// Start from this earlier solution of the same raster and rest pose
    /// (see [`Start::Warm`]).
    pub warm: Option<&'a Solution>,
    /// On the GPU: reuse the device solve kept here where it fits, and keep
    /// this one (re-solves of one job).
    pub kept: Option<&'a KeptSolve>,
}

/// Solves a plan's program.
pub fn solve_plan(plan: &Plan, settings: &SolveSettings, progress: &dyn Progress) -> Result<Solution, JobError> {
    solve_plan_from(plan, settings, SolveFrom::default(), progress)
}

/// Calls `f::<N>(args)` with the chain's joint count as the const `N`
/// (1 to 8); more joints are `JobError::Dofs`.
#[macro_export]
macro_rules! with_dofs {
    ($dofs:expr, $f:ident $args:tt) => {
        $crate::with_dofs!(@ $dofs, $f $args, 1, 2, 3, 4, 5, 6, 7, 8)
    };
    (@ $dofs:expr, $f:ident $args:tt, $($n:literal),*) => {
        match $dofs {
            $($n => $f::<$n> $args,)*
            n => Err($crate::pipeline::JobError::Dofs(n).into()),
        }
    };
}

/// Solves a plan's program with a given rest pose or start.
pub fn solve_plan_from(
    plan: &Plan,
    settings: &SolveSettings,
    from: SolveFrom,
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    crate::with_dofs!(plan.chain.dofs(), solve_fixed(plan, settings, from, None, progress))
}

/// [`solve_plan`], handing the solved joints to `beside` (e.g. the
/// retiming) while the verdict's checks run on them.
pub fn solve_plan_beside(
    plan: &Plan,
    settings: &SolveSettings,
    beside: &mut (dyn FnMut(&[f64]) + Send),
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    crate::with_dofs!(plan.chain.dofs(), solve_fixed(plan, settings, SolveFrom::default(), Some(beside), progress))
}

fn solve_fixed<const N: usize>(
    plan: &Plan,
    settings: &SolveSettings,
    from: SolveFrom,
    beside: Option<&mut (dyn FnMut(&[f64]) + Send)>,
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    if let Some(rest) = from.rest.filter(|r| r.len() != N) {
        return Err(JobError::Rest { got: rest.len(), dofs: N });
    }
    let setting_up = std::time::Instant::now();
    let mut solver = solver::<N>(settings, plan.frames())?;
    if let Solver::Gpu { kept, .. } = &mut solver {
        *kept = from.kept;
    }
    let (problem, rest) = problem_with_rest::<N>(plan, None, &paced(&settings.weights, plan, settings), from.rest)?;
    let time_problem_s = setting_up.elapsed().as_secs_f64();
    let map = plan.toolpath.map;
    let start = match from.warm {
        Some(warm) => Start::Warm { map, q: &warm.q, init: &warm.init },
        None => Start::Initialize(map),
    };
    let out = solve::solve(&problem, start, &mut solver, &settings.lm, progress)?;
    let checks = || {
        let start = std::time::Instant::now();
        // The clearance check is parallel; the others are partly serial and run beside it.
        let (clearance, (Evaluation { metrics, tracking }, limits)) = rayon::join(
            || {
                problem.clearance.as_ref().map(|c| match &out.approaches {
                    Some(measured) => ClearanceVerdict::from_approaches(c, measured, &map),
                    None => ClearanceVerdict::of(&problem.kin, c, &out.q, &map),
                })
            },
            || {
                rayon::join(
                    || evaluate_trajectory(&problem, &plan.chain, &out.q, 0, &map, settings.tolerance),
                    || JointLimits::of(&out.q, &plan.chain, &map),
                )
            },
        );
        let verdict = Verdict::new(tracking, limits, clearance);
        (metrics, verdict, start.elapsed().as_secs_f64())
    };
    let (metrics, verdict, time_verdict_s) = match beside {
        Some(beside) => rayon::join(checks, || beside(&out.q)).0,
        None => checks(),
    };
    Ok(Solution {
        final_cost: out.final_cost[0],
        q: out.q,
        init: out.init,
        rest: rest.as_slice().to_vec(),
        dofs: N,
        frames: problem.frames(),
        backend: settings.backend,
        lm: out.lm,
        time_init_s: out.time_init_s,
        time_solve_s: out.time_s,
        time_problem_s,
        time_verdict_s,
        metrics,
        verdict,
        gpu: out.gpu,
    })
}

/// The solver for these settings, on the device the job runs on, for
/// trajectories of `frames` frames (all of a batch); on the CPU, refused
/// before any work when they would not fit in memory.
pub fn solver<'g, const N: usize>(settings: &SolveSettings, frames: usize) -> Result<Solver<'g>, JobError> {
    let scales = settings.weights.dof_scale.len();
    if scales != 0 && scales != N {
        return Err(JobError::DofScale { got: scales, dofs: N });
    }
    if device::on_gpu(settings.backend, settings.device)? {
        let gpu = device::gpu().map_err(DeviceError::from)?;
        return Ok(match settings.backend {
            Backend::Perframe => Solver::PerFrame(Some(gpu)),
            _ => Solver::Gpu { gpu, settings: gpu_settings(settings), replays: settings.replays, kept: None },
        });
    }
    check_memory::<N>(frames, settings.weights.frames_per_block())?;
    Ok(match settings.backend {
        Backend::Perframe => Solver::PerFrame(None),
        Backend::Direct => Solver::Cpu(Box::new(Direct::default())),
        Backend::Spike => Solver::Cpu(Box::new(Spike::new(settings.spike_partitions))),
        Backend::Pcg => Solver::Cpu(Box::new(Pcg::new(settings.pcg))),
        Backend::Dense if frames * N > 4000 => return Err(JobError::DenseTooLarge { frames, dofs: N }),
        Backend::Dense => Solver::Cpu(Box::new(DenseOracle) as Box<dyn LinearSolver>),
    })
}

/// Settings of the device solve for these job settings.
pub fn gpu_settings(settings: &SolveSettings) -> GpuSettings {
    GpuSettings {
        backend: match settings.backend {
            Backend::Spike => GpuBackend::Spike,
            Backend::Pcg => GpuBackend::Pcg,
            _ => GpuBackend::Direct,
        },
        lm: settings.lm,
        pcg: settings.pcg,
        segment_length: settings.segment_length,
        deep_segment_length: settings.deep_segment_length,
        single: settings.single,
    }
}

/// The targets of toolpaths of one raster (a batch when there are several).
pub fn targets(paths: &[&Toolpath], weights: &Weights) -> Targets {
    let tight: Vec<_> = paths.iter().map(|p| move |f| p.map.in_image(f)).collect();
    let paths: Vec<PathTargets> = paths
        .iter()
        .zip(&tight)
        .map(|(p, tight)| PathTargets { position: &p.position, axis: &p.axis, tight })
        .collect();
    Targets::new(&paths, weights)
}

/// The problem for a plan, with the rest pose set to the per-frame IK
/// solution at the raster centre (reached from the middle of the joint ranges).
pub fn build_problem<const N: usize>(
    plan: &Plan,
    weights: &Weights,
) -> Result<(Problem<N>, SVector<f64, N>), JobError> {
    problem_with_rest(plan, None, weights, None)
}

/// The problem for `plan`'s toolpath, or for a `batch` of toolpaths of its
/// raster, with this rest pose, or else the per-frame IK solution at the
/// raster centre of `plan`'s own targets (a batch shares it).
pub fn problem_with_rest<const N: usize>(
    plan: &Plan,
    batch: Option<&[&Toolpath]>,
    weights: &Weights,
    rest: Option<&[f64]>,
) -> Result<(Problem<N>, SVector<f64, N>), JobError> {
    let mid = SVector::<f64, N>::from_iterator(plan.chain.mid_configuration());
    let own = targets(&[&plan.toolpath], weights);
    let mut problem = Problem::<N>::new(&plan.chain, own, weights, mid, plan.settings.dt)?;
    problem.rest = match rest {
        Some(rest) => SVector::from_column_slice(rest),
        None => {
            let map = plan.toolpath.map;
            let mut rest = mid;
            solve::solve_frame(&problem, map.frame(map.height / 2, map.width / 2), &mut rest, 500, true);
            rest
        }
    };
    if let Some(paths) = batch {
        problem = problem.with_targets(targets(paths, weights));
    }
    problem.clearance = plan.cell.as_ref().map(|c| match batch {
        None => c.objective(weights.collision),
        Some(_) => c.objective_without_part(weights.collision),
    });
    let rest = problem.rest;
    Ok((problem, rest))
}

/// `weights` for a program that runs at the job's feed: frames come one per
/// period at the nominal pace, but a slower feed stretches time, so the
/// joint speeds the velocity-limit term sees at the nominal pace are allowed
/// to be higher by nominal / feed (a faster feed is left to the retiming).
pub fn paced(weights: &Weights, plan: &Plan, settings: &SolveSettings) -> Weights {
    let nominal_mm_s = 1e3 * plan.placement.pitch()[0] / plan.settings.dt;
    let stretch = settings.feed_mm_s.map_or(1.0, |feed| (nominal_mm_s / feed).max(1.0));
    Weights { velocity_limit_fraction: weights.velocity_limit_fraction * stretch, ..weights.clone() }
}

/// Refuses problems of `frames` frames (all trajectories) whose band and
/// work vectors would not fit in memory.
fn check_memory<const N: usize>(frames: usize, frames_per_block: usize) -> Result<(), JobError> {
    let k = frames_per_block;
    // Band: two m x m blocks per k frames; q, trial, g, rhs, delta, diag(H): 6 n-vectors.
    let per_frame = (2 * k * N * N + 6 * N) * 8 + 128;
    match shortfall((frames * per_frame) as u64) {
        Some((need_mib, available_mib)) => Err(JobError::TooLarge { frames, dofs: N, need_mib, available_mib }),
        None => Ok(()),
    }
}

/// A trajectory's metrics and how it tracks its image.
pub struct Evaluation {
    pub metrics: TrajectoryMetrics,
    pub tracking: Tracking,
}

/// The metrics and tracking of trajectory `b` of a batch (`q` holds every trajectory).
pub fn evaluate_trajectory<const N: usize>(
    problem: &Problem<N>,
    chain: &Chain,
    q: &[f64],
    b: usize,
    map: &FrameMap,
    tolerance: Tolerance,
) -> Evaluation {
    let t = problem.frames();
    let q = &q[b * t * N..(b + 1) * t * N];
    let (mut pos, mut axis) = (vec![0.0; t], vec![0.0; t]);
    pos.par_iter_mut().zip(axis.par_iter_mut()).enumerate().for_each(|(f, (pos, axis))| {
        let (p, z) = problem.kin.tool_point_axis(&SVector::from_column_slice(&q[f * N..(f + 1) * N]));
        *pos = (p - problem.targets.position[b * t + f]).norm();
        *axis = z.angle(&problem.targets.axis[b * t + f]);
    });
    Evaluation {
        metrics: trajectory_metrics(q, chain, problem.dt, &pos, &axis, &map.image_mask()),
        tracking: Tracking::of(&pos, &axis, map, tolerance),
    }
}

/// `batch` windows of `horizon` frames spread evenly over trajectory 0 of
/// `problem`, with their slices of `q`: the batch and horizon sweeps.
pub fn windows<const N: usize>(
    problem: &Problem<N>,
    q: &[f64],
    horizon: usize,
    batch: usize,
) -> Option<(Problem<N>, Vec<f64>)> {
    let frames = problem.frames();
    if horizon == 0 || batch == 0 || horizon > frames {
        return None;
    }
    let span = frames - horizon;
    let starts: Vec<usize> = (0..batch).map(|b| if batch == 1 { 0 } else { b * span / (batch - 1) }).collect();
    let q0 = starts.iter().flat_map(|&s| q[s * N..(s + horizon) * N].iter().copied()).collect();
    Some((problem.with_targets(problem.targets.windows(&starts, horizon)), q0))
}
