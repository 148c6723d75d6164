//! `bench`: raster sizes x backends on the sample, and the horizon x batch
//! sweep on windows of one program, each case one call of the solve entry
//! point with the benchmark protocol (fixed iterations, timed replays).

use serde::Serialize;

use super::plan::{Plan, PlanError, PlanSettings};
use super::solve::{self, JobError, Solution, SolveSettings};
use crate::error::{ErrorKind, Kinded};
use crate::memory::peak_rss_bytes;
use crate::progress::Silent;
use crate::report::metrics::TrajectoryMetrics;
use crate::solve::{Backend, GpuRun, Start};
use crate::toolpath::Raster;

#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(transparent)]
    Job(#[from] JobError),
    #[error("T = {horizon} does not fit the {frames} frames of the program")]
    Horizon { horizon: usize, frames: usize },
}

impl Kinded for BenchError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::Plan(e) => e.kind(),
            Self::Job(e) => e.kind(),
            Self::Horizon { .. } => ErrorKind::Usage,
        }
    }
}

/// One raster x backend case.
#[derive(Debug, Clone, Serialize)]
pub struct RasterRow {
    pub raster: Raster,
    pub frames: usize,
    pub backend: Backend,
    pub device: String,
    pub threads: usize,
    pub time_s: f64,
    pub ms_per_iteration: f64,
    pub iterations: usize,
    pub final_cost: f64,
    pub cost_trace: Vec<f64>,
    pub peak_rss_bytes: Option<u64>,
    pub metrics: TrajectoryMetrics,
    pub gpu: Option<GpuRun>,
}

/// Plans the sample at `size` and solves it with every backend, in order;
/// `each` gets every case (and its solution, dropped after) as it finishes.
pub fn rasters(
    plan: &PlanSettings,
    size: Raster,
    backends: &[Backend],
    settings: &SolveSettings,
    each: &mut dyn FnMut(&RasterRow, &Solution, f64),
) -> Result<Vec<RasterRow>, BenchError> {
    let plan = Plan::new(PlanSettings { raster: Some(size), ..plan.clone() }, &Silent)?;
    let mut rows = Vec::new();
    for &backend in backends {
        let s = SolveSettings { backend, ..settings.clone() };
        let start = std::time::Instant::now();
        let solution = solve::solve_plan(&plan, &s, &Silent)?;
        let wall_s = start.elapsed().as_secs_f64();
        let row = RasterRow {
            raster: size,
            frames: solution.frames,
            backend,
            device: solution.device_name().to_string(),
            threads: rayon::current_num_threads(),
            time_s: solution.time_solve_s,
            ms_per_iteration: 1e3 * solution.time_solve_s / solution.lm.iterations.max(1) as f64,
            iterations: solution.lm.iterations,
            final_cost: solution.final_cost,
            cost_trace: solution.lm.cost_trace.iter().map(|c| c[0]).collect(),
            peak_rss_bytes: peak_rss_bytes(),
            metrics: solution.metrics.clone(),
            gpu: solution.gpu.clone(),
        };
        each(&row, &solution, wall_s);
        rows.push(row);
    }
    Ok(rows)
}

/// One horizon x batch x backend case of the sweep.
#[derive(Debug, Clone, Serialize)]
pub struct SweepRow {
    pub horizon: usize,
    pub batch: usize,
    pub backend: Backend,
    pub device: String,
    /// The device time of a warm replay on the GPU, the wall time on the CPU.
    pub steady_s: f64,
    pub iterations: usize,
    pub final_cost: f64,
    pub device_bytes_peak: Option<usize>,
    pub samples_s: Vec<f64>,
    pub spike_segments: Option<[usize; 2]>,
}

/// Windows of `horizon` frames cut from the program of the sample at
/// `size`, `batch` at a time, solved from the initialization's values with
/// every backend; `row` gets each case as it finishes.
pub fn sweep(
    plan: &PlanSettings,
    size: Raster,
    cases: &SweepCases,
    settings: &SolveSettings,
    row: &mut dyn FnMut(&SweepRow),
) -> Result<Vec<SweepRow>, BenchError> {
    let plan = Plan::new(PlanSettings { raster: Some(size), ..plan.clone() }, &Silent)?;
    crate::with_dofs!(plan.chain.dofs(), sweep_fixed(&plan, cases, settings, row))
}

/// The sweep's horizons, batch sizes and backends.
pub struct SweepCases<'a> {
    pub horizons: &'a [usize],
    pub batches: &'a [usize],
    pub backends: &'a [Backend],
}

fn sweep_fixed<const N: usize>(
    plan: &Plan,
    cases: &SweepCases,
    settings: &SolveSettings,
    each: &mut dyn FnMut(&SweepRow),
) -> Result<Vec<SweepRow>, BenchError> {
    let (problem, rest) = solve::build_problem::<N>(plan, &settings.weights)?;
    let q = crate::solve::initialize(&problem, plan.toolpath.map, &rest);
    let mut rows = Vec::new();
    for &horizon in cases.horizons {
        for &batch in cases.batches {
            let frames = problem.frames();
            let (windows, q0) =
                solve::windows(&problem, &q, horizon, batch).ok_or(BenchError::Horizon { horizon, frames })?;
            for &backend in cases.backends {
                let s = SolveSettings { backend, ..settings.clone() };
                let mut solver = solve::solver::<N>(&s, horizon * batch)?;
                let start = Start::Joints(q0.clone());
                let out = crate::solve::solve(&windows, start, &mut solver, &s.lm, &Silent).map_err(JobError::from)?;
                let per_frame = backend == Backend::Perframe;
                let (steady_s, samples_s, device_bytes_peak, spike_segments) = match &out.gpu {
                    Some(g) => (
                        g.steady_s.unwrap_or(g.cold_s),
                        g.steady_samples_s.clone(),
                        (!per_frame).then_some(g.device_bytes_peak),
                        g.spike_segments,
                    ),
                    None => (out.time_s, vec![out.time_s], None, None),
                };
                let row = SweepRow {
                    horizon,
                    batch,
                    backend,
                    device: if out.gpu.is_some() { "gpu" } else { "cpu" }.into(),
                    steady_s,
                    iterations: if per_frame { 1 } else { out.lm.iterations },
                    final_cost: out.final_cost.iter().sum(),
                    device_bytes_peak,
                    samples_s,
                    spike_segments,
                };
                each(&row);
                rows.push(row);
            }
        }
    }
    Ok(rows)
}
