//! The per-frame IK baseline on the device.

use std::time::Instant;

use cudarc::driver::PushKernelArg;

use super::arena::{Arena, ptr};
use super::kernels::{Kernel, grid, launch};
use super::problem::{ProblemBuffers, spec_of};
use super::{Gpu, GpuError};
use crate::problem::Problem;

/// The per-frame baseline on the device: one thread walks each
/// trajectory's frames in order. Returns q and the summed per-frame cost
/// per trajectory, and the device time in seconds.
pub fn per_frame_baseline<const N: usize>(
    gpu: &Gpu,
    problem: &Problem<N>,
    seed: &nalgebra::SVector<f64, N>,
    iterations_per_frame: usize,
) -> Result<(Vec<f64>, Vec<f64>, f64), GpuError> {
    let spec = spec_of(problem, false)?;
    let mut arena = Arena { gpu, bytes: 0 };
    let blocks = problem.frames().div_ceil(problem.k);
    let (_targets, params) = ProblemBuffers::upload(&mut arena, problem, blocks, spec.m())?;
    let seed_d = arena.upload(seed.as_slice())?;
    let q = arena.zeros::<f64>(problem.batch() * problem.frames() * N)?;
    let cost = arena.zeros::<f64>(problem.batch())?;
    let (pseed, pq, pcost, iters) = (ptr(gpu, &seed_d), ptr(gpu, &q), ptr(gpu, &cost), iterations_per_frame as i32);
    gpu.registry.function(spec, Kernel::PerFrame)?;
    let start = Instant::now();
    launch!(gpu, spec, Kernel::PerFrame, grid(problem.batch(), 32), 32, &params, &pseed, &iters, &pq, &pcost);
    gpu.stream.synchronize().map_err(GpuError::driver("per-frame baseline"))?;
    let seconds = start.elapsed().as_secs_f64();
    let dl = |e| GpuError::driver("download")(e);
    Ok((gpu.stream.clone_dtoh(&q).map_err(dl)?, gpu.stream.clone_dtoh(&cost).map_err(dl)?, seconds))
}
