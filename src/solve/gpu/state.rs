//! The LM's state on the device: per-trajectory cost, damping and growth,
//! the per-iteration record the host reads back, and the pivot error slot.

use cudarc::driver::CudaSlice;

use super::abi::LmState;
use super::arena::{Arena, ptr};
use super::{Gpu, GpuError};
use crate::solve::{LmReport, SolveError, Stop};

/// The LM's state on the device, one buffer per `LmState` pointer.
pub(super) struct StateBuffers {
    cost: CudaSlice<f64>,
    lambda: CudaSlice<f64>,
    growth: CudaSlice<f64>,
    /// (iterations + 1) * B: the cost before the first iteration, then after each.
    cost_trace: CudaSlice<f64>,
    /// iterations * B: the damping of each iteration.
    damping: CudaSlice<f64>,
    error_pivot: CudaSlice<f64>,
    converged: CudaSlice<i32>,
    /// The iteration count at which every trajectory converged (0: not yet).
    done: CudaSlice<i32>,
    /// iterations * B: was the step accepted.
    accepted: CudaSlice<i32>,
    /// [set, trajectory, frame, joint] of a non-positive pivot.
    error: CudaSlice<i32>,
    /// iterations * B: the fraction of the step taken.
    step: CudaSlice<f64>,
    /// B: shorter steps along a rejected one are being tried.
    pending: CudaSlice<i32>,
    /// Why the solve ended at `done`: 1 converged, 2 the damping limit.
    why: CudaSlice<i32>,
}

impl StateBuffers {
    pub(super) fn new(arena: &mut Arena, batch: usize, iterations: usize) -> Result<Self, GpuError> {
        Ok(Self {
            cost: arena.zeros::<f64>(batch)?,
            lambda: arena.zeros::<f64>(batch)?,
            growth: arena.zeros::<f64>(batch)?,
            cost_trace: arena.zeros::<f64>((iterations + 1) * batch)?,
            damping: arena.zeros::<f64>(iterations * batch)?,
            error_pivot: arena.zeros::<f64>(1)?,
            converged: arena.zeros::<i32>(batch)?,
            done: arena.zeros::<i32>(1)?,
            accepted: arena.zeros::<i32>(iterations * batch)?,
            error: arena.zeros::<i32>(4)?,
            step: arena.zeros::<f64>(iterations * batch)?,
            pending: arena.zeros::<i32>(batch)?,
            why: arena.zeros::<i32>(1)?,
        })
    }

    /// The kernels' view of the state.
    pub(super) fn abi(&self, gpu: &Gpu) -> LmState {
        LmState {
            cost: ptr(gpu, &self.cost),
            lambda: ptr(gpu, &self.lambda),
            growth: ptr(gpu, &self.growth),
            converged: ptr(gpu, &self.converged),
            done: ptr(gpu, &self.done),
            cost_trace: ptr(gpu, &self.cost_trace),
            damping: ptr(gpu, &self.damping),
            accepted: ptr(gpu, &self.accepted),
            error: ptr(gpu, &self.error),
            error_pivot: ptr(gpu, &self.error_pivot),
            step: ptr(gpu, &self.step),
            pending: ptr(gpu, &self.pending),
            why: ptr(gpu, &self.why),
        }
    }

    /// The pivot error a factorization reported, if any.
    pub(super) fn error(&self, gpu: &Gpu) -> Result<Option<SolveError>, GpuError> {
        let e = gpu.stream.clone_dtoh(&self.error).map_err(GpuError::driver("download"))?;
        if e[0] == 0 {
            return Ok(None);
        }
        let pivot = gpu.stream.clone_dtoh(&self.error_pivot).map_err(GpuError::driver("download"))?[0];
        Ok(Some(SolveError::NotPositiveDefinite {
            trajectory: e[1] as usize,
            frame: e[2] as usize,
            joint: e[3] as usize,
            pivot,
        }))
    }

    /// The iteration count at which the solve ended early (0: not yet); waits for the stream.
    pub(super) fn done(&self, gpu: &Gpu) -> Result<i32, GpuError> {
        Ok(gpu.stream.clone_dtoh(&self.done).map_err(GpuError::driver("download"))?[0])
    }

    /// The LM record of a solve of B trajectories and at most `iterations`.
    pub(super) fn report(&self, gpu: &Gpu, batch: usize, iterations: usize) -> Result<LmReport, GpuError> {
        let stream = &gpu.stream;
        let dl = |e| GpuError::driver("download")(e);
        let trace = stream.clone_dtoh(&self.cost_trace).map_err(dl)?;
        let damping = stream.clone_dtoh(&self.damping).map_err(dl)?;
        let accepted = stream.clone_dtoh(&self.accepted).map_err(dl)?;
        let step = stream.clone_dtoh(&self.step).map_err(dl)?;
        let done = self.done(gpu)?;
        let why = stream.clone_dtoh(&self.why).map_err(dl)?[0];
        let stop = match (done > 0, why) {
            (true, 1) => Stop::Converged,
            (true, _) => Stop::DampingLimit,
            (false, _) => Stop::IterationCap,
        };
        let iterations = if done > 0 { done as usize } else { iterations };
        let b = batch;
        let mut report = LmReport { iterations, stop, ..Default::default() };
        report.cost_trace = (0..=iterations).map(|i| trace[i * b..(i + 1) * b].to_vec()).collect();
        report.damping = (0..iterations).map(|i| damping[i * b..(i + 1) * b].to_vec()).collect();
        report.accepted =
            (0..iterations).map(|i| accepted[i * b..(i + 1) * b].iter().map(|&a| a != 0).collect()).collect();
        report.step = (0..iterations).map(|i| step[i * b..(i + 1) * b].to_vec()).collect();
        Ok(report)
    }
}
