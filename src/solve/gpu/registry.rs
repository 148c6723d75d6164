//! The kernel registry: CUDA C++ sources embedded at build time, compiled
//! by NVRTC for the device's own architecture on first use, one module per
//! specialization, cached on disk so that a second run compiles nothing.

use std::collections::HashMap;
use std::collections::hash_map::Entry;
use std::ffi::{CStr, c_char};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use cudarc::driver::{CudaContext, CudaFunction, CudaModule};
use cudarc::nvrtc::{Ptx, result as nvrtc, sys as nvrtc_sys};

use super::GpuError;
use super::kernels::{Kernel, Module};

const COMMON: &str = include_str!("../../../kernels/common.cuh");

/// What a module is compiled for: the constants the kernels are unrolled on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Spec {
    pub dofs: usize,
    pub frames_per_block: usize,
    pub stencils: usize,
    pub single: bool,
}

/// Threads of the one-block-per-trajectory pcg kernel (cg_fused), and the
/// rows each keeps in registers: trajectories of up to CG_THREADS * CG_ROWS
/// / m blocks are solved by it.
pub const CG_THREADS: usize = 512;
pub const CG_ROWS: usize = 2;

impl Spec {
    pub fn m(&self) -> usize {
        self.dofs * self.frames_per_block
    }

    /// Threads per segment team: a power of two above m (the extra thread
    /// carries the right-hand side).
    pub fn team(&self) -> usize {
        (self.m() + 1).next_power_of_two().max(2)
    }

    /// Threads per thread block of the segment kernels: as many teams as fit
    /// their shared memory (about 10 KB per team of 16, 40 KB per team of 32)
    /// under the 48 KB static limit.
    pub fn threads_per_block(&self) -> usize {
        if self.team() <= 16 { 64 } else { 32 }
    }

    /// The launch bounds of the segment walks (`factor_segments`,
    /// `solve_segments`): latency-bound, they run faster with more teams
    /// resident than the compiler's register choice leaves (measured on the
    /// sample, 7 joints, 2 frames per block, H200: 6 factor blocks per SM,
    /// 168 registers, first level 2.59 -> 2.22 ms; 8 solve blocks, 128
    /// registers, 1.35 -> 1.05 ms; 7 factor blocks spill). Teams of 32 keep
    /// the compiler's choice.
    fn walk_bounds(&self) -> [String; 2] {
        let tpb = self.threads_per_block();
        if self.team() <= 16 {
            [format!("__launch_bounds__({tpb}, 6)"), format!("__launch_bounds__({tpb}, 8)")]
        } else {
            [format!("__launch_bounds__({tpb})"), format!("__launch_bounds__({tpb})")]
        }
    }

    pub fn real_bytes(&self) -> usize {
        if self.single { 4 } else { 8 }
    }

    /// The defines every module is compiled with (also used by the CPU
    /// emulation test of the kernels).
    pub fn prelude(&self) -> String {
        format!(
            "#define NDOF {}\n#define KFR {}\n#define TEAM {}\n#define TPB {}\n#define CG_THREADS {CG_THREADS}\n#define CG_ROWS {CG_ROWS}\n#define REAL {}\n#define NSTENCIL {}\n#define FACTOR_BOUNDS {}\n#define SOLVE_BOUNDS {}\n",
            self.dofs,
            self.frames_per_block,
            self.team(),
            self.threads_per_block(),
            if self.single { "float" } else { "double" },
            self.stencils,
            self.walk_bounds()[0],
            self.walk_bounds()[1]
        )
    }

    fn describe(&self) -> String {
        format!(
            "{} joints, {} frames per block, {} stencils, {}",
            self.dofs,
            self.frames_per_block,
            self.stencils,
            if self.single { "f32" } else { "f64" }
        )
    }
}

/// How the last module was obtained, for the report.
#[derive(Debug, Clone, Copy, Default)]
pub struct CompileStats {
    pub seconds: f64,
    pub from_cache: bool,
}

pub struct Registry {
    ctx: Arc<CudaContext>,
    arch: String,
    cache_dir: Option<PathBuf>,
    modules: Mutex<HashMap<Spec, Loaded>>,
}

struct Loaded {
    /// Indexed by [`Module::index`].
    modules: Vec<Arc<CudaModule>>,
    functions: HashMap<Kernel, CudaFunction>,
    stats: CompileStats,
}

impl Registry {
    pub fn new(ctx: Arc<CudaContext>) -> Result<Self, GpuError> {
        let (major, minor) = ctx.compute_capability().map_err(GpuError::driver("compute capability"))?;
        Ok(Self {
            ctx,
            arch: format!("sm_{major}{minor}"),
            cache_dir: cache_dir(),
            modules: Mutex::new(HashMap::new()),
        })
    }

    pub fn arch(&self) -> &str {
        &self.arch
    }

    /// `kernel` of specialization `spec`, compiling (or loading from the
    /// cache) all of the specialization's modules, in parallel, on first use.
    pub fn function(&self, spec: Spec, kernel: Kernel) -> Result<CudaFunction, GpuError> {
        let mut loaded = self.modules.lock().unwrap_or_else(|e| e.into_inner());
        let loaded = match loaded.entry(spec) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(slot) => {
                let start = Instant::now();
                let images: Vec<Result<(Vec<u8>, bool), GpuError>> = std::thread::scope(|scope| {
                    let jobs: Vec<_> = Module::ALL.map(|m| scope.spawn(move || self.image(spec, m))).into();
                    jobs.into_iter().map(|j| j.join().expect("a compile thread panicked")).collect()
                });
                let mut modules = Vec::new();
                let mut from_cache = true;
                for image in images {
                    let (image, cached) = image?;
                    from_cache &= cached;
                    let module = self.ctx.load_module(Ptx::from_binary(image));
                    modules.push(module.map_err(GpuError::driver("loading a kernel module"))?);
                }
                let stats = CompileStats { seconds: start.elapsed().as_secs_f64(), from_cache };
                slot.insert(Loaded { modules, functions: HashMap::new(), stats })
            }
        };
        if let Some(f) = loaded.functions.get(&kernel) {
            return Ok(f.clone());
        }
        let f = loaded.modules[kernel.module().index()]
            .load_function(kernel.name())
            .map_err(|_| GpuError::MissingKernel(kernel.name().to_string()))?;
        loaded.functions.insert(kernel, f.clone());
        Ok(f)
    }

    /// Time spent obtaining the modules of `spec` (compile or cache load), if loaded.
    pub fn stats(&self, spec: Spec) -> Option<CompileStats> {
        self.modules.lock().unwrap_or_else(|e| e.into_inner()).get(&spec).map(|l| l.stats)
    }

    fn options(&self) -> Vec<String> {
        // --split-compile=0: each module's optimizer on all cores (the three
        // modules already compile side by side; the largest sets the time).
        vec![format!("--gpu-architecture={}", self.arch), "--std=c++17".into(), "--split-compile=0".into()]
    }

    fn image(&self, spec: Spec, module: Module) -> Result<(Vec<u8>, bool), GpuError> {
        let source = format!(
            "{}// ---- kernels/common.cuh\n{COMMON}\n// ---- {}\n{}",
            spec.prelude(),
            module.file(),
            module.source()
        );
        let options = self.options();
        let key =
            crate::cache::stable_hash(&[source.as_bytes(), options.join(" ").as_bytes(), nvrtc_version().as_bytes()]);
        let file = self.cache_dir.as_ref().map(|d| d.join(format!("{key:016x}-{}.cubin", self.arch)));
        if let Some(cached) = file.as_ref().and_then(|f| std::fs::read(f).ok()) {
            return Ok((cached, true));
        }
        let image = compile(&source, &options, spec, module.file())?;
        if let Some(file) = file {
            // A cache we cannot write only costs the next run a compile.
            let _ = crate::cache::store(&file, &image);
        }
        Ok((image, false))
    }
}

fn compile(source: &str, options: &[String], spec: Spec, file: &str) -> Result<Vec<u8>, GpuError> {
    let failed = |log: String| GpuError::Compile { kernels: file.to_string(), spec: spec.describe(), log };
    let text = std::ffi::CString::new(source).map_err(|_| failed("source contains a NUL byte".into()))?;
    let name = std::ffi::CString::new(file).map_err(|_| failed("file name contains a NUL byte".into()))?;
    let prog = nvrtc::create_program(&text, Some(&name)).map_err(|e| failed(format!("{e:?}")))?;
    let result = unsafe { nvrtc::compile_program(prog, options) };
    let log = unsafe { nvrtc::get_program_log(prog) }
        .map(|raw| unsafe { CStr::from_ptr(raw.as_ptr()) }.to_string_lossy().into_owned())
        .unwrap_or_default();
    let image = result.map_err(|e| failed(format!("{e:?}\n{log}"))).and_then(|()| {
        let mut size = 0usize;
        unsafe { nvrtc_sys::nvrtcGetCUBINSize(prog, &mut size) }.result().map_err(|e| failed(format!("{e:?}")))?;
        let mut image = vec![0u8; size];
        unsafe { nvrtc_sys::nvrtcGetCUBIN(prog, image.as_mut_ptr() as *mut c_char) }
            .result()
            .map_err(|e| failed(format!("{e:?}")))?;
        Ok(image)
    });
    let _ = unsafe { nvrtc::destroy_program(prog) };
    image
}

fn nvrtc_version() -> String {
    let (mut major, mut minor) = (0, 0);
    let _ = unsafe { nvrtc_sys::nvrtcVersion(&mut major, &mut minor) };
    format!("nvrtc {major}.{minor}")
}

/// `ENGRAVE_KERNEL_CACHE`, else the user's cache directory.
pub fn cache_dir() -> Option<PathBuf> {
    crate::cache::cache_dir("ENGRAVE_KERNEL_CACHE", "kernels")
}
