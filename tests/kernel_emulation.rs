//! The segment kernels (kernels/segments.cu) run on the CPU: a small C++
//! emulation of the CUDA features they use (tests/emulate/rt.h: a thread per
//! CUDA thread, __syncwarp as a team barrier, shuffles through shared slots)
//! solves random composed bands (per-frame blocks, velocity steps, pins,
//! stencils, damping) through every level of the spike recursion, against a
//! dense Cholesky of the same matrix (tests/emulate/driver.cpp). It catches
//! indexing and synchronization mistakes where there is no GPU; it needs a
//! C++20 compiler ($CXX, else c++) and reports itself skipped without one.

use std::path::Path;
use std::process::Command;

use engrave::solve::gpu::Spec;

fn emulate(cxx: &str, dir: &Path, spec: Spec) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let read = |p: &str| std::fs::read_to_string(root.join(p)).unwrap();
    let source = format!(
        "#include \"{}\"\n{}{}\n{}\n{}",
        root.join("tests/emulate/rt.h").display(),
        spec.prelude(),
        read("kernels/common.cuh"),
        read("kernels/segments.cu").replace("extern \"C\" ", ""),
        read("tests/emulate/driver.cpp")
    );
    let precision = if spec.single { "f32" } else { "f64" };
    let name = format!("segments_{}_{}_{}_{precision}", spec.dofs, spec.frames_per_block, spec.stencils);
    let (cpp, exe) = (dir.join(format!("{name}.cpp")), dir.join(&name));
    std::fs::write(&cpp, source).unwrap();
    let built = Command::new(cxx).args(["-std=c++20", "-O1", "-pthread", "-o"]).arg(&exe).arg(&cpp).output().unwrap();
    assert!(built.status.success(), "{name}: {}", String::from_utf8_lossy(&built.stderr));
    let ran = Command::new(&exe).output().unwrap();
    let out = String::from_utf8_lossy(&ran.stdout);
    println!("{name}:\n{out}");
    assert!(ran.status.success(), "{name}: the emulated solve does not match the dense oracle\n{out}");
}

#[test]
fn segment_kernels_solve_random_bands_like_a_dense_cholesky() {
    let cxx = std::env::var("CXX").unwrap_or_else(|_| "c++".into());
    if Command::new(&cxx).arg("--version").output().is_err() {
        println!("skipped: no C++ compiler ({cxx})");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    // Teams of 8 and 16; velocity + acceleration, and up to jerk; f64 and f32.
    for (dofs, frames_per_block, stencils, single) in
        [(3, 2, 2, false), (3, 3, 3, false), (7, 2, 2, false), (3, 2, 2, true)]
    {
        emulate(&cxx, dir.path(), Spec { dofs, frames_per_block, stencils, single });
    }
}
