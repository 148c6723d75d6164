//! `engrave solve`: a plan's targets -> joint trajectory by whole-trajectory
//! LM (or the per-frame baseline), with metrics.

use std::time::Instant;

use nalgebra::SVector;

use crate::plan::Plan;
use crate::problem::{Problem, Targets, Weights};
use crate::progress::Progress;
use crate::report::metrics::{TrajectoryMetrics, trajectory_metrics};
use crate::robot::{Chain, RobotError};
use crate::solve::{
    self, DenseOracle, Direct, LinearSolver, LmReport, LmSettings, Pcg, PcgSettings, RasterLayout, SolveError, Spike,
};
use crate::toolpath::FrameKind;

/// Which solver runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    Direct,
    Spike,
    Pcg,
    /// Sequential warm-started per-frame LM, no temporal terms.
    Perframe,
    /// Dense Cholesky of the whole system (tests and tiny problems).
    Dense,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Ok(match s {
            "direct" => Backend::Direct,
            "spike" => Backend::Spike,
            "pcg" => Backend::Pcg,
            "perframe" => Backend::Perframe,
            "dense" => Backend::Dense,
            _ => {
                return Err(format!("unknown backend '{s}' (direct, spike, pcg, perframe, dense)"));
            }
        })
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let name = match self {
            Backend::Direct => "direct",
            Backend::Spike => "spike",
            Backend::Pcg => "pcg",
            Backend::Perframe => "perframe",
            Backend::Dense => "dense",
        };
        f.write_str(name)
    }
}

#[derive(Debug, Clone)]
pub struct SolveSettings {
    pub backend: Backend,
    pub lm: LmSettings,
    pub weights: Weights,
    pub spike_partitions: Option<usize>,
    pub pcg: PcgSettings,
}

impl Default for SolveSettings {
    fn default() -> Self {
        Self {
            backend: Backend::Direct,
            lm: LmSettings::default(),
            weights: Weights::default(),
            spike_partitions: None,
            pcg: PcgSettings::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error("robots with {0} moving joints are not supported (1 to 8 are)")]
    Dofs(usize),
    #[error(transparent)]
    Robot(#[from] RobotError),
    #[error(transparent)]
    Solve(#[from] SolveError),
    #[error(
        "the dense oracle backend is for small problems; {frames} frames x {dofs} joints is too large (at most 4000 unknowns)"
    )]
    DenseTooLarge { frames: usize, dofs: usize },
    #[error(
        "solving {frames} frames x {dofs} joints needs about {need_mib} MiB, but only {available_mib} MiB of memory is available; use a smaller --raster"
    )]
    TooLarge { frames: usize, dofs: usize, need_mib: u64, available_mib: u64 },
}

/// A solved trajectory.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Solution {
    #[serde(skip)]
    pub q: Vec<f64>,
    pub dofs: usize,
    pub frames: usize,
    pub backend: Backend,
    /// LM record; empty for the per-frame baseline.
    pub lm: LmReport,
    pub time_init_s: f64,
    pub time_solve_s: f64,
    pub metrics: TrajectoryMetrics,
    pub final_cost: f64,
}

/// Solves a plan's program.
pub fn solve_plan(plan: &Plan, settings: &SolveSettings, progress: &dyn Progress) -> Result<Solution, JobError> {
    macro_rules! dispatch {
        ($($n:literal),*) => {
            match plan.chain.dofs() {
                $($n => solve_fixed::<$n>(plan, settings, progress),)*
                n => Err(JobError::Dofs(n)),
            }
        };
    }
    dispatch!(1, 2, 3, 4, 5, 6, 7, 8)
}

/// The problem for a plan, with the rest pose set to the per-frame IK
/// solution at the raster centre (reached from the middle of the joint ranges).
pub fn build_problem<const N: usize>(
    plan: &Plan,
    weights: &Weights,
) -> Result<(Problem<N>, SVector<f64, N>), JobError> {
    let targets = Targets::from_toolpaths(&[&plan.toolpath], weights);
    let mid = SVector::<f64, N>::from_iterator(plan.chain.mid_configuration());
    let mut problem = Problem::<N>::new(&plan.chain, targets, weights, mid, plan.settings.dt)?;
    let layout = layout(plan);
    let centre = layout.frame(layout.height / 2, layout.width / 2);
    let mut rest = mid;
    solve::solve_frame(&problem, centre, &mut rest, 500, true);
    problem.rest = rest;
    Ok((problem, rest))
}

pub fn layout(plan: &Plan) -> RasterLayout {
    RasterLayout {
        width: plan.raster.width as usize,
        height: plan.raster.height as usize,
        overscan: plan.settings.overscan as usize,
    }
}

fn solve_fixed<const N: usize>(
    plan: &Plan,
    settings: &SolveSettings,
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    check_memory::<N>(plan, &settings.weights)?;
    let (problem, rest) = build_problem::<N>(plan, &settings.weights)?;
    let start = Instant::now();
    let (q, lm, time_init_s, final_cost) = if settings.backend == Backend::Perframe {
        let (q, costs) = solve::per_frame_baseline(&problem, &rest, progress);
        (q, LmReport::default(), 0.0, costs[0])
    } else {
        let mut q = solve::initialize(&problem, layout(plan), &rest);
        let time_init = start.elapsed().as_secs_f64();
        let mut solver: Box<dyn LinearSolver> = match settings.backend {
            Backend::Direct => Box::new(Direct::default()),
            Backend::Spike => Box::new(Spike::new(settings.spike_partitions)),
            Backend::Pcg => Box::new(Pcg::new(settings.pcg)),
            Backend::Dense => {
                if problem.frames() * N > 4000 {
                    return Err(JobError::DenseTooLarge { frames: problem.frames(), dofs: N });
                }
                Box::new(DenseOracle)
            }
            Backend::Perframe => unreachable!("handled above"),
        };
        let report = solve::levenberg_marquardt(&problem, &mut q, solver.as_mut(), &settings.lm, progress)?;
        let cost = report.final_cost()[0];
        (q, report, time_init, cost)
    };
    let time_solve_s = start.elapsed().as_secs_f64();
    let metrics = evaluate(&problem, &plan.chain, &q, &plan.toolpath.kind);
    Ok(Solution {
        q,
        dofs: N,
        frames: problem.frames(),
        backend: settings.backend,
        lm,
        time_init_s,
        time_solve_s,
        metrics,
        final_cost,
    })
}

/// Refuses problems whose band and work vectors would not fit in memory.
fn check_memory<const N: usize>(plan: &Plan, weights: &Weights) -> Result<(), JobError> {
    let frames = plan.toolpath.len();
    let k = weights.frames_per_block();
    // Band: two m x m blocks per k frames; q, trial, g, rhs, delta, diag(H): 6 n-vectors.
    let per_frame = (2 * k * N * N + 6 * N) * 8 + 128;
    let need = (frames * per_frame) as u64;
    match crate::plan::available_memory() {
        Some(available) if need > available => {
            Err(JobError::TooLarge { frames, dofs: N, need_mib: need >> 20, available_mib: available >> 20 })
        }
        _ => Ok(()),
    }
}

/// Tracking errors per frame and the trajectory metrics.
pub fn evaluate<const N: usize>(
    problem: &Problem<N>,
    chain: &Chain,
    q: &[f64],
    kind: &[FrameKind],
) -> TrajectoryMetrics {
    let t = problem.frames();
    let (mut pos, mut axis) = (vec![0.0; t], vec![0.0; t]);
    for f in 0..t {
        let (p, z) = problem.kin.tool_point_axis(&SVector::from_column_slice(&q[f * N..(f + 1) * N]));
        pos[f] = (p - problem.targets.position[f]).norm();
        axis[f] = z.angle(&problem.targets.axis[f]);
    }
    let in_image: Vec<bool> = kind.iter().map(|k| *k == FrameKind::Pixel).collect();
    trajectory_metrics(&q[..t * N], chain, problem.dt, &pos, &axis, &in_image)
}
