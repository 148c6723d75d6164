//! report.json: what a solve (and a run) did and how good its result is.
//! The keys are the documented ones; the CLI only writes the struct.

use std::time::Instant;

use serde::Serialize;

use super::plan::Plan;
use super::run::{RunOutput, RunSettings};
use super::solve::{Solution, SolveSettings};
use super::verdict::Verdict;
use crate::memory::peak_rss_bytes;
use crate::problem::Weights;
use crate::report::metrics::TrajectoryMetrics;
use crate::retime::{LimitSettings, RetimeReport};
use crate::solve::{Backend, GpuRun};
use crate::toolpath::Raster;

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub frames: usize,
    pub image_frames: usize,
    pub dofs: usize,
    pub backend: Backend,
    /// "gpu" or "cpu".
    pub device: &'static str,
    pub device_name: String,
    pub device_bytes_peak: Option<usize>,
    pub gpu: Option<GpuRun>,
    pub threads: usize,
    pub iterations: usize,
    /// Why the solve stopped: converged, iteration_cap or damping_limit.
    pub stop: crate::solve::Stop,
    /// Trajectory 0's cost before the first iteration, then after each.
    pub cost_trace: Vec<f64>,
    pub accepted: Vec<bool>,
    /// The fraction of each iteration's step taken (1 whole, 0.5 to 0.125 shortened, 0 rejected).
    pub step: Vec<f64>,
    pub damping: Vec<f64>,
    pub final_cost: f64,
    pub time_s: Times,
    pub peak_rss_bytes: Option<u64>,
    pub metrics: TrajectoryMetrics,
    /// Tracking, joint limits and (`run`) the retimed program, against the job's tolerance.
    pub verdict: Verdict,
    /// The closest approach of the arm to the cell and itself (`None`: not checked).
    pub clearance: Option<super::clearance::ClearanceVerdict>,
    pub weights: Weights,
    pub raster: Raster,
    pub overscan: u32,
    /// `run` only: the retiming, the feed and the limits it used.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retime: Option<RetimeReport>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feed_mm_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub feed_nominal_mm_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub limits: Option<LimitSettings>,
    /// `run` with the comparison: the per-frame baseline's figures.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baseline: Option<Baseline>,
    #[serde(skip)]
    started: Instant,
}

/// Seconds per step.
#[derive(Debug, Clone, Serialize)]
pub struct Times {
    /// Before planning: reading the job, checking the robot, the output folder.
    pub setup: Option<f64>,
    pub plan: f64,
    /// Setting up the solver and the problem (targets, weights, clearance records).
    pub problem: f64,
    pub init: f64,
    pub solve: f64,
    pub assemble: f64,
    pub factor_solve: f64,
    pub evaluate: f64,
    /// The verdict's checks of the solved program (tracking, limits, clearance).
    pub verdict: f64,
    /// Opening the GPU (the driver's start-up; beside the plan for `run` and `solve`).
    pub device_open: Option<f64>,
    pub compile: Option<f64>,
    pub cold: Option<f64>,
    pub steady: Option<f64>,
    pub total: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retime: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub files: Option<f64>,
    /// `run`: each file's own writing time (they are written at once, so these overlap).
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub per_file: std::collections::BTreeMap<String, f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Baseline {
    pub metrics: TrajectoryMetrics,
    pub device: String,
    pub time_s: f64,
}

impl Report {
    /// The report of `solution`, a solve of `plan` that took `plan_s` to
    /// plan; `started` is when the job began (for the total time).
    pub fn new(
        plan: &Plan,
        settings: &SolveSettings,
        solution: &Solution,
        threads: usize,
        plan_s: f64,
        started: Instant,
    ) -> Self {
        let s = solution;
        let gpu = s.gpu.as_ref();
        Self {
            frames: s.frames,
            image_frames: plan.raster.pixels(),
            dofs: s.dofs,
            backend: s.backend,
            device: if gpu.is_some() { "gpu" } else { "cpu" },
            device_name: s.device_name().to_string(),
            device_bytes_peak: gpu.map(|g| g.device_bytes_peak),
            gpu: s.gpu.clone(),
            threads,
            iterations: s.lm.iterations,
            stop: s.lm.stop,
            cost_trace: s.lm.cost_trace.iter().map(|c| c[0]).collect(),
            accepted: s.lm.accepted.iter().map(|a| a[0]).collect(),
            step: s.lm.step.iter().map(|a| a[0]).collect(),
            damping: s.lm.damping.iter().map(|d| d[0]).collect(),
            final_cost: s.final_cost,
            time_s: Times {
                setup: None,
                plan: plan_s,
                problem: s.time_problem_s,
                init: s.time_init_s,
                solve: s.time_solve_s,
                assemble: s.lm.time_assemble_s,
                factor_solve: s.lm.time_solve_s,
                evaluate: s.lm.time_evaluate_s,
                verdict: s.time_verdict_s,
                device_open: gpu.and(super::device::open_seconds()),
                compile: gpu.map(|g| g.compile_s),
                cold: gpu.map(|g| g.cold_s),
                steady: gpu.and_then(|g| g.steady_s),
                total: started.elapsed().as_secs_f64(),
                retime: None,
                files: None,
                per_file: Default::default(),
            },
            peak_rss_bytes: peak_rss_bytes(),
            metrics: s.metrics.clone(),
            verdict: s.verdict.clone(),
            clearance: s.verdict.clearance.clone(),
            weights: settings.weights.clone(),
            raster: plan.raster,
            overscan: plan.settings.overscan,
            retime: None,
            feed_mm_s: None,
            feed_nominal_mm_s: None,
            limits: None,
            baseline: None,
            started,
        }
    }

    /// Adds a run's retiming, feed, limits and baseline, and the seconds its files took.
    pub fn add_run(&mut self, run: &RunOutput, settings: &RunSettings, files_s: f64, per_file: &[(String, f64)]) {
        self.time_s.per_file = per_file.iter().cloned().collect();
        self.retime = Some(run.retime.clone());
        self.verdict = run.solution.verdict.clone();
        self.feed_mm_s = Some(run.nominal_feed_mm_s * run.retime.feed);
        self.feed_nominal_mm_s = Some(run.nominal_feed_mm_s);
        self.limits = Some(settings.limits.clone());
        self.time_s.retime = Some(run.time_retime_s);
        self.time_s.files = Some(files_s);
        self.time_s.total = self.started.elapsed().as_secs_f64();
        self.peak_rss_bytes = peak_rss_bytes();
        self.baseline = run.baseline.as_ref().map(|b| Baseline {
            metrics: b.metrics.clone(),
            device: b.device_name().to_string(),
            time_s: b.time_solve_s,
        });
    }
}
