//! The whole-trajectory problem and its LM driver: objective blocks against
//! finite differences, backends giving the same LM traces, monotone cost,
//! NaN-safe steps, and the per-frame baseline.

use engrave::band::BlockTridiagonal;
use engrave::pipeline::{Plan, PlanSettings, SolveSettings, build_problem, solve_plan, targets};
use engrave::problem::{Problem, Weights};
use engrave::progress::Silent;
use engrave::solve::{self, Backend, DenseOracle, Direct, LinearSolver, LmRule, LmSettings, Solved, Spike, Stop};
use nalgebra::SVector;
use rand::{Rng, SeedableRng, rngs::StdRng};

/// The sample without clearance: these tests check the smooth objectives and the linear backends
/// at random configurations, where the arm would pass through the clamp and the part (clearance,
/// whose distance field and box depth have kinks there, is checked in tests/clearance.rs).
fn plan(raster: &str, overscan: u32) -> Plan {
    let mut settings = PlanSettings { raster: Some(raster.parse().unwrap()), overscan, ..PlanSettings::sample() };
    settings.collision.mode = engrave::config::CollisionMode::Off;
    Plan::new(settings, &Silent).unwrap()
}

/// A problem over a tiny raster, with a random configuration near the
/// initialization (so that limit and velocity-limit terms are active).
fn tiny(weights: &Weights, seed: u64) -> (Problem<7>, Vec<f64>) {
    let plan = plan("3x2", 1);
    let (problem, rest) = build_problem::<7>(&plan, weights).unwrap();
    let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
    let mut rng = StdRng::seed_from_u64(seed);
    for v in &mut q {
        *v += rng.random_range(-0.3..0.3);
    }
    (problem, q)
}

fn check_blocks_against_finite_differences(weights: &Weights) {
    let (mut problem, mut q) = tiny(weights, 1);
    // Push one joint beyond its limit, away from the penalty's kink.
    q[3 * 7 + 3] = problem.limit_hi[3] + 0.2;
    problem.pinned[6] = false;
    let r0 = problem.residuals(&q);
    let (t, n) = (problem.frames(), 7);
    let h = 1e-6;
    let mut jac = vec![0.0; r0.len() * t * n];
    for v in 0..t * n {
        let (mut qp, mut qm) = (q.clone(), q.clone());
        qp[v] += h;
        qm[v] -= h;
        let (rp, rm) = (problem.residuals(&qp), problem.residuals(&qm));
        for i in 0..r0.len() {
            jac[i * t * n + v] = (rp[i] - rm[i]) / (2.0 * h);
        }
    }
    let mut band = problem.band();
    let (mut g, mut cost) = (vec![0.0; band.dim()], vec![0.0; 1]);
    let mut h_diag = vec![0.0; band.dim()];
    problem.assemble(&q, &mut band, &mut g, &mut h_diag);
    problem.cost(&q, &mut cost);
    assert!((cost[0] - 0.5 * r0.iter().map(|r| r * r).sum::<f64>()).abs() <= 1e-9 * cost[0]);
    let dense = band.to_dense(0);
    let dim = band.dim();
    let scale = dense.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for a in 0..t * n {
        let ga: f64 = (0..r0.len()).map(|i| jac[i * t * n + a] * r0[i]).sum();
        assert!((g[a] - ga).abs() <= 1e-6 * (1.0 + ga.abs()), "gradient {a}: {} vs {ga}", g[a]);
        for b in 0..t * n {
            let hab: f64 = (0..r0.len()).map(|i| jac[i * t * n + a] * jac[i * t * n + b]).sum();
            assert!((dense[a * dim + b] - hab).abs() <= 1e-6 * scale, "H({a},{b}): {} vs {hab}", dense[a * dim + b]);
        }
    }
}

#[test]
fn objective_blocks_match_finite_differences_for_every_stencil_order() {
    let base = Weights { velocity_limit: 3.0, velocity_limit_fraction: 0.01, ..Weights::default() };
    check_blocks_against_finite_differences(&Weights { acceleration: 0.0, ..base.clone() });
    check_blocks_against_finite_differences(&base);
    check_blocks_against_finite_differences(&Weights { jerk: 1e-5, ..base });
}

#[test]
fn pinned_frames_are_identity_rows_and_stay_put() {
    let (mut problem, mut q) = tiny(&Weights::default(), 2);
    problem.pinned[0] = true;
    let mut band = problem.band();
    let (mut g, mut cost) = (vec![0.0; band.dim()], vec![0.0; 1]);
    let mut h_diag = vec![0.0; band.dim()];
    problem.assemble(&q, &mut band, &mut g, &mut h_diag);
    problem.cost(&q, &mut cost);
    let (dense, dim) = (band.to_dense(0), band.dim());
    for j in 0..7 {
        assert_eq!(g[j], 0.0);
        for c in 0..dim {
            assert_eq!(dense[j * dim + c], if c == j { 1.0 } else { 0.0 });
        }
    }
    let before: Vec<f64> = q[..7].to_vec();
    solve::levenberg_marquardt(&problem, &mut q, &mut Direct::default(), &LmSettings::default(), &Silent).unwrap();
    assert_eq!(&q[..7], before.as_slice());
}

fn lm_trace(solver: &mut dyn LinearSolver, raster: &str) -> (Vec<f64>, Vec<f64>) {
    let plan = plan(raster, 4);
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
    let report = solve::levenberg_marquardt(
        &problem,
        &mut q,
        solver,
        &LmSettings { iterations: 12, ..LmSettings::default() },
        &Silent,
    )
    .unwrap();
    (report.cost_trace.iter().map(|c| c[0]).collect(), q)
}

#[test]
fn spike_direct_and_dense_give_the_same_lm_trace() {
    let (direct, q_direct) = lm_trace(&mut Direct::default(), "24x16");
    for parts in [Some(2), Some(7), None] {
        let (spike, q_spike) = lm_trace(&mut Spike::new(parts), "24x16");
        for (a, b) in direct.iter().zip(&spike) {
            assert!((a - b).abs() <= 1e-10 * a.abs(), "spike {parts:?}: {a} vs {b}");
        }
        assert!(q_direct.iter().zip(&q_spike).all(|(a, b)| (a - b).abs() < 1e-8));
    }
    let (dense, _) = lm_trace(&mut DenseOracle, "6x4");
    let (direct_small, _) = lm_trace(&mut Direct::default(), "6x4");
    for (a, b) in direct_small.iter().zip(&dense) {
        assert!((a - b).abs() <= 1e-10 * a.abs(), "dense: {a} vs {b}");
    }
}

#[test]
fn accepted_steps_never_raise_the_cost_and_the_sample_converges() {
    // 96x76 is the smallest raster whose pace stays inside the FR3 velocity limits.
    let plan = plan("96x76", 8);
    let settings =
        SolveSettings { lm: LmSettings { iterations: 24, ..LmSettings::default() }, ..SolveSettings::default() };
    let solution = solve_plan(&plan, &settings, &Silent).unwrap();
    let trace: Vec<f64> = solution.lm.cost_trace.iter().map(|c| c[0]).collect();
    for (i, pair) in trace.windows(2).enumerate() {
        assert!(pair[1] <= pair[0], "iteration {i}: {} -> {}", pair[0], pair[1]);
        if !solution.lm.accepted[i][0] {
            assert_eq!(pair[1], pair[0], "a rejected step leaves the cost unchanged");
        }
    }
    assert!(trace.last().unwrap() < &(1e-3 * trace[0]));
    let m = &solution.metrics.image;
    assert!(m.pos_err_mm.max < 0.2 && m.axis_err_deg.max < 0.5, "{m:?}");
    assert!(solution.metrics.all.limit_margin_rad > 0.05);
}

#[test]
fn a_tolerance_stops_the_solve_once_converged_and_says_why() {
    // Coarser rasters keep lowering the cost by ~0.1% an iteration for long (their pace is
    // near the velocity limits); this one settles in a few.
    let plan = plan("288x228", 16);
    let solve = |tolerance: Option<f64>| {
        let lm = LmSettings { iterations: 12, tolerance, ..LmSettings::default() };
        solve_plan(&plan, &SolveSettings { lm, ..SolveSettings::default() }, &Silent).unwrap()
    };
    let (fixed, converged) = (solve(None), solve(Some(1e-4)));
    assert_eq!((fixed.lm.iterations, fixed.lm.stop), (12, Stop::IterationCap));
    assert_eq!(converged.lm.stop, Stop::Converged);
    assert!(converged.lm.iterations < 8, "{} iterations", converged.lm.iterations);
    // The last accepted step lowered the cost by less than the tolerance; none before did.
    let trace: Vec<f64> = converged.lm.cost_trace.iter().map(|c| c[0]).collect();
    let steps: Vec<f64> = trace.windows(2).map(|w| (w[0] - w[1]) / w[1]).collect();
    let accepted: Vec<bool> = converged.lm.accepted.iter().map(|a| a[0]).collect();
    let last = steps.len() - 1;
    assert!(accepted[last] && steps[last] <= 1e-4, "{steps:?}");
    assert!(steps[..last].iter().zip(&accepted).all(|(s, &a)| !a || *s > 1e-4), "{steps:?}");
    // Iterations past it change the tracking by nothing that matters.
    let (a, b) = (&fixed.metrics.image, &converged.metrics.image);
    assert!((a.pos_err_mm.max - b.pos_err_mm.max).abs() < 0.01 && b.pos_err_mm.max < 0.1, "{a:?} vs {b:?}");
}

/// Returns NaN once, then solves properly.
struct NanOnce {
    fired: bool,
    inner: Direct,
}

impl LinearSolver for NanOnce {
    fn name(&self) -> &'static str {
        "nan-once"
    }
    fn solve(&mut self, a: &mut BlockTridiagonal, lambda: &[f64], rhs: &[f64], x: &mut [f64]) -> Solved {
        if !self.fired {
            self.fired = true;
            x.fill(f64::NAN);
            return Ok(());
        }
        self.inner.solve(a, lambda, rhs, x)
    }
}

#[test]
fn a_nan_step_is_rejected_and_damping_raised() {
    let plan = plan("8x6", 2);
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
    let mut solver = NanOnce { fired: false, inner: Direct::default() };
    let report = solve::levenberg_marquardt(
        &problem,
        &mut q,
        &mut solver,
        &LmSettings { iterations: 6, ..LmSettings::default() },
        &Silent,
    )
    .unwrap();
    assert!(!report.accepted[0][0]);
    assert!(report.damping[1][0] > report.damping[0][0]);
    assert!(q.iter().all(|v| v.is_finite()));
    assert!(report.accepted[1..].iter().any(|a| a[0]));
}

/// Never gives a usable step.
struct AlwaysNan;

impl LinearSolver for AlwaysNan {
    fn name(&self) -> &'static str {
        "always-nan"
    }
    fn solve(&mut self, _: &mut BlockTridiagonal, _: &[f64], _: &[f64], x: &mut [f64]) -> Solved {
        x.fill(f64::NAN);
        Ok(())
    }
}

#[test]
fn a_solve_that_gets_nowhere_stops_at_the_damping_limit() {
    let plan = plan("8x6", 2);
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let start = solve::initialize(&problem, plan.toolpath.map, &rest);
    let mut q = start.clone();
    let settings = LmSettings { iterations: 100, tolerance: Some(1e-4), ..LmSettings::default() };
    let report = solve::levenberg_marquardt(&problem, &mut q, &mut AlwaysNan, &settings, &Silent).unwrap();
    assert_eq!(report.stop, Stop::DampingLimit);
    assert!(report.iterations < 20, "{} iterations", report.iterations);
    assert!(report.accepted.iter().all(|a| !a[0]));
    assert_eq!(*report.damping.last().unwrap(), vec![LmRule::SCHEDULE.lambda_max]);
    assert_eq!(q, start, "no step was taken");
}

#[test]
fn per_frame_baseline_reaches_the_per_frame_optimum() {
    // Every frame targets one reachable pose: FK of a known configuration.
    let chain = engrave::robot::load_chain(std::path::Path::new("parts/robots/fr3.urdf"), None, "tool").unwrap();
    let kin = engrave::robot::Kinematics::<7>::new(&chain).unwrap();
    let reference = SVector::<f64, 7>::from([0.1, 0.3, -0.1, -2.0, 0.2, 2.2, 0.4]);
    let tool = kin.tool_state(&reference);
    let frames = 40;
    let weights = Weights::default();
    let targets = engrave::problem::Targets {
        batch: 1,
        frames,
        position: vec![tool.position; frames],
        axis: vec![tool.axis; frames],
        w_position: vec![weights.position; frames],
        w_axis: vec![weights.axis; frames],
    };
    let rest = SVector::<f64, 7>::from(chain.mid_configuration().try_into().unwrap_or([0.0; 7]));
    let problem = Problem::<7>::new(&chain, targets, &weights, rest, 1.0 / 120.0).unwrap();
    let (q, _) = solve::per_frame_baseline(&problem, &rest, &Silent);
    let last = SVector::<f64, 7>::from_column_slice(&q[(frames - 1) * 7..]);
    let mut optimum = last;
    let optimum_cost = solve::solve_frame(&problem, frames - 1, &mut optimum, 1000, true);
    assert!(problem.frame_cost(frames - 1, &last) <= optimum_cost * (1.0 + 1e-9) + 1e-15);
    assert!((kin.tool_state(&last).position - tool.position).norm() < 1e-6);
    assert!(kin.tool_state(&last).axis.angle(&tool.axis) < 1e-5);
}

#[test]
fn the_baseline_runs_through_the_job_interface() {
    let plan = plan("12x8", 2);
    let settings = SolveSettings { backend: Backend::Perframe, ..SolveSettings::default() };
    let solution = solve_plan(&plan, &settings, &Silent).unwrap();
    assert!(solution.metrics.image.pos_err_mm.max < 1e-2, "{:?}", solution.metrics.image.pos_err_mm);
}

#[test]
fn a_batch_solves_each_trajectory_as_if_alone() {
    let a = plan("16x12", 4);
    let shifted = PlanSettings {
        raster: Some("16x12".parse().unwrap()),
        overscan: 4,
        pose: "0.52,0.02,0.24,0.2,0,1.5707963267948966".parse().unwrap(),
        ..PlanSettings::sample()
    };
    let b = Plan::new(shifted, &Silent).unwrap();
    let weights = Weights::default();
    let (single_a, rest) = build_problem::<7>(&a, &weights).unwrap();
    let settings = LmSettings { iterations: 10, ..LmSettings::default() };
    let solve_alone = |plan: &Plan| {
        let targets = targets(&[&plan.toolpath], &weights);
        let problem = Problem::<7>::new(&plan.chain, targets, &weights, rest, plan.settings.dt).unwrap();
        let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
        let report = solve::levenberg_marquardt(&problem, &mut q, &mut Direct::default(), &settings, &Silent).unwrap();
        (report.cost_trace.iter().map(|c| c[0]).collect::<Vec<_>>(), q)
    };
    let (trace_a, q_a) = solve_alone(&a);
    let (trace_b, q_b) = solve_alone(&b);
    let targets = targets(&[&a.toolpath, &b.toolpath], &weights);
    let batch = Problem::<7>::new(&a.chain, targets, &weights, rest, a.settings.dt).unwrap();
    let mut q = solve::initialize(&batch, a.toolpath.map, &rest);
    let report = solve::levenberg_marquardt(&batch, &mut q, &mut Spike::new(Some(3)), &settings, &Silent).unwrap();
    for (i, costs) in report.cost_trace.iter().enumerate() {
        assert!((costs[0] - trace_a[i]).abs() <= 1e-9 * trace_a[i], "trajectory 0, iteration {i}");
        assert!((costs[1] - trace_b[i]).abs() <= 1e-9 * trace_b[i], "trajectory 1, iteration {i}");
    }
    let frame_len = single_a.frames() * 7;
    assert!(q[..frame_len].iter().zip(&q_a).all(|(x, y)| (x - y).abs() < 1e-8));
    assert!(q[frame_len..].iter().zip(&q_b).all(|(x, y)| (x - y).abs() < 1e-8));
}

#[test]
fn the_pipelined_direct_solve_matches_spike_across_chunks() {
    // 40 rows x 72 frames = 2880 frames: 1440 superblocks, two pipeline chunks.
    let plan = plan("64x40", 4);
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    assert!(problem.blocks() > 1024);
    let settings = LmSettings { iterations: 4, ..LmSettings::default() };
    let run = |solver: &mut dyn LinearSolver| {
        let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
        let report = solve::levenberg_marquardt(&problem, &mut q, solver, &settings, &Silent).unwrap();
        (report.cost_trace.iter().map(|c| c[0]).collect::<Vec<_>>(), q)
    };
    let (direct, q_direct) = run(&mut Direct::default());
    let (spike, q_spike) = run(&mut Spike::new(Some(5)));
    for (a, b) in direct.iter().zip(&spike) {
        assert!((a - b).abs() <= 1e-10 * a.abs(), "{a} vs {b}");
    }
    assert!(q_direct.iter().zip(&q_spike).all(|(a, b)| (a - b).abs() < 1e-8));
}

/// The sample with its clamp, where steps switch joint-speed and clearance
/// hinges on: a rejected step is tried shorter before the damping grows, a
/// shortened step of fraction a lowers the cost by what the model predicts
/// for that fraction (at least the accept ratio of it) and multiplies the
/// damping by 1/a, and `step` is 0 exactly where a step was rejected.
#[test]
fn a_rejected_step_is_tried_shorter_before_the_damping_grows() {
    let settings = PlanSettings { raster: Some("288x228".parse().unwrap()), overscan: 16, ..PlanSettings::sample() };
    let plan = Plan::new(settings, &Silent).unwrap();
    let lm = LmSettings { iterations: 12, backtrack: true, ..LmSettings::default() };
    let s = solve_plan(&plan, &SolveSettings { lm, ..SolveSettings::default() }, &Silent).unwrap();
    let (steps, trace, damping): (Vec<f64>, Vec<f64>, Vec<f64>) = (
        s.lm.step.iter().map(|v| v[0]).collect(),
        s.lm.cost_trace.iter().map(|v| v[0]).collect(),
        s.lm.damping.iter().map(|v| v[0]).collect(),
    );
    let shortened: Vec<usize> = (0..steps.len()).filter(|&i| solve::BACKTRACK_STEPS.contains(&steps[i])).collect();
    assert!(!shortened.is_empty(), "no step was shortened: {steps:?}");
    for (i, (&a, accepted)) in steps.iter().zip(&s.lm.accepted).enumerate() {
        assert_eq!(a == 0.0, !accepted[0], "iteration {i}: step {a}");
        assert!(a == 0.0 || a == 1.0 || solve::BACKTRACK_STEPS.contains(&a), "iteration {i}: step {a}");
        assert!(trace[i + 1] <= trace[i], "iteration {i} raised the cost");
    }
    for &i in shortened.iter().filter(|&&i| i + 1 < damping.len()) {
        let grown = (damping[i] / steps[i]).clamp(LmRule::SCHEDULE.lambda_min, LmRule::SCHEDULE.lambda_max);
        assert_eq!(
            damping[i + 1],
            grown,
            "iteration {i}: a shortened step of {} did not grow the damping by its inverse",
            steps[i]
        );
        assert!(trace[i + 1] < trace[i], "iteration {i}: a shortened step that lowered nothing");
    }
    assert_eq!(solve::predicted_decrease(1.0, -3.0, 2.0, 0.5), 0.5 * (3.0 + 0.5 * 2.0));
    // The protocol (the library's default) never shortens a step.
    let protocol = solve_plan(
        &plan,
        &SolveSettings { lm: LmSettings { backtrack: false, ..lm }, ..SolveSettings::default() },
        &Silent,
    );
    let protocol = protocol.unwrap();
    assert!(protocol.lm.step.iter().all(|v| v[0] == 0.0 || v[0] == 1.0), "{:?}", protocol.lm.step);
}
