//! Whole-trajectory Levenberg-Marquardt: one damping and one accept/reject
//! decision per trajectory, a fixed iteration count (or an early-stop
//! tolerance), NaN-safe trial steps, and shorter steps along a rejected one
//! before the damping grows.

use std::time::Instant;

use rayon::prelude::*;

use super::{LinearSolver, SolveError, check_setting};
use crate::problem::Problem;
use crate::progress::Progress;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmSettings {
    pub iterations: usize,
    /// Stop early once every trajectory's relative cost decrease in an
    /// accepted step falls below this.
    pub tolerance: Option<f64>,
    /// Try a rejected step at the fractions [`BACKTRACK_STEPS`] before the
    /// damping grows (false: the reference paper's LM, the benchmark protocol).
    pub backtrack: bool,
    pub initial_damping: f64,
}

impl Default for LmSettings {
    fn default() -> Self {
        Self { iterations: 32, tolerance: None, backtrack: false, initial_damping: LmRule::SCHEDULE.initial_damping }
    }
}

impl LmSettings {
    /// An error naming the first setting out of its range.
    pub fn validate(&self) -> Result<(), SolveError> {
        check_setting(self.iterations >= 1, "lm.iterations", self.iterations, "at least 1")?;
        if let Some(tol) = self.tolerance {
            check_setting(tol > 0.0 && tol < 1.0, "lm.tolerance", tol, "a fraction of the cost, 0 < value < 1")?;
        }
        let (min, max) = (LmRule::SCHEDULE.lambda_min, LmRule::SCHEDULE.lambda_max);
        let damping = self.initial_damping;
        let range = format!("within the damping's range, {min:e} <= value <= {max:e}");
        check_setting(damping >= min && damping <= max, "lm.initial_damping", damping, range)
    }

    /// The accept and damping rule these settings give, as both the CPU
    /// driver and the device kernels apply it.
    pub fn rule(&self) -> LmRule {
        let shortest_step = if self.backtrack { BACKTRACK_STEPS[BACKTRACK_STEPS.len() - 1] } else { 1.0 };
        LmRule {
            initial_damping: self.initial_damping,
            tolerance: self.tolerance.unwrap_or(0.0),
            shortest_step,
            ..LmRule::SCHEDULE
        }
    }
}

/// The LM accept and damping rule. The CPU driver below applies it, and the
/// device kernels get it by value: `LmRule` in kernels/common.cuh has this
/// exact layout, so the two change together. The formulas that use it are
/// written once per side; their expressions differ where the rounding of
/// each side's results depends on them (see `levenberg_marquardt`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmRule {
    /// A step is accepted when its gain ratio rho (actual over predicted
    /// cost decrease) exceeds this.
    pub accept_ratio: f64,
    /// An accepted step scales lambda by max(1 - (2 rho - 1)^3, shrink_floor).
    pub shrink_floor: f64,
    /// A rejected step scales lambda by the trajectory's growth, then the
    /// growth by `growth_factor`; an accepted step, and the start, set the
    /// growth to `growth_initial`.
    pub growth_initial: f64,
    pub growth_factor: f64,
    /// lambda is kept within [lambda_min, lambda_max] after every decision.
    pub lambda_min: f64,
    pub lambda_max: f64,
    /// lambda before the first iteration.
    pub initial_damping: f64,
    /// A trajectory has converged once an accepted step lowers its cost by
    /// at most this fraction; 0: no early stop.
    pub tolerance: f64,
    /// The shortest fraction of a rejected step tried (those of
    /// [`BACKTRACK_STEPS`] down to it) before the damping grows; 1: none.
    pub shortest_step: f64,
}

impl LmRule {
    /// The schedule of every solve; the settings give the initial damping and tolerance.
    pub const SCHEDULE: LmRule = LmRule {
        accept_ratio: 1e-4,
        shrink_floor: 1.0 / 3.0,
        growth_initial: 2.0,
        growth_factor: 2.0,
        lambda_min: 1e-12,
        lambda_max: 1e12,
        initial_damping: 1e-4,
        tolerance: 0.0,
        shortest_step: 1.0,
    };

    /// The fractions of a rejected step this rule tries, longest first.
    pub fn backtrack_steps(&self) -> impl Iterator<Item = f64> + '_ {
        BACKTRACK_STEPS.into_iter().filter(|&a| a >= self.shortest_step)
    }
}

/// Fractions of a rejected step tried in turn before the damping grows (a
/// finite trial only), the CPU driver and the device graph alike. Powers of
/// two: `q + a * delta` rounds the same with or without a fused multiply-add.
///
/// A hinge that a step switches on (a joint speed crossing its limit, a
/// capsule entering its margin) has no curvature in the model that made the
/// step, so the full step overshoots it; without these the damping must grow
/// until the whole step fits, and every trajectory pays for it over the
/// iterations the damping takes to come back down.
pub const BACKTRACK_STEPS: [f64; 3] = [0.5, 0.25, 0.125];

/// The cost decrease the model predicts for the fraction `a` of a step
/// solving (H + lambda D) delta = -g, from g.delta and delta^T D delta.
pub fn predicted_decrease(a: f64, g_dot: f64, damped: f64, lambda: f64) -> f64 {
    // delta^T H delta = -g.delta - lambda damped.
    -a * g_dot * (1.0 - 0.5 * a) + 0.5 * a * a * lambda * damped
}

/// Why a solve stopped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stop {
    /// Every trajectory's last accepted step lowered its cost by less than the tolerance.
    Converged,
    /// The iteration cap (or the protocol's fixed count).
    #[default]
    IterationCap,
    /// Every trajectory not converged rejected a step at the largest damping.
    DampingLimit,
}

impl Stop {
    pub fn describe(self) -> &'static str {
        match self {
            Stop::Converged => "converged",
            Stop::IterationCap => "stopped at the iteration cap",
            Stop::DampingLimit => "stopped at the damping limit",
        }
    }
}

/// What happened in one solve.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct LmReport {
    /// Cost per trajectory: before the first iteration, then after each.
    pub cost_trace: Vec<Vec<f64>>,
    /// Per iteration, per trajectory: was the step accepted.
    pub accepted: Vec<Vec<bool>>,
    /// Per iteration, per trajectory: the fraction of the step taken (1: the
    /// whole step, one of [`BACKTRACK_STEPS`], 0: rejected).
    pub step: Vec<Vec<f64>>,
    /// Damping used in each iteration, per trajectory.
    pub damping: Vec<Vec<f64>>,
    pub iterations: usize,
    pub stop: Stop,
    pub time_assemble_s: f64,
    pub time_solve_s: f64,
    pub time_evaluate_s: f64,
}

impl LmReport {
    pub fn final_cost(&self) -> &[f64] {
        self.cost_trace.last().map_or(&[], |c| c.as_slice())
    }
}

/// Runs LM from `q` (B*T*N, frame-major), leaving the solution in `q`.
/// Settings out of range are an error ([`LmSettings::validate`]).
pub fn levenberg_marquardt<const N: usize>(
    problem: &Problem<N>,
    q: &mut [f64],
    solver: &mut dyn LinearSolver,
    settings: &LmSettings,
    progress: &dyn Progress,
) -> Result<LmReport, SolveError> {
    settings.validate()?;
    let batch = problem.batch();
    let mut band = problem.band();
    let dim = band.dim();
    let frame_len = problem.frames() * N;
    let (mut g, mut rhs, mut delta) = (vec![0.0; batch * dim], vec![0.0; batch * dim], vec![0.0; batch * dim]);
    let mut h_diag = vec![0.0; batch * dim];
    let mut trial = q.to_vec();
    let (mut cost, mut trial_cost) = (vec![0.0; batch], vec![0.0; batch]);
    let rule = settings.rule();
    let mut lambda = vec![rule.initial_damping; batch];
    let mut growth = vec![rule.growth_initial; batch];
    let mut converged = vec![false; batch];
    let mut report = LmReport::default();

    let start = Instant::now();
    problem.cost(q, &mut cost);
    report.time_evaluate_s += start.elapsed().as_secs_f64();
    report.cost_trace.push(cost.clone());
    progress.start("LM iterations", settings.iterations as u64);

    for iteration in 0..settings.iterations {
        // Assemble at q and solve; a single trajectory on the direct backend
        // pipelines the two (its assembly time is then inside the solve time).
        let start = Instant::now();
        match solver.as_pipelined().filter(|_| batch == 1) {
            Some(direct) => {
                let assemble =
                    |range: std::ops::Range<usize>, d: &mut [f64], l: &mut [f64], gc: &mut [f64], hc: &mut [f64]| {
                        problem.assemble_blocks(q, 0, range, d, l, gc, hc)
                    };
                direct.assemble_and_solve(&mut band, lambda[0], &assemble, &mut g, &mut h_diag, &mut delta)?;
                report.time_solve_s += start.elapsed().as_secs_f64();
            }
            None => {
                // The backend may factor in place: diag(H) is kept for the predicted reduction.
                problem.assemble(q, &mut band, &mut g, &mut h_diag);
                report.time_assemble_s += start.elapsed().as_secs_f64();
                let start = Instant::now();
                rhs.par_iter_mut().zip(&g).for_each(|(r, &gi)| *r = -gi);
                solver.solve(&mut band, &lambda, &rhs, &mut delta)?;
                report.time_solve_s += start.elapsed().as_secs_f64();
            }
        }

        let start = Instant::now();
        set_trial(q, &delta, &mut trial, (frame_len, dim), 1.0, &vec![true; batch]);
        problem.cost(&trial, &mut trial_cost);
        report.damping.push(lambda.clone());
        let mut accepted = vec![false; batch];
        let mut step = vec![0.0; batch];
        let mut model = vec![(0.0, 0.0); batch];
        let mut pending = vec![false; batch];
        for b in 0..batch {
            let range = b * dim..(b + 1) * dim;
            let (gb, db, hb) = (&g[range.clone()], &delta[range.clone()], &h_diag[range]);
            let g_dot: f64 = gb.par_iter().zip(db).map(|(x, y)| x * y).sum();
            let damped: f64 = hb.par_iter().zip(db).map(|(h, d)| h * d * d).sum();
            model[b] = (g_dot, damped);
            let predicted = 0.5 * (-g_dot + lambda[b] * damped);
            let actual = cost[b] - trial_cost[b];
            let rho = actual / predicted;
            if trial_cost[b].is_finite() && predicted > 0.0 && rho > rule.accept_ratio {
                accepted[b] = true;
                step[b] = 1.0;
                cost[b] = trial_cost[b];
                converged[b] = rule.tolerance > 0.0 && actual <= rule.tolerance * cost[b];
                copy_trial(q, &trial, b, frame_len);
                // powi(3) here, t * t * t in the kernel: each side keeps the
                // expression its results were made with (the device may fuse
                // 1 - t * t * t into one FMA, which rounds differently).
                lambda[b] *= (1.0 - (2.0 * rho - 1.0).powi(3)).max(rule.shrink_floor);
                growth[b] = rule.growth_initial;
            } else {
                // A NaN/inf trial is never backtracked along nor written out.
                pending[b] = rule.shortest_step < 1.0 && trial_cost[b].is_finite() && predicted > 0.0;
            }
        }
        for a in rule.backtrack_steps() {
            if !pending.contains(&true) {
                break;
            }
            set_trial(q, &delta, &mut trial, (frame_len, dim), a, &pending);
            problem.cost(&trial, &mut trial_cost);
            for b in 0..batch {
                if !pending[b] {
                    continue;
                }
                let (g_dot, damped) = model[b];
                let rho = (cost[b] - trial_cost[b]) / predicted_decrease(a, g_dot, damped, lambda[b]);
                if trial_cost[b].is_finite() && rho > rule.accept_ratio {
                    // The model held for the fraction a of its step only: the damping
                    // grows by 1/a (exact: a power of two), the growth stays, and a
                    // shortened step never counts as converged.
                    (accepted[b], step[b], pending[b], cost[b]) = (true, a, false, trial_cost[b]);
                    lambda[b] /= a;
                    converged[b] = false;
                    copy_trial(q, &trial, b, frame_len);
                }
            }
        }
        for b in (0..batch).filter(|&b| !accepted[b]) {
            lambda[b] *= growth[b];
            growth[b] *= rule.growth_factor;
        }
        for l in &mut lambda {
            *l = l.clamp(rule.lambda_min, rule.lambda_max);
        }
        report.time_evaluate_s += start.elapsed().as_secs_f64();
        report.accepted.push(accepted);
        report.step.push(step);
        report.cost_trace.push(cost.clone());
        report.iterations = iteration + 1;
        progress.advance(iteration as u64 + 1);
        if rule.tolerance > 0.0 && converged.iter().all(|&c| c) {
            report.stop = Stop::Converged;
            break;
        }
        // The step just rejected was already at the largest damping.
        let (last, used) = (&report.accepted[iteration], &report.damping[iteration]);
        let stalled = (0..batch).all(|b| converged[b] || (!last[b] && used[b] >= rule.lambda_max));
        if stalled && converged.iter().any(|&c| !c) {
            report.stop = Stop::DampingLimit;
            break;
        }
    }
    progress.finish();
    Ok(report)
}

/// trial = q + a delta for the trajectories marked in `which` (the others
/// keep what they hold); `shape` is (frames x joints, band dimension).
fn set_trial(q: &[f64], delta: &[f64], trial: &mut [f64], shape: (usize, usize), a: f64, which: &[bool]) {
    let (frame_len, dim) = shape;
    for b in (0..which.len()).filter(|&b| which[b]) {
        let (qb, tb, db) = (
            &q[b * frame_len..(b + 1) * frame_len],
            &mut trial[b * frame_len..(b + 1) * frame_len],
            &delta[b * dim..b * dim + frame_len],
        );
        // a * d is exact for a = 1 and the powers of two of BACKTRACK_STEPS.
        tb.par_iter_mut().zip(qb).zip(db).for_each(|((t, &x), &d)| *t = x + a * d);
    }
}

/// q = trial for trajectory `b`.
fn copy_trial(q: &mut [f64], trial: &[f64], b: usize, frame_len: usize) {
    let (qb, tb) = (&mut q[b * frame_len..(b + 1) * frame_len], &trial[b * frame_len..(b + 1) * frame_len]);
    qb.par_chunks_mut(1 << 16).zip(tb.par_chunks(1 << 16)).for_each(|(x, t)| x.copy_from_slice(t));
}
