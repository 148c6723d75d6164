//! The segment kernels (kernels/segments.cu) run on the CPU: a small C++
//! emulation of the CUDA features they use (tests/emulate/rt.h: a thread per
//! CUDA thread, __syncwarp as a team barrier, shuffles through shared slots)
//! solves random composed bands (per-frame blocks, velocity steps, pins,
//! stencils, damping) through every level of the spike recursion, against a
//! dense Cholesky of the same matrix (tests/emulate/driver.cpp); and
//! frame_systems and evaluate (kernels/lm.cu) assemble the sample's
//! gradient, diag(H), band and cost like the CPU, collision clearance
//! included (the clearance term itself bit for bit, in a cell where every
//! kind of pair is active), and pcg (kernels/pcg.cu, fused and per step)
//! solves its damped system like the CPU's direct solve
//! (tests/emulate/lm_driver.cpp); and the LM's decisions (accept, the
//! shorter steps of backtrack, converge_check's stops, apply_step) follow the
//! CPU driver's rule on a scripted iteration (tests/emulate/decide_driver.cpp).
//! It catches indexing and synchronization
//! mistakes where there is no GPU; it needs a C++20 compiler ($CXX, else
//! c++) and reports itself skipped without one.

use std::path::Path;
use std::process::Command;

use engrave::band::BlockTridiagonal;
use engrave::config::{FixtureKeys, FixtureKind};
use engrave::part::{Pose, Shape, Units};
use engrave::pipeline::{Plan, PlanSettings, build_problem};
use engrave::problem::{FrameApproach, Other, Problem, Weights};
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

/// What tests/emulate/lm_driver.cpp computes for one problem.
struct Emulated {
    g: Vec<f64>,
    h_diag: Vec<f64>,
    diag: Vec<f64>,
    lower: Vec<f64>,
    cost: Vec<f64>,
    /// Clearance pairs the device visits below their margins, over all frames.
    visited: f64,
    /// The clearance term alone per frame: cost, block (lower-packed), gradient.
    clearance: [Vec<f64>; 3],
    /// The verdict's approaches per frame (the `approaches` kernel).
    approaches: Vec<FrameApproach>,
    /// pcg's solutions (cg_fused, cg_* steps, cg_fused warm) and the warm start's steps.
    pcg: Option<[Vec<f64>; 4]>,
}

/// Runs the lm / pcg driver `exe` on `problem` at `q` (one trajectory),
/// with the problem's clearance records and distance fields.
fn run_driver(exe: &Path, dir: &Path, problem: &Problem<7>, q: &[f64], lambda: f64, pcg: bool) -> Emulated {
    let t = &problem.targets;
    let mut input = Vec::new();
    let mut put = |bytes: &[u8], count: usize| {
        input.extend_from_slice(&(count as u64).to_ne_bytes());
        input.extend_from_slice(bytes);
    };
    let f64s = |v: &[f64]| v.iter().flat_map(|x| x.to_ne_bytes()).collect::<Vec<u8>>();
    let params = engrave::solve::gpu::kernel_params_bytes(problem);
    put(&params, params.len());
    let pos: Vec<f64> = t.position.iter().flat_map(|p| p.coords.iter().copied()).collect();
    let axis: Vec<f64> = t.axis.iter().flat_map(|a| a.iter().copied()).collect();
    for v in [&pos, &axis, &t.w_position, &t.w_axis] {
        put(&f64s(v), v.len());
    }
    let pinned: Vec<u8> = problem.pinned.iter().map(|&p| p as u8).collect();
    put(&pinned, pinned.len());
    put(&f64s(q), q.len());
    match engrave::solve::gpu::kernel_clearance_bytes(problem) {
        Some(c) => {
            for records in [&c.capsules, &c.obstacles, &c.pairs] {
                put(records, records.len());
            }
            let fields: Vec<u8> = c.obstacle_field.iter().flat_map(|i| i.to_ne_bytes()).collect();
            put(&fields, c.obstacle_field.len());
            put(&vec![0; c.fields.len()], c.fields.len());
            for values in &c.fields {
                put(&f64s(values), values.len());
            }
        }
        None => (0..5).for_each(|_| put(&[], 0)),
    }
    let (input_path, output_path) = (dir.join("lm_pcg.in"), dir.join("lm_pcg.out"));
    std::fs::write(&input_path, input).unwrap();
    let mode = if pcg { "pcg" } else { "systems" };
    let ran = Command::new(exe).arg(&input_path).arg(&output_path).arg(lambda.to_string()).arg(mode).output().unwrap();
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
    let (g, h_diag, diag, lower, cost, visited) = (take(), take(), take(), take(), take(), take()[0]);
    let clearance = [take(), take(), take()];
    let index = |v: f64| (v >= 0.0).then_some(v as usize);
    let approaches = take()
        .chunks_exact(5)
        .map(|a| FrameApproach { min: a[0], inside: a[1], map: a[2], pair: index(a[3]), inside_pair: index(a[4]) })
        .collect();
    let pcg = pcg.then(|| [take(), take(), take(), take()]);
    Emulated { g, h_diag, diag, lower, cost, visited, clearance, approaches, pcg }
}

/// The CPU's band, gradient, diag(H) and cost of `problem` at `q`.
fn cpu_system(problem: &Problem<7>, q: &[f64]) -> (BlockTridiagonal, Vec<f64>, Vec<f64>, Vec<f64>) {
    let mut band = problem.band();
    let (mut g, mut h) = (vec![0.0; band.dim()], vec![0.0; band.dim()]);
    problem.assemble(q, &mut band, &mut g, &mut h);
    let mut cost = vec![0.0];
    problem.cost(q, &mut cost);
    (band, g, h, cost)
}

/// The emulated gradient, diag(H), band and cost against the CPU's: the
/// largest gap over the largest |cpu| entry, per quantity.
fn system_gaps(
    emulated: &Emulated,
    cpu: &(BlockTridiagonal, Vec<f64>, Vec<f64>, Vec<f64>),
) -> [(&'static str, f64); 5] {
    let (band, g, h, cost) = cpu;
    [
        ("gradient", relative_gap(&emulated.g, g)),
        ("diag(H)", relative_gap(&emulated.h_diag, h)),
        ("D", relative_gap(&emulated.diag, &band.diag)),
        ("L", relative_gap(&emulated.lower, &band.lower)),
        ("cost (evaluate)", relative_gap(&emulated.cost, cost)),
    ]
}

/// The same objective without its clearance term.
fn without_clearance(problem: &Problem<7>) -> Problem<7> {
    let mut bare = problem.with_targets(problem.targets.clone());
    bare.pinned = problem.pinned.clone();
    bare.clearance = None;
    bare
}

/// Clearance pairs below their margins over the frames of `q`, per kind of
/// pair (self, plane, box, field) and hinge piece (inside the margin, overlap).
fn active_pairs(problem: &Problem<7>, q: &[f64]) -> [[usize; 2]; 4] {
    let mut count = [[0; 2]; 4];
    let Some(c) = problem.clearance.as_deref() else { return count };
    for qt in q.chunks(7) {
        let (_, body) = problem.kin.body_state(&nalgebra::SVector::from_column_slice(qt));
        c.visit::<7, false>(
            &body,
            |p| p.margin,
            |s| {
                let kind = match c.pairs[s.pair].other {
                    Other::Capsule(_) => 0,
                    Other::Obstacle(o) => match c.obstacles[o].shape {
                        Shape::Plane { .. } => 1,
                        Shape::Box { .. } => 2,
                        Shape::Field { .. } => 3,
                    },
                };
                count[kind][(s.clearance < 0.0) as usize] += 1;
            },
        );
    }
    count
}

/// The largest |a - b| over |b|, entry by entry (entries below 1e-12 of
/// the largest |b| measured against that).
fn entrywise_gap(a: &[f64], b: &[f64]) -> f64 {
    let floor = 1e-12 * b.iter().fold(0.0f64, |s, v| s.max(v.abs())).max(1e-300);
    a.iter().zip(b).fold(0.0f64, |s, (x, y)| s.max((x - y).abs() / y.abs().max(floor)))
}

/// frame_systems, evaluate and pcg (fused and per step) on the sample
/// (12x8: one thread block holds it; the default smoothing and the sample
/// cell's clearance, some joints pushed past their limits and velocities
/// beyond theirs so that every term is active) against the CPU's assembly,
/// cost and direct solve of the same problem.
/// Returns the driver, built for the sample's specialization.
fn lm_and_pcg_kernels_match_the_cpu(cxx: &str, dir: &Path) -> (std::path::PathBuf, Spec) {
    let settings = PlanSettings { raster: Some("12x8".parse().unwrap()), overscan: 2, ..PlanSettings::sample() };
    let plan = Plan::new(settings, &Silent).unwrap();
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    let spec = spec_of(&problem);
    let exe = build(cxx, dir, spec, &["kernels/lm.cu", "kernels/pcg.cu"], "tests/emulate/lm_driver.cpp", "lm_pcg");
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
    let lambda = 1e-3;
    let emulated = run_driver(&exe, dir, &problem, &q, lambda, true);
    let cpu = cpu_system(&problem, &q);
    for (what, gap) in system_gaps(&emulated, &cpu) {
        println!("lm kernels, {what}: max gap / max |cpu| = {gap:.2e}");
        assert!(gap <= 1e-10, "lm kernels: {what} differs from the CPU's by {gap:e} of its largest entry");
    }
    let (band, cpu_g) = (&cpu.0, &cpu.1);
    let [fused, steps, warm, warm_steps] = emulated.pcg.unwrap();
    // pcg's answers: their true residuals in the CPU's band, and the CPU's direct solve.
    let rhs: Vec<f64> = cpu_g.iter().map(|v| -v).collect();
    let mut exact = vec![0.0; rhs.len()];
    Direct::default().solve(&mut band.clone(), &[lambda], &rhs, &mut exact).unwrap();
    let norm = |v: &[f64]| v.iter().map(|a| a * a).sum::<f64>().sqrt();
    assert_eq!(warm_steps, [0.0], "pcg warm from half the answer: its scaled start is the answer, no step needed");
    for (kernels, x) in [("cg_fused", &fused), ("cg_* steps", &steps), ("cg_fused, warm", &warm)] {
        let relative = norm(&damped_residual(band, lambda, x, &rhs)) / norm(&rhs);
        let gap = relative_gap(x, &exact);
        println!(
            "pcg ({kernels}): residual / |rhs| = {relative:.2e}, max gap to the direct solve / max |x| = {gap:.2e}"
        );
        assert!(relative <= 1e-9, "pcg ({kernels}): residual {relative:e} of the right-hand side");
        assert!(gap <= 1e-6, "pcg ({kernels}): differs from the direct solve by {gap:e} of its largest entry");
    }
    (exe, spec)
}

fn spec_of(problem: &Problem<7>) -> Spec {
    Spec { dofs: 7, frames_per_block: problem.k, stencils: problem.stencils.len(), single: false }
}

/// frame_systems and evaluate with the clearance objective busy: the
/// sample at 48x36 (with overscan) in a cell of a floor plane and boxes
/// where the arm passes, and the part's distance field, from a perturbed
/// start, so that every kind of pair (self, plane, box, field) is below its
/// margin in many frames, on both pieces of the hinge. The device visits
/// the same pairs as the CPU; the emulated gradient, diag(H), band and cost
/// match the CPU's, and the clearance term alone (per frame: its cost,
/// block and gradient) entry by entry; without the term, the kernels
/// visit nothing.
fn clearance_kernels_match_the_cpu(exe: &Path, spec: Spec, dir: &Path) {
    let mut settings = PlanSettings { raster: Some("48x36".parse().unwrap()), overscan: 4, ..PlanSettings::sample() };
    settings.collision.floor_z = Some(FLOOR_Z);
    settings.fixtures.extend(BOXES.iter().enumerate().map(|(i, &(size, [x, y, z]))| FixtureKeys {
        name: format!("block {i}"),
        kind: FixtureKind::Box,
        size: Some(size),
        pose: Pose { x, y, z, roll: 0.3 * i as f64, pitch: 0.2, yaw: 0.1 },
        normal: None,
        offset: None,
        file: None,
        units: Units::M,
    }));
    let plan = Plan::new(settings, &Silent).unwrap();
    let (problem, rest) = build_problem::<7>(&plan, &Weights::default()).unwrap();
    assert_eq!(spec_of(&problem), spec, "the driver's specialization");
    let mut q = solve::initialize(&problem, plan.toolpath.map, &rest);
    for (f, frame) in q.chunks_mut(7).enumerate() {
        // A slow sweep of the elbow and wrist folds the arm towards itself and the cell.
        let phase = f as f64 * 0.013;
        frame[1] += PERTURB[0] * phase.sin();
        frame[3] += PERTURB[1] * (1.7 * phase).sin();
        frame[5] += PERTURB[2] * (0.9 * phase).cos();
    }
    let active = active_pairs(&problem, &q);
    let total: usize = active.iter().flatten().sum();
    println!(
        "clearance: {} pairs per frame, {} frames; active (inside the margin / overlapping): self {:?}, plane {:?}, box {:?}, field {:?}; {total} in all",
        problem.clearance.as_ref().unwrap().pairs.len(),
        problem.frames(),
        active[0],
        active[1],
        active[2],
        active[3]
    );
    let emulated = run_driver(exe, dir, &problem, &q, 1e-3, false);
    assert_eq!(emulated.visited, total as f64, "the device visits other pairs than the CPU");
    assert!(total >= 500, "only {total} active pair evaluations: the comparison would prove little");
    for (kind, count) in ["self", "plane", "box", "field"].iter().zip(active) {
        assert!(count[0] >= 20, "only {} {kind} pairs inside their margin", count[0]);
    }
    let cpu = cpu_system(&problem, &q);
    for (what, gap) in system_gaps(&emulated, &cpu) {
        println!("clearance kernels, {what}: max gap / max |cpu| = {gap:.2e}");
        assert!(gap <= 1e-9, "clearance kernels: {what} differs from the CPU's by {gap:e} of its largest entry");
    }
    // The clearance term alone, frame by frame and entry by entry.
    let c = problem.clearance.as_deref().unwrap();
    let (mut cost, mut h, mut g) = (Vec::new(), Vec::new(), Vec::new());
    for qt in q.chunks(7) {
        let (_, body) = problem.kin.body_state(&nalgebra::SVector::from_column_slice(qt));
        let (mut hf, mut gf) = (nalgebra::SMatrix::<f64, 7, 7>::zeros(), nalgebra::SVector::<f64, 7>::zeros());
        c.add_system(&body, &mut hf, &mut gf);
        cost.push(c.cost(&body).0);
        h.extend((0..7).flat_map(|r| (0..=r).map(move |col| hf[(r, col)])));
        g.extend(gf.iter());
    }
    for (what, emulated, cpu) in [
        ("cost", &emulated.clearance[0], &cost),
        ("block", &emulated.clearance[1], &h),
        ("gradient", &emulated.clearance[2], &g),
    ] {
        let (gap, entries) = (relative_gap(emulated, cpu), entrywise_gap(emulated, cpu));
        let nonzero = cpu.iter().filter(|v| **v != 0.0).count();
        println!(
            "clearance term, {what}: {nonzero} nonzero entries, max gap / max |cpu| = {gap:.2e}, entry by entry {entries:.2e}"
        );
        assert!(entries <= 1e-9, "clearance term, {what}: differs from the CPU's by {entries:e} of an entry");
    }
    // The verdict's approaches: the same pairs, the same values.
    let cpu_approaches = c.approaches(&problem.kin, &q);
    let inside = cpu_approaches.iter().filter(|a| a.inside_pair.is_some()).count();
    let within = cpu_approaches.iter().filter(|a| a.pair.is_some()).count();
    println!("approaches: {within} of {} frames with a pair within the cap, {inside} inside a margin", q.len() / 7);
    assert!(inside >= 20 && within >= 20, "too few frames near anything: the comparison would prove little");
    for (f, (device, cpu)) in emulated.approaches.iter().zip(&cpu_approaches).enumerate() {
        assert_eq!((device.pair, device.inside_pair), (cpu.pair, cpu.inside_pair), "approaches of frame {f}");
        for (what, a, b) in
            [("min", device.min, cpu.min), ("inside", device.inside, cpu.inside), ("map", device.map, cpu.map)]
        {
            assert!((a - b).abs() <= 1e-12, "approaches of frame {f}: {what} {a} on the device, {b} on the CPU");
        }
    }
    assert_eq!(emulated.approaches.len(), cpu_approaches.len());
    // Without it, the kernels visit nothing.
    let bare = without_clearance(&problem);
    let emulated_bare = run_driver(exe, dir, &bare, &q, 1e-3, false);
    assert_eq!(emulated_bare.visited, 0.0);
    for (what, gap) in system_gaps(&emulated_bare, &cpu_system(&bare, &q)) {
        assert!(gap <= 1e-10, "without clearance: {what} differs from the CPU's by {gap:e}");
    }
}

/// The test cell: a floor and two boxes near the arm's path (see
/// clearance_kernels_match_the_cpu), and how far the start is perturbed.
const FLOOR_Z: f64 = 0.0;
const BOXES: [([f64; 3], [f64; 3]); 2] = [([0.1, 0.1, 0.1], [0.3, -0.25, 0.4]), ([0.1, 0.1, 0.1], [0.3, 0.25, 0.5])];
const PERTURB: [f64; 3] = [0.3, 0.5, 0.5];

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
        println!("test clearance_kernels_match_the_cpu ... skipped: no C++20 compiler");
        println!("test lm_decision_kernels_follow_the_rule ... skipped: no C++20 compiler");
        println!("\nkernel emulation: 0 passed, 0 failed, 4 skipped");
        return;
    };
    // Teams of 8, 16 and 32; velocity + acceleration, and up to jerk; f64 and f32.
    for (dofs, frames_per_block, stencils, single) in
        [(3, 2, 2, false), (3, 3, 3, false), (7, 2, 2, false), (7, 3, 3, false), (3, 2, 2, true)]
    {
        emulate(&cxx, dir.path(), Spec { dofs, frames_per_block, stencils, single });
    }
    println!("test {name} ... ok");
    let (exe, spec) = lm_and_pcg_kernels_match_the_cpu(&cxx, dir.path());
    println!("test lm_and_pcg_kernels_match_the_cpu ... ok");
    clearance_kernels_match_the_cpu(&exe, spec, dir.path());
    println!("test clearance_kernels_match_the_cpu ... ok");
    let decide = build(&cxx, dir.path(), spec, &["kernels/lm.cu"], "tests/emulate/decide_driver.cpp", "decide");
    let ran = Command::new(&decide).output().unwrap();
    assert!(
        ran.status.success(),
        "decision kernels: {}{}",
        String::from_utf8_lossy(&ran.stdout),
        String::from_utf8_lossy(&ran.stderr)
    );
    println!("test lm_decision_kernels_follow_the_rule ... ok");
    println!("\nkernel emulation: 4 passed, 0 failed, 0 skipped");
}
