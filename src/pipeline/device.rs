//! Where a job solves: the GPU of this process, opened once when a job
//! first needs it, or the CPU.

use crate::error::{ErrorKind, Kinded};
use crate::solve::gpu::{Gpu, GpuError};
use crate::solve::{Backend, DeviceChoice};

/// The GPU of this process, opened once; the reason when there is none.
pub fn gpu() -> Result<&'static Gpu, GpuError> {
    static GPU: std::sync::OnceLock<Result<Gpu, String>> = std::sync::OnceLock::new();
    GPU.get_or_init(|| {
        let start = std::time::Instant::now();
        let gpu = Gpu::open().map_err(|e| match e {
            GpuError::NoDevice(why) => why,
            other => other.to_string(),
        });
        let _ = OPEN_S.set(start.elapsed().as_secs_f64());
        gpu
    })
    .as_ref()
    .map_err(|why| GpuError::NoDevice(why.clone()))
}

/// Starts opening the GPU on a thread of its own when the job may solve
/// there (the driver's start-up takes tenths of a second), so that it opens
/// while the job is planned; [`gpu`] waits for it.
pub fn open_beside(backend: Backend, device: DeviceChoice) {
    if device != DeviceChoice::Cpu && backend.runs_on_gpu() {
        std::thread::spawn(|| {
            let _ = gpu();
        });
    }
}

static OPEN_S: std::sync::OnceLock<f64> = std::sync::OnceLock::new();

/// Seconds the GPU took to open (the driver's start-up), once it was tried.
pub fn open_seconds() -> Option<f64> {
    OPEN_S.get().copied()
}

/// Resolves `auto`: the GPU when the backend runs there and a device opens.
pub fn on_gpu(backend: Backend, device: DeviceChoice) -> Result<bool, DeviceError> {
    match device {
        DeviceChoice::Cpu => Ok(false),
        DeviceChoice::Gpu if !backend.runs_on_gpu() => Err(DeviceError::CpuOnly(backend)),
        DeviceChoice::Gpu => gpu().map(|_| true).map_err(DeviceError::from),
        DeviceChoice::Auto => Ok(backend.runs_on_gpu() && gpu().is_ok()),
    }
}

/// The backend when none is named: spike where the solve runs on a GPU,
/// direct on the CPU. Decided without opening the GPU, whose driver starts
/// beside the plan: `auto` asks the driver whether it finds a device.
pub fn default_backend(device: DeviceChoice) -> Backend {
    let gpu = match device {
        DeviceChoice::Cpu => false,
        DeviceChoice::Gpu => true,
        DeviceChoice::Auto => Gpu::present(),
    };
    if gpu { Backend::Spike } else { Backend::Direct }
}

/// One line for the terminal: where a solve of `backend` runs, and why not
/// on the GPU when `auto` found none.
pub fn describe(backend: Backend, device: DeviceChoice, threads: usize) -> Result<String, DeviceError> {
    let gpu_line = on_gpu(backend, device)?;
    Ok(match gpu() {
        Ok(gpu) if gpu_line => format!("device: gpu, {} ({})", gpu.name(), gpu.arch()),
        Err(why) if device == DeviceChoice::Auto => format!("device: cpu ({threads} threads); {why}"),
        _ => format!("device: cpu ({threads} threads)"),
    })
}

#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("the {0} backend runs on the CPU only; use solver.device = \"cpu\" or \"auto\"")]
    CpuOnly(Backend),
    #[error(transparent)]
    Gpu(#[from] GpuError),
}

impl Kinded for DeviceError {
    fn kind(&self) -> ErrorKind {
        match self {
            Self::CpuOnly(_) => ErrorKind::Usage,
            Self::Gpu(e) => gpu_kind(e),
        }
    }
}

/// A problem the card cannot hold or factor is infeasible; anything else is a failure.
pub(super) fn gpu_kind(e: &GpuError) -> ErrorKind {
    match e {
        GpuError::Solve(crate::solve::SolveError::Setting { .. }) => ErrorKind::Usage,
        GpuError::Solve(_) | GpuError::OutOfMemory { .. } | GpuError::BlockTooLarge(_) => ErrorKind::Infeasible,
        _ => ErrorKind::Failure,
    }
}
