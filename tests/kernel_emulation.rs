//! The segment kernels (kernels/segments.cu) run on the CPU: a small C++
//! emulation of the CUDA features they use (tests/emulate/rt.h: a thread per
//! CUDA thread, __syncwarp as a team barrier, shuffles through shared slots)
//! solves random composed bands (per-frame blocks, velocity steps, pins,
//! stencils, damping) through every level of the spike recursion, against a
//! dense Cholesky of the same matrix (tests/emulate/driver.cpp); and
//! frame_systems and evaluate (kernels/lm.cu) assemble the sample's
//! gradient, diag(H), band and cost like the CPU, and pcg (kernels/pcg.cu,
//! fused and per step) solves its damped system like the CPU's direct solve
//! (tests/emulate/lm_driver.cpp). It catches indexing and synchronization
//! mistakes where there is no GPU; it needs a C++20 compiler ($CXX, else
//! c++) and reports itself skipped without one.

use std::path::Path;
use std::process::Command;

use engrave::band::BlockTridiagonal;
use engrave::pipeline::{Plan, PlanSettings, build_problem};
use engrave::problem::Weights;
use engrave::progress::Silent;
use engrave::solve::{self, Direct, LinearSolver, gpu::Spec};

/// Compiles `modules` (kernels/*.cu) of `spec` with `driver` into `dir/name`.
fn build(cxx: &str, dir: &Path, spec: Spec, modules: &[&str], driver: &str, name: &str) -> std::path::PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let kernels: String = modules.iter().map(|m| read(m).replace("extern \"C\" ", "") + "\n").collect();
    let source = format!(
        "#include \"{}\"\n{}{}\n{}{}",
        root.join("tests/emulate/rt.h").display(),
        spec.prelude(),
        read("kernels/common.cuh"),
        kernels,
        read(driver)
    );
    let (cpp, exe) = (dir.join(format!("{name}.cpp")), dir.join(name));
    std::fs::write(&cpp, source).unwrap();
    let built = Command::new(cxx).args(["-std=c++20", "-O1", "-pthread", "-o"]).arg(&exe).arg(&cpp).output().unwrap();
    assert!(built.status.success(), "{name}: {}", String::from_utf8_lossy(&built.stderr));
    exe
}

fn emulate(cxx: &str, dir: &Path, spec: Spec) {
    let precision = if spec.single { "f32" } else { "f64" };
    let name = format!("segments_{}_{}_{}_{precision}", spec.dofs, spec.frames_per_block, spec.stencils);
    let exe = build(cxx, dir, spec, &["kernels/segments.cu"], "tests/emulate/driver.cpp", &name);
    let ran = Command::new(&exe).output().unwrap();
    let out = String::from_utf8_lossy(&ran.stdout);
    println!("{name}:\n{out}");
    assert!(ran.status.success(), "{name}: the emulated solve does not match the dense oracle\n{out}");
}

/// The C++ compiler, when it has C++20 threads and barriers (what the emulation needs).
/// The largest |a - b| over the largest |b|.
fn relative_gap(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let scale = b.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-300);
    a.iter().zip(b).fold(0.0f64, |s, (x, y)| s.max((x - y).abs())) / scale
}

/// frame_systems, evaluate and pcg (fused and per step) on the sample
/// (12x8: one thread block holds it; the default smoothing, some joints pushed past their limits and
/// velocities beyond theirs so that every term is active) against the CPU's
/// assembly, cost and direct solve of the same problem.
fn lm_and_pcg_kernels_match_the_cpu(cxx: &str, dir: &Path) {
    let settings = PlanSettings { raster: Some("12x8".parse().unwrap()), overscan: 2, ..PlanSettings::sample() };
    let plan = Plan::new(settings, &Silent).unwrap();
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
    for (f, frame) in q.chunks_mut(7).enumerate() {
        // Beyond the limits every 7th frame, fast back-and-forth every 5th.
        if f % 7 == 3 {
            frame[3] = problem.limit_lo[3] - 0.05;
            frame[5] = problem.limit_hi[5] + 0.02;
        }
        if f % 5 == 1 {
            frame[0] += 0.5;
        }
    }
    let spec = Spec { dofs: 7, frames_per_block: problem.k, stencils: problem.stencils.len(), single: false };
    let exe = build(cxx, dir, spec, &["kernels/lm.cu", "kernels/pcg.cu"], "tests/emulate/lm_driver.cpp", "lm_pcg");
    let t = &problem.targets;
    let mut input = Vec::new();
    let mut put = |bytes: &[u8], count: usize| {
        input.extend_from_slice(&(count as u64).to_ne_bytes());
        input.extend_from_slice(bytes);
    };
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_ne_bytes()).collect::<Vec<u8>>();
    let params = engrave::solve::gpu::kernel_params_bytes(&problem);
    put(&params, params.len());
    let pos: Vec<f64> = t.position.iter().flat_map(|p| p.coords.iter().copied()).collect();
    let axis: Vec<f64> = t.axis.iter().flat_map(|a| a.iter().copied()).collect();
    for v in [&pos, &axis, &t.w_position, &t.w_axis] {
        put(&f64s(v), v.len());
    }
    let pinned: Vec<u8> = problem.pinned.iter().map(|&p| p as u8).collect();
    put(&pinned, pinned.len());
    put(&f64s(&q), q.len());
    let (input_path, output_path) = (dir.join("lm_pcg.in"), dir.join("lm_pcg.out"));
    std::fs::write(&input_path, input).unwrap();
    let lambda = 1e-3;
    let ran = Command::new(&exe).arg(&input_path).arg(&output_path).arg(lambda.to_string()).output().unwrap();
    assert!(ran.status.success(), "lm / pcg driver: {}", String::from_utf8_lossy(&ran.stderr));
    print!("{}", String::from_utf8_lossy(&ran.stdout));
    let bytes = std::fs::read(&output_path).unwrap();
    let mut at = 0;
    let mut take = || -> Vec<f64> {
        let n = u64::from_ne_bytes(bytes[at..at + 8].try_into().unwrap()) as usize;
        let v = bytes[at + 8..at + 8 + 8 * n].chunks(8).map(|c| f64::from_ne_bytes(c.try_into().unwrap())).collect();
        at += 8 + 8 * n;
        v
    };
    let (g, h_diag, diag, lower, cost) = (take(), take(), take(), take(), take());
    let (fused, steps, warm, warm_steps) = (take(), take(), take(), take());
    let blocks = problem.frames().div_ceil(problem.k);
    let mut band = BlockTridiagonal::zeros(problem.batch(), blocks, 7, problem.k);
    let (mut cpu_g, mut cpu_h) = (vec![0.0; band.dim()], vec![0.0; band.dim()]);
    problem.assemble(&q, &mut band, &mut cpu_g, &mut cpu_h);
    let mut cpu_cost = vec![0.0];
    problem.cost(&q, &mut cpu_cost);
    for (what, emulated, cpu) in [
        ("gradient", &g, &cpu_g),
        ("diag(H)", &h_diag, &cpu_h),
        ("D", &diag, &band.diag),
        ("L", &lower, &band.lower),
        ("cost (evaluate)", &cost, &cpu_cost),
    ] {
        let gap = relative_gap(emulated, cpu);
        println!("lm kernels, {what}: max gap / max |cpu| = {gap:.2e}");
        assert!(gap <= 1e-10, "lm kernels: {what} differs from the CPU's by {gap:e} of its largest entry");
    }
    // pcg's answers: their true residuals in the CPU's band, and the CPU's direct solve.
    let rhs: Vec<f64> = cpu_g.iter().map(|v| -v).collect();
    let mut exact = vec![0.0; rhs.len()];
    Direct::default().solve(&mut band.clone(), &[lambda], &rhs, &mut exact).unwrap();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert_eq!(warm_steps, [0.0], "pcg warm from half the answer: its scaled start is the answer, no step needed");
    for (kernels, x) in [("cg_fused", &fused), ("cg_* steps", &steps), ("cg_fused, warm", &warm)] {
        let relative = norm(&damped_residual(&band, lambda, x, &rhs)) / norm(&rhs);
        let gap = relative_gap(x, &exact);
        println!(
            "pcg ({kernels}): residual / |rhs| = {relative:.2e}, max gap to the direct solve / max |x| = {gap:.2e}"
        );
        assert!(relative <= 1e-9, "pcg ({kernels}): residual {relative:e} of the right-hand side");
        assert!(gap <= 1e-6, "pcg ({kernels}): differs from the direct solve by {gap:e} of its largest entry");
    }
}

/// rhs - (A + lambda diag(A)) x on trajectory 0 of `band`.
fn damped_residual(band: &BlockTridiagonal, lambda: f64, x: &[f64], rhs: &[f64]) -> Vec<f64> {
    let m = band.m;
    let mut r = rhs.to_vec();
    for i in 0..band.blocks {
        let (d, row) = (&band.diag[band.block_range(0, i)], i * m);
        for c in 0..m {
            for t in 0..m {
                let damp = if t == c { 1.0 + lambda } else { 1.0 };
                r[row + t] -= damp * d[c * m + t] * x[row + c];
                if i > 0 {
                    r[row + t] -= band.lower[band.block_range(0, i - 1)][c * m + t] * x[row - m + c];
                }
                if i + 1 < band.blocks {
                    r[row + t] -= band.lower[band.block_range(0, i)][t * m + c] * x[row + m + c];
                }
            }
        }
    }
    r
}

fn compiler(dir: &Path) -> Option<String> {
    let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    let probe = dir.join("probe.cpp");
    std::fs::write(
        &probe,
        "#include <barrier>\n#include <thread>\nint main() { std::barrier<> b(1); b.arrive_and_wait(); }\n",
    )
    .unwrap();
    let probed = Command::new(&cxx).args(["-std=c++20", "-pthread", "-o"]).arg(dir.join("probe")).arg(&probe).output();
    probed.is_ok_and(|o| o.status.success()).then_some(cxx)
}

// Own harness (as tests/gpu.rs): without a compiler the test says skipped, not ok.
fn main() {
    let name = "segment_kernels_solve_random_bands_like_a_dense_cholesky";
    let dir = tempfile::tempdir().unwrap();
    let Some(cxx) = compiler(dir.path()) else {
        println!("test {name} ... skipped: no C++20 compiler with <barrier> ($CXX, else c++)");
        println!("test lm_and_pcg_kernels_match_the_cpu ... skipped: no C++20 compiler");
        println!("\nkernel emulation: 0 passed, 0 failed, 2 skipped");
        return;
    };
    // Teams of 8, 16 and 32; velocity + acceleration, and up to jerk; f64 and f32.
    for (dofs, frames_per_block, stencils, single) in
        [(3, 2, 2, false), (3, 3, 3, false), (7, 2, 2, false), (7, 3, 3, false), (3, 2, 2, true)]
    {
        emulate(&cxx, dir.path(), Spec { dofs, frames_per_block, stencils, single });
    }
    println!("test {name} ... ok");
    lm_and_pcg_kernels_match_the_cpu(&cxx, dir.path());
    println!("test lm_and_pcg_kernels_match_the_cpu ... ok");
    println!("\nkernel emulation: 2 passed, 0 failed, 0 skipped");
}
