//! The GPU solver against the CPU f64 path. Its own harness: without a CUDA
//! device every test is reported as skipped (never as passed), and the run
//! ends with a summary line. On the device machine: `cargo test --test gpu`
//! (or the copied binary, see scripts/gpu-check.sh).

use std::f64::consts::FRAC_PI_2;
use std::panic::{AssertUnwindSafe, catch_unwind};

use engrave::pipeline::{
    self, Plan, PlanSettings, SolveFrom, SolveSettings, build_problem, gpu_settings, solve_plan, solve_plan_from,
    windows,
};
use engrave::problem::{Problem, Weights};
use engrave::progress::Silent;
use engrave::solve::gpu::{GpuBackend, GpuError, GpuSettings, KeptSolve, band_solve};
use engrave::solve::{
    self, Backend, DenseOracle, DeviceChoice, Direct, LinearSolver, LmReport, LmSettings, SolveError, Solver, Start,
};
use rand::{Rng, SeedableRng, rngs::StdRng};

mod common;
use common::random_system;

fn plan(raster: &str, overscan: u32) -> Plan {
    let settings = PlanSettings { raster: Some(raster.parse().unwrap()), overscan, ..PlanSettings::sample() };
    Plan::new(settings, &Silent).unwrap()
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0f64, |s, (x, y)| s.max((x - y).abs()))
}

fn band_case<const N: usize>(rng: &mut StdRng, batch: usize, blocks: usize, k: usize, settings: GpuSettings) {
    let gpu = pipeline::gpu().unwrap();
    for triangular in [true, false] {
        let a = random_system(rng, batch, blocks, N, k, triangular);
        let lambda: Vec<f64> = (0..batch).map(|b| [0.0, 1e-3, 0.5][b % 3]).collect();
        let rhs: Vec<f64> = (0..batch * a.dim()).map(|_| rng.random_range(-1.0..1.0)).collect();
        let mut expected = vec![0.0; rhs.len()];
        DenseOracle.solve(&mut a.clone(), &lambda, &rhs, &mut expected).unwrap();
        let x = band_solve::<N>(gpu, &a, &lambda, &rhs, settings).unwrap();
        let scale = expected.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        let err = max_abs_diff(&x, &expected);
        let tolerance = match settings.backend {
            GpuBackend::Pcg => 1e-4,
            _ if settings.single => 1e-3,
            _ => 1e-10,
        };
        assert!(
            err <= tolerance * scale,
            "{:?} (segments of {}, deeper {}), B={batch} blocks={blocks} N={N} k={k} triangular={triangular}: error {err:e} (scale {scale:e})",
            settings.backend,
            settings.segment_length,
            settings.deep_segment_length
        );
    }
}

/// Random SPD block-tridiagonal systems: every device backend against the
/// CPU dense oracle, over several m, N, B, chain lengths and segment sizes
/// (short segments exercise several levels of the spike recursion).
fn random_bands_match_the_cpu_oracle() {
    let mut rng = StdRng::seed_from_u64(5);
    for backend in [GpuBackend::Direct, GpuBackend::Spike, GpuBackend::Pcg] {
        for (segment_length, deep_segment_length) in [(2, 2), (3, 5), (16, 4)] {
            if backend != GpuBackend::Spike && segment_length != 16 {
                continue;
            }
            let mut settings = GpuSettings::new(backend);
            settings.segment_length = segment_length;
            settings.deep_segment_length = deep_segment_length;
            settings.pcg.tolerance = 1e-10;
            settings.pcg.max_iterations = 2000;
            for (batch, blocks) in [(1, 1), (1, 2), (2, 7), (1, 40), (3, 65), (1, 300)] {
                band_case::<7>(&mut rng, batch, blocks, 2, settings);
            }
            band_case::<7>(&mut rng, 2, 23, 1, settings);
            band_case::<7>(&mut rng, 1, 19, 3, settings);
            band_case::<3>(&mut rng, 4, 31, 2, settings);
        }
    }
    let mut single = GpuSettings::new(GpuBackend::Spike);
    single.single = true;
    band_case::<7>(&mut rng, 2, 50, 2, single);
}

/// A band that is not positive definite: the device names the same
/// trajectory, frame and joint as the CPU.
fn a_non_positive_pivot_names_the_same_frame_as_the_cpu() {
    let gpu = pipeline::gpu().unwrap();
    let mut rng = StdRng::seed_from_u64(9);
    let mut a = random_system(&mut rng, 2, 12, 7, 2, true);
    let m = a.m;
    let r = a.block_range(1, 5);
    a.diag[r.start + 9 * m + 9] = -50.0;
    let rhs = vec![1.0; 2 * a.dim()];
    let mut x = vec![0.0; rhs.len()];
    let cpu = Direct::default().solve(&mut a.clone(), &[0.0, 0.0], &rhs, &mut x).unwrap_err();
    for backend in [GpuBackend::Direct, GpuBackend::Spike] {
        let mut settings = GpuSettings::new(backend);
        settings.segment_length = 4;
        match band_solve::<7>(gpu, &a, &[0.0, 0.0], &rhs, settings) {
            Err(GpuError::Solve(e)) => {
                let (
                    SolveError::NotPositiveDefinite { trajectory, frame, joint, .. },
                    SolveError::NotPositiveDefinite { trajectory: t2, frame: f2, joint: j2, .. },
                ) = (&e, &cpu)
                else {
                    panic!("{backend:?}: expected pivot errors, got {e} and {cpu}");
                };
                assert_eq!((trajectory, frame, joint), (t2, f2, j2), "{backend:?}: {e} vs cpu {cpu}");
            }
            other => panic!("{backend:?}: expected a pivot error, got {other:?}"),
        }
    }
}

/// Each frame's tool position error at joints `q`, mm.
fn position_errors_mm<const N: usize>(problem: &Problem<N>, q: &[f64]) -> Vec<f64> {
    (0..problem.frames())
        .map(|f| {
            let (p, _) = problem.kin.tool_point_axis(&nalgebra::SVector::from_column_slice(&q[f * N..(f + 1) * N]));
            1e3 * (p - problem.targets.position[f]).norm()
        })
        .collect()
}

/// Solves `problem` from `q0` on the GPU with the settings of `s`.
fn on_gpu(problem: &Problem<7>, q0: Vec<f64>, s: &SolveSettings) -> LmReport {
    let mut solver =
        Solver::Gpu { gpu: pipeline::gpu().unwrap(), settings: gpu_settings(s), replays: None, kept: None };
    solve::solve(problem, Start::Joints(q0), &mut solver, &s.lm, &Silent).unwrap().lm
}

fn settings(backend: Backend, device: DeviceChoice, iterations: usize) -> SolveSettings {
    SolveSettings {
        backend,
        device,
        // The solve users get: shorter steps along rejected ones.
        lm: LmSettings { iterations, backtrack: true, ..LmSettings::default() },
        ..SolveSettings::default()
    }
}

/// The sample at 288x228: every device backend ends where the same backend
/// does on the CPU in f64 (final cost within 1e-3 relative, position errors
/// within 0.01 mm); pcg is inexact, so it is also held to the direct answer:
/// no more than 1% above it (its own path may end lower: on an H100 53.15
/// against direct's 54.36 after 32 iterations with the clamp, CPU pcg alike).
fn the_sample_matches_the_cpu_at_288x228() {
    let plan = plan("288x228", 16);
    let (problem, _) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let errors = |q: &[f64]| position_errors_mm(&problem, q);
    let direct = solve_plan(&plan, &settings(Backend::Direct, DeviceChoice::Cpu, 32), &Silent).unwrap();
    for backend in [Backend::Spike, Backend::Direct, Backend::Pcg] {
        let cpu = match backend {
            Backend::Pcg => solve_plan(&plan, &settings(backend, DeviceChoice::Cpu, 32), &Silent).unwrap(),
            _ => direct.clone(),
        };
        let gpu = solve_plan(&plan, &settings(backend, DeviceChoice::Gpu, 32), &Silent).unwrap();
        assert!(gpu.gpu.is_some(), "{backend} did not run on the GPU");
        let rel = (gpu.final_cost - cpu.final_cost).abs() / cpu.final_cost;
        assert!(rel <= 1e-3, "{backend}: final cost {} vs cpu {} ({rel:e})", gpu.final_cost, cpu.final_cost);
        let diff = max_abs_diff(&errors(&gpu.q), &errors(&cpu.q));
        assert!(diff <= 0.01, "{backend}: position errors differ by up to {diff} mm");
        let to_direct = (gpu.final_cost - direct.final_cost) / direct.final_cost;
        assert!(to_direct <= 1e-2, "{backend}: final cost {} vs direct {}", gpu.final_cost, direct.final_cost);
        println!(
            "    {backend}: final cost {:.6e} (cpu {:.6e}, rel {rel:.1e}; vs direct {to_direct:.1e}), position-error difference {diff:.1e} mm",
            gpu.final_cost, cpu.final_cost
        );
    }
}

/// A 6-joint arm on the card: the UR5e mounted off the world origin, with a
/// tool offset from the job (both folded into the kinematics the kernels
/// get), solves like the CPU in f64 with every device backend.
fn a_six_joint_arm_with_a_tool_and_a_mount_matches_the_cpu() {
    use engrave::config::ToolKeys;
    use engrave::part::Pose;
    let mount = Pose { x: 0.1, y: 0.2, z: 0.05, roll: 0.0, pitch: 0.0, yaw: 0.3 };
    let part = mount.isometry() * Pose { x: 0.6, y: 0.0, z: 0.1, roll: 0.0, pitch: 0.0, yaw: FRAC_PI_2 }.isometry();
    let (roll, pitch, yaw) = part.rotation.euler_angles();
    let t = part.translation.vector;
    let arm = PlanSettings {
        robot: std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("parts/robots/ur5e.urdf"),
        mount,
        tool: ToolKeys { link: "flange".into(), offset: Pose { z: 0.05, ..Pose::IDENTITY }, ..ToolKeys::default() },
        pose: Pose { x: t.x, y: t.y, z: t.z, roll, pitch, yaw },
        raster: Some("96x76".parse().unwrap()),
        overscan: 8,
        // The sample clamp stands where the FR3 turns, not this arm.
        fixtures: Vec::new(),
        ..PlanSettings::sample()
    };
    let plan = Plan::new(arm, &Silent).unwrap();
    assert_eq!(plan.chain.dofs(), 6);
    let (problem, _) = build_problem::<6>(&plan, &Weights::default()).unwrap();
    let errors = |q: &[f64]| position_errors_mm(&problem, q);
    for backend in [Backend::Spike, Backend::Direct, Backend::Pcg] {
        let cpu = solve_plan(&plan, &settings(backend, DeviceChoice::Cpu, 32), &Silent).unwrap();
        let gpu = solve_plan(&plan, &settings(backend, DeviceChoice::Gpu, 32), &Silent).unwrap();
        assert!(gpu.gpu.is_some(), "{backend} did not run on the GPU");
        assert!(cpu.verdict.tracking.ok, "{backend}: the CPU solve does not track: {:?}", cpu.verdict.tracking);
        let rel = (gpu.final_cost - cpu.final_cost).abs() / cpu.final_cost;
        assert!(rel <= 1e-3, "{backend}: final cost {} vs cpu {} ({rel:e})", gpu.final_cost, cpu.final_cost);
        let diff = max_abs_diff(&errors(&gpu.q), &errors(&cpu.q));
        assert!(diff <= 0.01, "{backend}: position errors differ by up to {diff} mm");
        assert_eq!(gpu.verdict.tracking.outside, cpu.verdict.tracking.outside, "{backend}");
        println!(
            "    {backend}: final cost {:.6e} (cpu {:.6e}, rel {rel:.1e}), position-error difference {diff:.1e} mm",
            gpu.final_cost, cpu.final_cost
        );
    }
}

/// spike and direct on the device give the same LM trace as each other and
/// as the CPU, iteration by iteration (f64: to rounding). Without the
/// clearance terms: which field sample is a pair's closest changes with the
/// last bit of q, so with the clamp two exact solvers' traces part by
/// themselves (on the CPU, spike against direct: 4.4e-6 at iteration 1 with
/// it, 1.4e-13 without); the sample tests cover the clearance on the device.
fn spike_and_direct_traces_agree_with_each_other_and_the_cpu() {
    let mut smooth = PlanSettings { raster: Some("24x16".parse().unwrap()), overscan: 4, ..PlanSettings::sample() };
    smooth.collision.mode = engrave::config::CollisionMode::Off;
    let plan = Plan::new(smooth, &Silent).unwrap();
    let trace = |backend, device| -> Vec<f64> {
        let s = solve_plan(&plan, &settings(backend, device, 12), &Silent).unwrap();
        s.lm.cost_trace.iter().map(|c| c[0]).collect()
    };
    let cpu = trace(Backend::Direct, DeviceChoice::Cpu);
    let direct = trace(Backend::Direct, DeviceChoice::Gpu);
    let spike = trace(Backend::Spike, DeviceChoice::Gpu);
    for (i, ((c, d), s)) in cpu.iter().zip(&direct).zip(&spike).enumerate() {
        assert!((d - s).abs() <= 1e-9 * d.abs(), "iteration {i}: direct {d} vs spike {s}");
        assert!((c - d).abs() <= 1e-8 * c.abs(), "iteration {i}: cpu {c} vs gpu {d}");
    }
    // pcg's steps are inexact and capped (100 CG steps): the CPU and the
    // device both stop at a relative residual of 1e-6, but their sums run in
    // different orders, so steps are accepted or rejected differently and
    // the traces part (seen on an H100: 6e-3 apart at iteration 7, final
    // costs 2.6% apart after 12 iterations on this small, far from converged
    // problem; at 288x228 the two pcg solves end 3e-13 apart). Here the
    // device's must more than halve the cost and end within 5% of the CPU's.
    let (cpu_pcg, gpu_pcg) = (trace(Backend::Pcg, DeviceChoice::Cpu), trace(Backend::Pcg, DeviceChoice::Gpu));
    let (c, g) = (cpu_pcg.last().unwrap(), gpu_pcg.last().unwrap());
    assert!(gpu_pcg[0] > 2.0 * g, "gpu pcg barely descends: {gpu_pcg:?}");
    assert!((c - g).abs() <= 0.05 * c.abs(), "pcg final cost: cpu {c} vs gpu {g}");
    // With room to converge (2000 CG steps) both pcg solves are near exact
    // and follow each other iteration by iteration (on the CPU: within 5e-4
    // of direct's trace).
    let converged = |device| -> Vec<f64> {
        let mut s = settings(Backend::Pcg, device, 12);
        s.pcg.max_iterations = 2000;
        solve_plan(&plan, &s, &Silent).unwrap().lm.cost_trace.iter().map(|c| c[0]).collect()
    };
    let (cpu_pcg, gpu_pcg) = (converged(DeviceChoice::Cpu), converged(DeviceChoice::Gpu));
    for (i, (c, g)) in cpu_pcg.iter().zip(&gpu_pcg).enumerate() {
        assert!((c - g).abs() <= 1e-3 * c.abs(), "pcg with 2000 CG steps, iteration {i}: cpu {c} vs gpu {g}");
    }
}

/// A batch of windows solves like each window alone.
fn a_batch_solves_like_its_members() {
    let plan = plan("48x38", 4);
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let q = solve::initialize(&problem, plan.toolpath.map, &rest);
    let s = settings(Backend::Spike, DeviceChoice::Gpu, 10);
    let (batch, q0) = windows(&problem, &q, 300, 3).unwrap();
    let together = on_gpu(&batch, q0, &s);
    let span = problem.frames() - 300;
    for b in 0..3 {
        let start = b * span / 2;
        let single = problem.with_targets(problem.targets.windows(&[start], 300));
        let report = on_gpu(&single, q[start * 7..(start + 300) * 7].to_vec(), &s);
        let (x, y) = (together.final_cost()[b], report.final_cost()[0]);
        assert!((x - y).abs() <= 1e-9 * y, "trajectory {b}: batch {x} vs alone {y}");
    }
}

/// pcg on short trajectories (one thread block each: cg_fused) with room
/// to converge follows the exact direct solve of the same batch (1e-6);
/// with the default cap (100 CG steps) its inexact steps part from
/// direct's path (H100: up to 4.9e-3 above it after 10 LM iterations, 8.8e-2
/// since an accepted shortened step raises the damping): at most 0.15 above.
fn pcg_on_short_trajectories_follows_direct() {
    let plan = plan("48x38", 4);
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let q = solve::initialize(&problem, plan.toolpath.map, &rest);
    let (batch, q0) = windows(&problem, &q, 120, 3).unwrap();
    let run = |backend, converge: bool| {
        let mut s = settings(backend, DeviceChoice::Gpu, 10);
        if converge {
            s.pcg.max_iterations = 2000;
            s.pcg.tolerance = 1e-10;
        }
        on_gpu(&batch, q0.clone(), &s).final_cost().to_vec()
    };
    let direct = run(Backend::Direct, false);
    for (converge, tolerance) in [(true, 1e-6), (false, 0.15)] {
        let pcg = run(Backend::Pcg, converge);
        for (b, (p, d)) in pcg.iter().zip(&direct).enumerate() {
            println!("    trajectory {b}, converged {converge}: pcg {p:.9e}, direct {d:.9e}");
        }
        for (b, (p, d)) in pcg.iter().zip(&direct).enumerate() {
            let off = if converge { (p - d).abs() } else { p - d };
            assert!(off <= tolerance * d, "trajectory {b} (converged {converge}): pcg {p} vs direct {d}");
        }
    }
}

/// A solve on another thread than the one that opened the device (repose
/// re-solves run on the thread pool) gives the same result.
fn a_solve_on_another_thread_matches() {
    let plan = plan("32x24", 2);
    let s = settings(Backend::Spike, DeviceChoice::Gpu, 6);
    let here = solve_plan(&plan, &s, &Silent).unwrap();
    let there = std::thread::scope(|scope| scope.spawn(|| solve_plan(&plan, &s, &Silent)).join().unwrap()).unwrap();
    assert!(there.gpu.is_some(), "the second thread's solve did not run on the GPU");
    assert_eq!(here.final_cost, there.final_cost);
}

/// The per-frame baseline on the device walks the frames like the CPU one.
fn the_per_frame_baseline_matches_the_cpu() {
    let plan = plan("32x24", 2);
    let cpu = solve_plan(&plan, &settings(Backend::Perframe, DeviceChoice::Cpu, 0), &Silent).unwrap();
    let gpu = solve_plan(&plan, &settings(Backend::Perframe, DeviceChoice::Gpu, 0), &Silent).unwrap();
    let diff = max_abs_diff(&cpu.q, &gpu.q);
    assert!(diff <= 1e-6, "joint positions differ by {diff}");
    assert!((cpu.final_cost - gpu.final_cost).abs() <= 1e-6 * cpu.final_cost);
}

/// A second registry on the same cache directory loads the module instead
/// of compiling it.
fn the_second_compile_comes_from_the_cache() {
    let problem_plan = plan("8x6", 1);
    let s = settings(Backend::Spike, DeviceChoice::Gpu, 1);
    let first = solve_plan(&problem_plan, &s, &Silent).unwrap();
    let fresh = engrave::solve::gpu::Gpu::open().unwrap();
    let (problem, rest) = build_problem::<7>(&problem_plan, &Weights::default()).unwrap();
    let q0 = solve::initialize(&problem, problem_plan.toolpath.map, &rest);
    let solve = engrave::solve::gpu::DeviceSolve::new(&fresh, &problem, &q0, gpu_settings(&s)).unwrap();
    let stats = fresh.compile_stats(solve.spec()).unwrap();
    println!(
        "    first: {:.3} s (from cache: {}), second: {:.3} s (from cache: {})",
        first.gpu.as_ref().unwrap().compile_s,
        first.gpu.as_ref().unwrap().compile_from_cache,
        stats.seconds,
        stats.from_cache
    );
    assert!(stats.from_cache || engrave::solve::gpu::cache_dir().is_none(), "the module was compiled twice");
}

/// With a tolerance the device replays its graph in chunks and the host stops
/// after the chunk in which it converged: the same iteration count, stop and
/// final cost as the CPU, and timed replays (the whole chunked solve each) run.
fn a_tolerance_ends_the_replay_where_the_cpu_stops() {
    let mut settings = PlanSettings { raster: Some("288x228".parse().unwrap()), ..PlanSettings::sample() };
    settings.collision.mode = engrave::config::CollisionMode::Off;
    let plan = Plan::new(settings, &Silent).unwrap();
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let q0 = solve::initialize(&problem, plan.toolpath.map, &rest);
    let lm = LmSettings { iterations: 12, tolerance: Some(1e-4), ..LmSettings::default() };
    let s = SolveSettings { backend: Backend::Spike, lm, ..SolveSettings::default() };
    let mut cpu_solver = Solver::Cpu(Box::new(solve::Spike::new(None)));
    let cpu = solve::solve(&problem, Start::Joints(q0.clone()), &mut cpu_solver, &lm, &Silent).unwrap();
    let replays = Some(solve::Replays { warmups: 1, repeats: 3 });
    let mut gpu_solver = Solver::Gpu { gpu: pipeline::gpu().unwrap(), settings: gpu_settings(&s), replays, kept: None };
    let gpu = solve::solve(&problem, Start::Joints(q0), &mut gpu_solver, &lm, &Silent).unwrap();
    assert_eq!(cpu.lm.stop, solve::Stop::Converged);
    assert!(cpu.lm.iterations < 12, "the CPU did not converge: {} iterations", cpu.lm.iterations);
    assert_eq!((gpu.lm.iterations, gpu.lm.stop), (cpu.lm.iterations, cpu.lm.stop));
    let rel = (gpu.final_cost[0] - cpu.final_cost[0]).abs() / cpu.final_cost[0];
    assert!(rel <= 1e-9, "final cost {} vs cpu {} ({rel:e})", gpu.final_cost[0], cpu.final_cost[0]);
    let run = gpu.gpu.expect("ran on the GPU");
    assert_eq!(run.steady_samples_s.len(), 3);
    println!(
        "    converged in {} iterations on both; final cost rel {rel:.1e}; steady {:.2} ms",
        gpu.lm.iterations,
        1e3 * run.steady_s.unwrap()
    );
}

/// A device solve kept between solves (repose) and pointed at a moved part
/// solves it as a fresh one does: the same iterations, cost and joints.
fn a_kept_solve_reloaded_for_a_moved_part_matches_a_fresh_one() {
    let first = plan("96x76", 1);
    let mut s = settings(Backend::Spike, DeviceChoice::Gpu, 32);
    s.lm.tolerance = Some(1e-4);
    let kept = KeptSolve::default();
    let from = SolveFrom { kept: Some(&kept), ..SolveFrom::default() };
    let at_first = solve_plan_from(&first, &s, from, &Silent).unwrap();
    assert!(!at_first.gpu.as_ref().unwrap().reused);
    let pose = engrave::part::Pose { x: first.settings.pose.x + 0.005, ..first.settings.pose };
    let moved = first.reposed(pose).unwrap();
    let reloaded = solve_plan_from(&moved, &s, from, &Silent).unwrap();
    let fresh = solve_plan(&moved, &s, &Silent).unwrap();
    assert!(reloaded.gpu.as_ref().unwrap().reused, "the kept solve was set up again");
    assert!(!fresh.gpu.as_ref().unwrap().reused);
    let gap = (reloaded.final_cost - fresh.final_cost).abs() / fresh.final_cost;
    let q_gap = max_abs_diff(&reloaded.q, &fresh.q);
    println!(
        "    iterations {} / {}, final cost {:.9e} / {:.9e} (rel {gap:.1e}), joints {q_gap:.1e} rad apart",
        reloaded.lm.iterations, fresh.lm.iterations, reloaded.final_cost, fresh.final_cost
    );
    assert_eq!(reloaded.lm.iterations, fresh.lm.iterations);
    assert!(gap <= 1e-12 && q_gap <= 1e-9, "reloaded {gap:.1e} / {q_gap:.1e} from the fresh solve");
    assert!((reloaded.final_cost - at_first.final_cost).abs() > 1e-9 * fresh.final_cost, "the move changed nothing");
}

/// The verdict's clearance measured on the card (the `approaches` kernel at
/// the solution, no pass on the CPU) against the CPU's pass over the same
/// joints: the sample at 288x228 with its clamp, converged.
fn the_device_clearance_verdict_matches_the_cpus() {
    let plan = plan("288x228", 16);
    let s = SolveSettings { backend: Backend::Spike, device: DeviceChoice::Gpu, ..SolveSettings::default() };
    let gpu = solve_plan(&plan, &s, &Silent).unwrap();
    let run = gpu.gpu.as_ref().expect("ran on the GPU");
    assert!(run.approaches_s.is_some(), "the device did not measure the approaches");
    let (problem, _) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let clearance = problem.clearance.as_deref().unwrap();
    let cpu = pipeline::ClearanceVerdict::of(&problem.kin, clearance, &gpu.q, &plan.toolpath.map);
    let device = gpu.verdict.clearance.as_ref().unwrap();
    let gap = max_abs_diff(&device.per_frame, &cpu.per_frame);
    println!(
        "    device: {} (measured in {:.1} ms); cpu: {}; per-frame map gap {gap:.1e} m",
        device.line(),
        1e3 * run.approaches_s.unwrap(),
        cpu.line()
    );
    assert!(gap <= 1e-9, "the maps differ by {gap:e} m");
    assert!((device.min_m - cpu.min_m).abs() <= 1e-9 && (device.inside_m - cpu.inside_m).abs() <= 1e-9);
    assert_eq!((&device.pair, &device.inside_pair), (&cpu.pair, &cpu.inside_pair));
    assert_eq!((device.frames_colliding, device.frames), (cpu.frames_colliding, cpu.frames));
    let below = device.frames_below_margin.abs_diff(cpu.frames_below_margin);
    assert!(
        below <= 2,
        "frames inside a margin: {} on the card, {} on the CPU",
        device.frames_below_margin,
        cpu.frames_below_margin
    );
}

fn main() {
    let tests: [(&str, fn()); 13] = [
        ("the_device_clearance_verdict_matches_the_cpus", the_device_clearance_verdict_matches_the_cpus),
        ("a_tolerance_ends_the_replay_where_the_cpu_stops", a_tolerance_ends_the_replay_where_the_cpu_stops),
        ("random_bands_match_the_cpu_oracle", random_bands_match_the_cpu_oracle),
        ("a_non_positive_pivot_names_the_same_frame_as_the_cpu", a_non_positive_pivot_names_the_same_frame_as_the_cpu),
        (
            "spike_and_direct_traces_agree_with_each_other_and_the_cpu",
            spike_and_direct_traces_agree_with_each_other_and_the_cpu,
        ),
        ("a_batch_solves_like_its_members", a_batch_solves_like_its_members),
        ("pcg_on_short_trajectories_follows_direct", pcg_on_short_trajectories_follows_direct),
        ("a_solve_on_another_thread_matches", a_solve_on_another_thread_matches),
        ("the_per_frame_baseline_matches_the_cpu", the_per_frame_baseline_matches_the_cpu),
        ("the_second_compile_comes_from_the_cache", the_second_compile_comes_from_the_cache),
        (
            "a_six_joint_arm_with_a_tool_and_a_mount_matches_the_cpu",
            a_six_joint_arm_with_a_tool_and_a_mount_matches_the_cpu,
        ),
        ("the_sample_matches_the_cpu_at_288x228", the_sample_matches_the_cpu_at_288x228),
        (
            "a_kept_solve_reloaded_for_a_moved_part_matches_a_fresh_one",
            a_kept_solve_reloaded_for_a_moved_part_matches_a_fresh_one,
        ),
    ];
    let filter: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    let selected: Vec<_> = tests
        .iter()
        .filter(|(name, _)| filter.is_empty() || filter.iter().any(|f| name.contains(f.as_str())))
        .collect();
    if let Err(why) = pipeline::gpu() {
        for (name, _) in &selected {
            println!("test {name} ... skipped: {why}");
        }
        println!("\ngpu tests: 0 passed, 0 failed, {} skipped (no CUDA device)", selected.len());
        return;
    }
    let gpu = pipeline::gpu().unwrap();
    println!("device: {} ({})", gpu.name(), gpu.arch());
    let (mut passed, mut failed) = (0, Vec::new());
    for (name, test) in &selected {
        let start = std::time::Instant::now();
        match catch_unwind(AssertUnwindSafe(test)) {
            Ok(()) => {
                passed += 1;
                println!("test {name} ... ok ({:.1} s)", start.elapsed().as_secs_f64());
            }
            Err(_) => {
                failed.push(*name);
                println!("test {name} ... FAILED");
            }
        }
    }
    println!("\ngpu tests on {}: {passed} passed, {} failed, 0 skipped", gpu.name(), failed.len());
    if !failed.is_empty() {
        println!("failed: {}", failed.join(", "));
        std::process::exit(1);
    }
}
