//! `engrave solve`: a plan's targets -> joint trajectory by whole-trajectory
//! LM (or the per-frame baseline), with metrics.

use std::time::Instant;

use nalgebra::SVector;
use rayon::prelude::*;

use crate::plan::Plan;
use crate::problem::{Problem, Targets, Weights};
use crate::progress::Progress;
use crate::report::metrics::{TrajectoryMetrics, trajectory_metrics};
use crate::robot::{Chain, RobotError};
use crate::solve::gpu::{DeviceSolve, Gpu, GpuBackend, GpuError, GpuSettings, Spec};
use crate::solve::{
    self, DenseOracle, Direct, LinearSolver, LmReport, LmSettings, Pcg, PcgSettings, RasterLayout, SolveError, Spike,
};
use crate::toolpath::FrameKind;

/// Which solver runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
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

/// Where a solve runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    Cpu,
    Gpu,
    /// The GPU when one can be opened, else the CPU.
    Auto,
}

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
    /// GPU: warm replays to time after the first solve (median reported).
    pub steady_repeats: usize,
    pub steady_warmups: usize,
    /// GPU: band and factors in f32 (a measurement option).
    pub single: bool,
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
            segment_length: 16,
            deep_segment_length: 4,
            steady_repeats: 1,
            steady_warmups: 0,
            single: false,
        }
    }
}

/// Device timings and sizes of a GPU solve.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GpuRun {
    pub device_name: String,
    pub arch: String,
    /// NVRTC compile or cache load of the kernels' module.
    pub compile_s: f64,
    pub compile_from_cache: bool,
    /// First solve after the compile: allocation, upload, graph capture, run, download.
    pub cold_s: f64,
    /// Median device time of a warm graph replay of the whole solve.
    pub steady_s: Option<f64>,
    pub steady_samples_s: Vec<f64>,
    pub device_bytes_peak: usize,
    /// pcg: CG iterations over the solve, per trajectory.
    pub cg_iterations: Option<Vec<i32>>,
    /// spike: superblocks per segment at the first level (shortened for
    /// chains too short to fill the card) and at the deeper levels.
    pub spike_segments: Option<[usize; 2]>,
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
    #[error("the per-frame baseline is not a linear backend of the whole-trajectory LM")]
    NotLm,
    #[error("the {0} backend runs on the CPU only; use --device cpu or auto")]
    CpuOnly(Backend),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("a warm start of {got} joint values does not fit a solve of {frames} frames x {dofs} joints")]
    WarmStart { got: usize, frames: usize, dofs: usize },
    #[error("a rest pose of {got} joint values does not fit a robot of {dofs} joints")]
    Rest { got: usize, dofs: usize },
}

/// A solved trajectory.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Solution {
    #[serde(skip)]
    pub q: Vec<f64>,
    /// Where the initialization put the frames (frames x joints) before any
    /// warm-start correction: what a warm re-solve from this one subtracts
    /// (see [`lm_start`]). Empty for the per-frame baseline.
    #[serde(skip)]
    pub init: Vec<f64>,
    /// The rest pose of the problem it solves.
    pub rest: Vec<f64>,
    pub dofs: usize,
    pub frames: usize,
    pub backend: Backend,
    /// LM record; empty for the per-frame baseline.
    pub lm: LmReport,
    pub time_init_s: f64,
    pub time_solve_s: f64,
    pub metrics: TrajectoryMetrics,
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

/// The GPU of this process, opened once; the reason when there is none.
pub fn gpu() -> Result<&'static Gpu, GpuError> {
    static GPU: std::sync::OnceLock<Result<Gpu, String>> = std::sync::OnceLock::new();
    GPU.get_or_init(|| {
        Gpu::open().map_err(|e| match e {
            GpuError::NoDevice(why) => why,
            other => other.to_string(),
        })
    })
    .as_ref()
    .map_err(|why| GpuError::NoDevice(why.clone()))
}

/// Resolves `auto`: the GPU when the backend runs there and a device opens.
pub fn use_gpu(settings: &SolveSettings) -> Result<bool, JobError> {
    let on_gpu = matches!(settings.backend, Backend::Direct | Backend::Spike | Backend::Pcg | Backend::Perframe);
    match settings.device {
        DeviceChoice::Cpu => Ok(false),
        DeviceChoice::Gpu if !on_gpu => Err(JobError::CpuOnly(settings.backend)),
        DeviceChoice::Gpu => gpu().map(|_| true).map_err(JobError::from),
        DeviceChoice::Auto => Ok(on_gpu && gpu().is_ok()),
    }
}

/// The backend when none is named: spike where the solve runs on a GPU, direct on the CPU.
pub fn default_backend(device: DeviceChoice) -> Backend {
    let probe = SolveSettings { backend: Backend::Spike, device, ..SolveSettings::default() };
    if use_gpu(&probe).unwrap_or(false) { Backend::Spike } else { Backend::Direct }
}

/// Solves a plan's program.
pub fn solve_plan(plan: &Plan, settings: &SolveSettings, progress: &dyn Progress) -> Result<Solution, JobError> {
    solve_plan_from(plan, settings, SolveFrom::default(), progress)
}

/// A previous solution to start a solve from (of the same raster, e.g.
/// before the part moved): its joints and its initialization, frames x
/// joints each ([`Solution::q`], [`Solution::init`]), solved with the same
/// rest pose.
#[derive(Clone, Copy)]
pub struct WarmStart<'a> {
    pub q: &'a [f64],
    pub init: &'a [f64],
}

/// How a solve starts. The default is `solve_plan`'s: the plan's own rest
/// pose and the initialization.
#[derive(Clone, Copy, Default)]
pub struct SolveFrom<'a> {
    /// The rest pose, one value per joint (e.g. an earlier solve's
    /// [`Solution::rest`]); `None`: the per-frame IK at the raster centre.
    pub rest: Option<&'a [f64]>,
    /// Start from a previous solution instead of the initialization: a warm
    /// start (see [`lm_start`]); with an LM tolerance the solve stops once
    /// it has converged. The per-frame baseline has no warm start.
    pub warm: Option<WarmStart<'a>>,
}

/// Solves a plan's program with a given rest pose or start.
pub fn solve_plan_from(
    plan: &Plan,
    settings: &SolveSettings,
    from: SolveFrom,
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    let (frames, dofs) = (plan.frames(), plan.chain.dofs());
    if let Some(warm) = from.warm {
        if settings.backend == Backend::Perframe {
            return Err(JobError::NotLm);
        }
        if let Some(got) = [warm.q.len(), warm.init.len()].into_iter().find(|&n| n != frames * dofs) {
            return Err(JobError::WarmStart { got, frames, dofs });
        }
    }
    if let Some(rest) = from.rest.filter(|r| r.len() != dofs) {
        return Err(JobError::Rest { got: rest.len(), dofs });
    }
    solve_dispatch(plan, settings, from, progress)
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
            n => Err($crate::job::JobError::Dofs(n).into()),
        }
    };
}

fn solve_dispatch(
    plan: &Plan,
    settings: &SolveSettings,
    from: SolveFrom,
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    crate::with_dofs!(plan.chain.dofs(), solve_fixed(plan, settings, from, progress))
}

/// The problem for a plan, with the rest pose set to the per-frame IK
/// solution at the raster centre (reached from the middle of the joint ranges).
pub fn build_problem<const N: usize>(
    plan: &Plan,
    weights: &Weights,
) -> Result<(Problem<N>, SVector<f64, N>), JobError> {
    problem_with_rest(plan, weights, None)
}

/// The problem for a plan with this rest pose, or `build_problem`'s.
fn problem_with_rest<const N: usize>(
    plan: &Plan,
    weights: &Weights,
    rest: Option<&[f64]>,
) -> Result<(Problem<N>, SVector<f64, N>), JobError> {
    let targets = Targets::from_toolpaths(&[&plan.toolpath], weights);
    let mid = SVector::<f64, N>::from_iterator(plan.chain.mid_configuration());
    let mut problem = Problem::<N>::new(&plan.chain, targets, weights, mid, plan.settings.dt)?;
    problem.rest = match rest {
        Some(rest) => SVector::from_column_slice(rest),
        None => {
            let layout = layout(plan);
            let centre = layout.frame(layout.height / 2, layout.width / 2);
            let mut rest = mid;
            solve::solve_frame(&problem, centre, &mut rest, 500, true);
            rest
        }
    };
    let rest = problem.rest;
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
    from: SolveFrom,
    progress: &dyn Progress,
) -> Result<Solution, JobError> {
    let on_gpu = use_gpu(settings)?;
    if !on_gpu {
        check_memory::<N>(plan.toolpath.len(), &settings.weights)?;
    }
    let (problem, rest) = problem_with_rest::<N>(plan, &settings.weights, from.rest)?;
    let warm = from.warm;
    let start = Instant::now();
    let Solved { q, init, lm, time_init_s, final_cost, gpu } = if on_gpu {
        solve_on_gpu(plan, &problem, &rest, settings, warm, start)?
    } else if settings.backend == Backend::Perframe {
        let (q, costs) = solve::per_frame_baseline(&problem, &rest, progress);
        Solved::per_frame(q, costs[0], None)
    } else {
        let (mut q, init) = lm_start(&problem, plan, warm);
        let time_init_s = start.elapsed().as_secs_f64();
        let mut solver = cpu_solver(settings, &problem)?;
        let lm = solve::levenberg_marquardt(&problem, &mut q, solver.as_mut(), &settings.lm, progress)?;
        Solved { q, init, final_cost: lm.final_cost()[0], lm, time_init_s, gpu: None }
    };
    let time_solve_s = start.elapsed().as_secs_f64();
    let metrics = evaluate(&problem, &plan.chain, &q, &plan.toolpath.kind);
    Ok(Solution {
        q,
        init,
        rest: rest.as_slice().to_vec(),
        dofs: N,
        frames: problem.frames(),
        backend: settings.backend,
        lm,
        time_init_s,
        time_solve_s,
        metrics,
        final_cost,
        gpu,
    })
}

/// The CPU linear backend for these settings (not the per-frame baseline).
pub fn cpu_solver<const N: usize>(
    settings: &SolveSettings,
    problem: &Problem<N>,
) -> Result<Box<dyn LinearSolver>, JobError> {
    Ok(match settings.backend {
        Backend::Direct => Box::new(Direct::default()),
        Backend::Spike => Box::new(Spike::new(settings.spike_partitions)),
        Backend::Pcg => Box::new(Pcg::new(settings.pcg)),
        Backend::Dense => {
            if problem.frames() * problem.batch() * N > 4000 {
                return Err(JobError::DenseTooLarge { frames: problem.frames(), dofs: N });
            }
            Box::new(DenseOracle)
        }
        Backend::Perframe => return Err(JobError::NotLm),
    })
}

fn gpu_backend(backend: Backend) -> GpuBackend {
    match backend {
        Backend::Spike => GpuBackend::Spike,
        Backend::Pcg => GpuBackend::Pcg,
        _ => GpuBackend::Direct,
    }
}

/// Settings of the device solve for these job settings.
pub fn gpu_settings(settings: &SolveSettings) -> GpuSettings {
    GpuSettings {
        backend: gpu_backend(settings.backend),
        lm: settings.lm,
        pcg: settings.pcg,
        segment_length: settings.segment_length,
        deep_segment_length: settings.deep_segment_length,
        single: settings.single,
    }
}

/// Runs `problem` from `q0` on the GPU: compile (or cache load), cold
/// solve, then warm replays; returns q, the LM record and the timings.
pub fn run_gpu<const N: usize>(
    problem: &Problem<N>,
    q0: &[f64],
    settings: &SolveSettings,
) -> Result<(Vec<f64>, LmReport, GpuRun), JobError> {
    let device = gpu()?;
    let spec = Spec { dofs: N, frames_per_block: problem.k, stencils: problem.stencils.len(), single: settings.single };
    let cold = Instant::now();
    let solve = DeviceSolve::new(device, problem, q0, gpu_settings(settings))?;
    let compile = device.compile_stats(spec).unwrap_or_default();
    solve.run()?;
    let mut q = vec![0.0; q0.len()];
    let report = solve.read(&mut q)?;
    let cold_s = cold.elapsed().as_secs_f64() - compile.seconds;
    let mut samples = if settings.steady_repeats > 0 {
        solve.time_replays(settings.steady_warmups, settings.steady_repeats)?
    } else {
        Vec::new()
    };
    let steady_s = median(&mut samples);
    let run = GpuRun {
        device_name: device.name().to_string(),
        arch: device.arch().to_string(),
        compile_s: compile.seconds,
        compile_from_cache: compile.from_cache,
        cold_s,
        steady_s,
        steady_samples_s: samples,
        device_bytes_peak: solve.device_bytes(),
        cg_iterations: solve.pcg_iterations()?,
        spike_segments: solve.spike_segments(),
    };
    Ok((q, report, run))
}

fn median(samples: &mut [f64]) -> Option<f64> {
    if samples.is_empty() {
        return None;
    }
    let mut sorted = samples.to_vec();
    sorted.sort_by(f64::total_cmp);
    Some(sorted[sorted.len() / 2])
}

/// A solve's result on either device, as [`Solution`] takes it.
struct Solved {
    q: Vec<f64>,
    init: Vec<f64>,
    lm: LmReport,
    time_init_s: f64,
    final_cost: f64,
    gpu: Option<GpuRun>,
}

impl Solved {
    /// The per-frame baseline's: no LM record, no initialization to keep.
    fn per_frame(q: Vec<f64>, final_cost: f64, gpu: Option<GpuRun>) -> Self {
        Self { q, init: Vec::new(), lm: LmReport::default(), time_init_s: 0.0, final_cost, gpu }
    }
}

fn solve_on_gpu<const N: usize>(
    plan: &Plan,
    problem: &Problem<N>,
    rest: &SVector<f64, N>,
    settings: &SolveSettings,
    warm: Option<WarmStart>,
    start: Instant,
) -> Result<Solved, JobError> {
    Ok(if settings.backend == Backend::Perframe {
        let device = gpu()?;
        let (q, costs, seconds) = solve::gpu::per_frame_baseline(device, problem, rest, solve::ITERATIONS_PER_FRAME)?;
        let run = GpuRun {
            device_name: device.name().to_string(),
            arch: device.arch().to_string(),
            compile_s: 0.0,
            compile_from_cache: true,
            cold_s: start.elapsed().as_secs_f64(),
            steady_s: Some(seconds),
            steady_samples_s: vec![seconds],
            device_bytes_peak: q.len() * 8,
            cg_iterations: None,
            spike_segments: None,
        };
        Solved::per_frame(q, costs[0], Some(run))
    } else {
        let (q0, init) = lm_start(problem, plan, warm);
        let time_init_s = start.elapsed().as_secs_f64();
        let (q, lm, run) = run_gpu(problem, &q0, settings)?;
        Solved { q, init, final_cost: lm.final_cost()[0], lm, time_init_s, gpu: Some(run) }
    })
}

/// Where LM starts, and the initialization it is built on: the plan's
/// initialization (seeded by the problem's rest pose), plus, warm, what LM
/// changed in the previous plan's (seeded alike, kept by the previous
/// solve: not planned again). The initialization's per-frame IK carries
/// the new targets, including the change of the weakly held null-space
/// motion (elbow, spin about the tool axis) that LM, damped there, is
/// slowest to make; the previous solve's correction carries the smoothing. (Sample at 1152x912,
/// 5 mm move: cost 47 here against 336 at the initialization, 29.613 after
/// one LM iteration against 29.816; the previous solution itself starts at
/// 1.3e7, and moved with the part by per-frame least-norm steps at 48 but
/// then needs more iterations than a cold start.)
fn lm_start<const N: usize>(problem: &Problem<N>, plan: &Plan, warm: Option<WarmStart>) -> (Vec<f64>, Vec<f64>) {
    let init = solve::initialize(problem, layout(plan), &problem.rest);
    let mut q = init.clone();
    if let Some(warm) = warm {
        q.par_iter_mut().zip(warm.q).zip(warm.init).for_each(|((v, old), before)| *v += old - before);
    }
    (q, init)
}

/// Refuses problems of `frames` frames (all trajectories) whose band and
/// work vectors would not fit in memory.
pub(crate) fn check_memory<const N: usize>(frames: usize, weights: &Weights) -> Result<(), JobError> {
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
    evaluate_trajectory(problem, chain, q, 0, kind)
}

/// The metrics of trajectory `b` of a batch (`q` holds every trajectory).
pub fn evaluate_trajectory<const N: usize>(
    problem: &Problem<N>,
    chain: &Chain,
    q: &[f64],
    b: usize,
    kind: &[FrameKind],
) -> TrajectoryMetrics {
    let t = problem.frames();
    let q = &q[b * t * N..(b + 1) * t * N];
    let (mut pos, mut axis) = (vec![0.0; t], vec![0.0; t]);
    for f in 0..t {
        let (p, z) = problem.kin.tool_point_axis(&SVector::from_column_slice(&q[f * N..(f + 1) * N]));
        pos[f] = (p - problem.targets.position[b * t + f]).norm();
        axis[f] = z.angle(&problem.targets.axis[b * t + f]);
    }
    let in_image: Vec<bool> = kind.iter().map(|k| *k == FrameKind::Pixel).collect();
    trajectory_metrics(q, chain, problem.dt, &pos, &axis, &in_image)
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
