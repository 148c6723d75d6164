//! The one entry point of every solve: a problem (one trajectory or a
//! batch), where it starts, and the solver (a CPU backend, the GPU, or the
//! per-frame baseline on either). Warm starts, timed replays and batches
//! are options of this call, not copies of it.

use std::time::Instant;

use super::gpu::{DeviceSolve, Gpu, GpuError, GpuSettings, KeptSolve};
use super::{ITERATIONS_PER_FRAME, LinearSolver, LmReport, LmSettings, SolveError};
use crate::problem::{FrameApproach, Problem};
use crate::progress::Progress;
use crate::toolpath::FrameMap;

/// Untimed warm-up replays of the captured solve, then timed ones (the median is reported).
#[derive(Debug, Clone, Copy)]
pub struct Replays {
    pub warmups: usize,
    pub repeats: usize,
}

/// What solves.
pub enum Solver<'g> {
    /// Whole-trajectory LM on the CPU with this linear backend.
    Cpu(Box<dyn LinearSolver>),
    /// Whole-trajectory LM on a GPU, captured once as a graph; with `kept`,
    /// set up again only where the kept solve does not fit (and kept).
    Gpu { gpu: &'static Gpu, settings: GpuSettings, replays: Option<Replays>, kept: Option<&'g KeptSolve> },
    /// The sequential per-frame baseline, on the CPU or on a GPU.
    PerFrame(Option<&'g Gpu>),
}

/// Where LM starts; the per-frame baseline walks the frames from the rest
/// pose whatever the start, and takes no warm start.
pub enum Start<'a> {
    /// The initialization over the raster, seeded by the problem's rest pose.
    Initialize(FrameMap),
    /// The initialization plus what LM changed in a previous solve of the
    /// same raster, solved with the same rest pose: its joints `q` and its
    /// initialization `init` (frames x joints each). The initialization's
    /// per-frame IK carries the new targets, including the change of the
    /// weakly held null-space motion (elbow, spin about the tool axis) that
    /// LM, damped there, is slowest to make; the previous solve's correction
    /// carries the smoothing. Where that IK switches between its branches
    /// (keyframes that took another branch than before, or a switch of the
    /// previous solution where the initialization moved), the correction
    /// does not carry over and the start there is the new initialization
    /// alone, as cold ([`super::carried_share`]): a warm re-solve ends where
    /// a cold one does, and one of an unchanged pose starts at the previous
    /// solution. (Sample at 1152x912, 5 mm move: cost 1.0436e5 here against
    /// 1.0463e5 at the initialization, both mostly the spin's switch near
    /// the left edge, which LM resolves as in a cold solve; 30.0968 after 9
    /// iterations against 30.0975 after 9. 96x76 at 40 Hz, to convergence:
    /// the cold solve's minimum in 67 iterations against 144.)
    Warm { map: FrameMap, q: &'a [f64], init: &'a [f64] },
    /// Exactly these joint values (B*T*N).
    Joints(Vec<f64>),
}

/// Device timings and sizes of a GPU solve.
#[derive(Debug, Clone, serde::Serialize)]
pub struct GpuRun {
    pub device_name: String,
    pub arch: String,
    /// NVRTC compile or cache load of the kernels' modules.
    pub compile_s: f64,
    pub compile_from_cache: bool,
    /// First solve after the compile: allocation, upload, graph capture, run, download.
    pub cold_s: f64,
    /// Median device time of a warm graph replay of the whole solve (with replays).
    pub steady_s: Option<f64>,
    pub steady_samples_s: Vec<f64>,
    pub device_bytes_peak: usize,
    /// pcg: CG iterations over the solve, per trajectory.
    pub cg_iterations: Option<Vec<i32>>,
    /// spike: superblocks per segment at the first level (shortened for
    /// chains too short to fill the card) and at the deeper levels.
    pub spike_segments: Option<[usize; 2]>,
    /// The device solve was a kept one, reloaded with this problem (`cold_s`
    /// is then the reload, run and read-back).
    pub reused: bool,
    /// Measuring every frame's closest approaches at the solution (one trajectory with clearance).
    pub approaches_s: Option<f64>,
}

impl GpuRun {
    /// A run on `device` that compiled nothing and timed no replays.
    fn on(device: &Gpu, cold_s: f64, device_bytes_peak: usize) -> Self {
        Self {
            device_name: device.name().to_string(),
            arch: device.arch().to_string(),
            compile_s: 0.0,
            compile_from_cache: true,
            cold_s,
            steady_s: None,
            steady_samples_s: Vec::new(),
            device_bytes_peak,
            cg_iterations: None,
            spike_segments: None,
            reused: false,
            approaches_s: None,
        }
    }
}

/// A finished solve.
#[derive(Debug, Clone)]
pub struct SolveOutput {
    /// B*T*N joint values.
    pub q: Vec<f64>,
    /// The initialization LM was built on (frames x joints, every
    /// trajectory); empty when it started from given joints or for the
    /// per-frame baseline.
    pub init: Vec<f64>,
    /// LM record; empty for the per-frame baseline.
    pub lm: LmReport,
    /// Final cost per trajectory.
    pub final_cost: Vec<f64>,
    pub time_init_s: f64,
    /// The whole call, initialization included.
    pub time_s: f64,
    /// Present when the solve ran on a GPU.
    pub gpu: Option<GpuRun>,
    /// Every frame's closest approaches at `q`, where the device measured
    /// them (a GPU solve of one trajectory with clearance): the verdict's
    /// clearance without a pass on the CPU.
    pub approaches: Option<Vec<FrameApproach>>,
}

#[derive(Debug, thiserror::Error)]
pub enum SolverError {
    #[error(transparent)]
    Solve(#[from] SolveError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error("the per-frame baseline starts at the rest pose; it takes no warm start")]
    PerFrameStart,
    #[error(
        "a start of {got} joint values does not fit a solve of {batch} trajectories x {frames} frames x {dofs} joints"
    )]
    StartSize { got: usize, batch: usize, frames: usize, dofs: usize },
}

/// Solves `problem` from `start` with `solver`.
pub fn solve<const N: usize>(
    problem: &Problem<N>,
    start: Start,
    solver: &mut Solver,
    lm: &LmSettings,
    progress: &dyn Progress,
) -> Result<SolveOutput, SolverError> {
    let (batch, frames) = (problem.batch(), problem.frames());
    let values = batch * frames * N;
    let misfit = |got| SolverError::StartSize { got, batch, frames, dofs: N };
    match &start {
        Start::Warm { q, init, .. } => {
            if let Some(got) = [q.len(), init.len()].into_iter().find(|&n| n != values) {
                return Err(misfit(got));
            }
        }
        Start::Joints(q) if q.len() != values => return Err(misfit(q.len())),
        _ => {}
    }
    let clock = Instant::now();
    if let Solver::PerFrame(device) = solver {
        if matches!(start, Start::Warm { .. }) {
            return Err(SolverError::PerFrameStart);
        }
        return per_frame(problem, *device, progress, clock);
    }
    // The start on the host (on a GPU while the device is set up), and its seconds.
    let initial = move || {
        let (q0, init) = match start {
            Start::Initialize(map) => {
                let init = super::initialize(problem, map, &problem.rest);
                (init.clone(), init)
            }
            Start::Warm { map, q, init: before } => {
                let init = super::initialize(problem, map, &problem.rest);
                let q0 = super::warm_start::<N>(map, &init, q, before);
                (q0, init)
            }
            Start::Joints(q) => (q, Vec::new()),
        };
        (q0, init, clock.elapsed().as_secs_f64())
    };
    let mut approaches = None;
    let (q, init, time_init_s, lm, gpu) = match solver {
        Solver::Cpu(backend) => {
            let (mut q, init, time_init_s) = initial();
            let report = super::levenberg_marquardt(problem, &mut q, backend.as_mut(), lm, progress)?;
            (q, init, time_init_s, report, None)
        }
        Solver::Gpu { gpu, settings, replays, kept } => {
            let settings = GpuSettings { lm: *lm, ..*settings };
            let mut started = None;
            // The device's part of the set-up (the solve's shape, not its start) runs beside the start.
            let device = rayon::in_place_scope(|s| {
                s.spawn(|_| started = Some(initial()));
                set_up(gpu, problem, settings, *kept)
            });
            let (q0, init, time_init_s) = started.expect("the scope waits for the start");
            let (q, report, run, measured) = on_gpu(gpu, device?, problem, &q0, *replays, *kept)?;
            approaches = measured;
            (q, init, time_init_s, report, Some(run))
        }
        Solver::PerFrame(_) => unreachable!("the per-frame baseline returned above"),
    };
    Ok(SolveOutput {
        q,
        init,
        final_cost: lm.final_cost().to_vec(),
        lm,
        time_init_s,
        time_s: clock.elapsed().as_secs_f64(),
        gpu,
        approaches,
    })
}

fn per_frame<const N: usize>(
    problem: &Problem<N>,
    device: Option<&Gpu>,
    progress: &dyn Progress,
    clock: Instant,
) -> Result<SolveOutput, SolverError> {
    let (q, final_cost, gpu) = match device {
        None => {
            let (q, costs) = super::per_frame_baseline(problem, &problem.rest, progress);
            (q, costs, None)
        }
        Some(device) => {
            let (q, costs, seconds) =
                super::gpu::per_frame_baseline(device, problem, &problem.rest, ITERATIONS_PER_FRAME)?;
            let run = GpuRun {
                steady_s: Some(seconds),
                steady_samples_s: vec![seconds],
                ..GpuRun::on(device, clock.elapsed().as_secs_f64(), q.len() * 8)
            };
            (q, costs, Some(run))
        }
    };
    let time_s = clock.elapsed().as_secs_f64();
    Ok(SolveOutput {
        q,
        init: Vec::new(),
        lm: LmReport::default(),
        final_cost,
        time_init_s: 0.0,
        time_s,
        gpu,
        approaches: None,
    })
}

/// A device solve of `problem`'s shape: the kept one reloaded where it
/// fits, else a new one; whether it was reused, and the seconds it took.
fn set_up<const N: usize>(
    device: &'static Gpu,
    problem: &Problem<N>,
    settings: GpuSettings,
    kept: Option<&KeptSolve>,
) -> Result<(DeviceSolve<'static, N>, bool, f64), GpuError> {
    let clock = Instant::now();
    let reloaded = match kept.and_then(|k| k.take::<N>(&settings)) {
        Some(mut solve) => solve.reload(problem)?.then_some(solve),
        None => None,
    };
    let reused = reloaded.is_some();
    let solve = match reloaded {
        Some(solve) => solve,
        None => DeviceSolve::prepare(device, problem, settings)?,
    };
    Ok((solve, reused, clock.elapsed().as_secs_f64()))
}

/// Runs the set-up device solve from `q0`, then the warm replays asked
/// for; the approaches at the solution where there is one trajectory.
fn on_gpu<const N: usize>(
    device: &'static Gpu,
    (mut solve, reused, set_up_s): (DeviceSolve<'static, N>, bool, f64),
    problem: &Problem<N>,
    q0: &[f64],
    replays: Option<Replays>,
    kept: Option<&KeptSolve>,
) -> Result<(Vec<f64>, LmReport, GpuRun, Option<Vec<FrameApproach>>), GpuError> {
    let cold = Instant::now();
    // A reused solve compiled nothing (the registry's stats are of the first load).
    let compile = if reused { Default::default() } else { device.compile_stats(solve.spec()).unwrap_or_default() };
    solve.start_from(q0)?;
    solve.run()?;
    let mut q = vec![0.0; q0.len()];
    let report = solve.read(&mut q)?;
    let cold_s = set_up_s + cold.elapsed().as_secs_f64() - compile.seconds;
    let measuring = Instant::now();
    let approaches = match problem.batch() {
        1 => solve.approaches()?,
        _ => None,
    };
    let approaches_s = approaches.as_ref().map(|_| measuring.elapsed().as_secs_f64());
    let samples = match replays {
        Some(r) if r.repeats > 0 => solve.time_replays(r.warmups, r.repeats)?,
        _ => Vec::new(),
    };
    let run = GpuRun {
        compile_s: compile.seconds,
        compile_from_cache: compile.from_cache,
        steady_s: median(&samples),
        steady_samples_s: samples,
        cg_iterations: solve.pcg_iterations()?,
        spike_segments: solve.spike_segments(),
        reused,
        approaches_s,
        ..GpuRun::on(device, cold_s, solve.device_bytes())
    };
    if let Some(kept) = kept {
        kept.put(solve);
    }
    Ok((q, report, run, approaches))
}

fn median(samples: &[f64]) -> Option<f64> {
    let mut sorted = samples.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted.get(sorted.len() / 2).copied()
}
