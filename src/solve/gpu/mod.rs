//! The device solver: the same objectives, band and LM schedule as the CPU
//! path, run entirely on a CUDA device (the only module that sees cudarc).
//! Everything is f64 on the device by default (see `GpuSettings::single`).

mod abi;
mod arena;
mod baseline;
mod clearance;
mod explicit;
mod kept;
mod kernels;
mod linear;
mod lm;
mod problem;
mod registry;
mod settings;
mod state;

pub use baseline::per_frame_baseline;
pub use clearance::{KernelClearance, kernel_clearance_bytes};
pub use explicit::band_solve;
pub use kept::KeptSolve;
pub use lm::DeviceSolve;
pub use registry::{CompileStats, Spec, cache_dir};
pub use settings::{GpuBackend, GpuSettings};

use std::sync::Arc;

use cudarc::driver::{CudaContext, CudaStream, DriverError};

/// The kernels' parameter block for `problem` as bytes, its buffer pointers
/// null: for running the kernels on the CPU (`tests/kernel_emulation.rs`),
/// which supplies the buffers itself.
pub fn kernel_params_bytes<const N: usize>(problem: &crate::problem::Problem<N>) -> Vec<u8> {
    let blocks = problem.frames().div_ceil(problem.k);
    let none = abi::ProblemPointers { target_pos: 0, target_axis: 0, w_pos: 0, w_axis: 0, pinned: 0 };
    let params = abi::Params::<N>::new(problem, blocks, problem.k * N, none);
    // SAFETY: Params is repr(C) plain data (numbers and integer addresses).
    unsafe { std::slice::from_raw_parts((&params as *const abi::Params<N>).cast::<u8>(), size_of::<abi::Params<N>>()) }
        .to_vec()
}

#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error("no CUDA device: {0}")]
    NoDevice(String),
    #[error("CUDA {what} failed: {error}")]
    Driver { what: &'static str, error: String },
    #[error("compiling the device kernels ({kernels}; {spec}) failed; NVRTC log:\n{log}")]
    Compile { kernels: String, spec: String, log: String },
    #[error("kernel '{0}' is missing from the compiled module")]
    MissingKernel(String),
    #[error("the GPU solver supports blocks of at most 31 unknowns (joints x frames per block), not {0}")]
    BlockTooLarge(usize),
    #[error(
        "the problem needs {need_mib} MiB of device memory but the device has {free_mib} MiB free; use a smaller raster (image.raster) or the CPU (solver.device)"
    )]
    OutOfMemory { need_mib: u64, free_mib: u64 },
    #[error(transparent)]
    Solve(#[from] super::SolveError),
}

impl GpuError {
    fn driver(what: &'static str) -> impl Fn(DriverError) -> GpuError {
        move |e| GpuError::Driver { what, error: e.to_string() }
    }
}

/// One CUDA device with its stream and kernel registry.
pub struct Gpu {
    pub(crate) ctx: Arc<CudaContext>,
    pub(crate) stream: Arc<CudaStream>,
    pub(crate) registry: registry::Registry,
    name: String,
}

impl Gpu {
    /// Opens device 0, or says why there is none (no driver library, no
    /// NVRTC, no device).
    pub fn open() -> Result<Self, GpuError> {
        Self::probe()?;
        let ctx = CudaContext::new(0).map_err(|e| GpuError::NoDevice(e.to_string()))?;
        // One stream, no cross-stream events: they would also break graph capture.
        unsafe { ctx.disable_event_tracking() };
        let stream = ctx.new_stream().map_err(GpuError::driver("stream creation"))?;
        let name = ctx.name().map_err(GpuError::driver("device name"))?;
        let registry = registry::Registry::new(ctx.clone())?;
        Ok(Self { ctx, stream, registry, name })
    }

    /// Whether the driver finds a device, without opening it (the context's
    /// creation is the slow part of [`Self::open`]).
    pub fn present() -> bool {
        Self::probe().is_ok()
    }

    fn probe() -> Result<(), GpuError> {
        // Without these checks cudarc's dynamic loader panics on first use.
        if !unsafe { cudarc::driver::sys::is_culib_present() } {
            return Err(GpuError::NoDevice("the CUDA driver library (libcuda) is not installed".into()));
        }
        if !unsafe { cudarc::nvrtc::sys::is_culib_present() } {
            return Err(GpuError::NoDevice("the CUDA runtime compiler library (libnvrtc) is not installed".into()));
        }
        let count = CudaContext::device_count().map_err(|e| GpuError::NoDevice(e.to_string()))?;
        if count < 1 {
            return Err(GpuError::NoDevice("the driver reports no devices".into()));
        }
        Ok(())
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn arch(&self) -> &str {
        self.registry.arch()
    }

    pub fn free_memory(&self) -> Result<usize, GpuError> {
        self.ctx.mem_get_info().map(|(free, _)| free).map_err(GpuError::driver("memory query"))
    }

    /// How many segment teams of `spec` the card runs at once: its SMs times
    /// the thread blocks of `factor_segments` one SM holds, times their teams.
    pub(crate) fn resident_teams(&self, spec: Spec) -> Result<usize, GpuError> {
        // The occupancy query, unlike cudarc's launches, does not make the
        // context current itself (re-solves run on pool threads).
        self.ctx.bind_to_thread().map_err(GpuError::driver("binding the context"))?;
        let sms = self
            .ctx
            .attribute(cudarc::driver::sys::CUdevice_attribute::CU_DEVICE_ATTRIBUTE_MULTIPROCESSOR_COUNT)
            .map_err(GpuError::driver("device query"))?;
        let tpb = spec.threads_per_block();
        let per_sm = self
            .registry
            .function(spec, kernels::Kernel::FactorSegments)?
            .occupancy_max_active_blocks_per_multiprocessor(tpb as u32, 0, None)
            .map_err(GpuError::driver("occupancy query"))?;
        Ok(sms.max(1) as usize * per_sm.max(1) as usize * (tpb / spec.team()))
    }

    pub fn compile_stats(&self, spec: Spec) -> Option<CompileStats> {
        self.registry.stats(spec)
    }
}
