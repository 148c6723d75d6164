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

/// The C++ compiler, when it has C++20 threads and barriers (what the emulation needs).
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
        println!("\nkernel emulation: 0 passed, 0 failed, 1 skipped");
        return;
    };
    // Teams of 8, 16 and 32; velocity + acceleration, and up to jerk; f64 and f32.
    for (dofs, frames_per_block, stencils, single) in
        [(3, 2, 2, false), (3, 3, 3, false), (7, 2, 2, false), (7, 3, 3, false), (3, 2, 2, true)]
    {
        emulate(&cxx, dir.path(), Spec { dofs, frames_per_block, stencils, single });
    }
    println!("test {name} ... ok");
    println!("\nkernel emulation: 1 passed, 0 failed, 0 skipped");
}
