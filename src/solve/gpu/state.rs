//! The LM's state on the device: per-trajectory cost, damping and growth,
//! the per-iteration record the host reads back, and the pivot error slot.

use cudarc::driver::CudaSlice;

use super::abi::LmState;
use super::arena::{Arena, ptr};
use super::{Gpu, GpuError};
use crate::solve::SolveError;

/// LM state buffers on the device.
pub(super) struct StateBuffers {
    pub(super) f64s: Vec<CudaSlice<f64>>,
    pub(super) i32s: Vec<CudaSlice<i32>>,
    pub(super) state: LmState,
}

impl StateBuffers {
    pub(super) fn new(arena: &mut Arena, batch: usize, iterations: usize) -> Result<Self, GpuError> {
        let f64s = vec![
            arena.zeros::<f64>(batch)?,
            arena.zeros::<f64>(batch)?,
            arena.zeros::<f64>(batch)?,
            arena.zeros::<f64>((iterations + 1) * batch)?,
            arena.zeros::<f64>(iterations * batch)?,
            arena.zeros::<f64>(1)?,
        ];
        let i32s = vec![
            arena.zeros::<i32>(batch)?,
            arena.zeros::<i32>(1)?,
            arena.zeros::<i32>(iterations * batch)?,
            arena.zeros::<i32>(4)?,
        ];
        let g = arena.gpu;
        let state = LmState {
            cost: ptr(g, &f64s[0]),
            lambda: ptr(g, &f64s[1]),
            growth: ptr(g, &f64s[2]),
            cost_trace: ptr(g, &f64s[3]),
            damping: ptr(g, &f64s[4]),
            error_pivot: ptr(g, &f64s[5]),
            converged: ptr(g, &i32s[0]),
            done: ptr(g, &i32s[1]),
            accepted: ptr(g, &i32s[2]),
            error: ptr(g, &i32s[3]),
        };
        Ok(Self { f64s, i32s, state })
    }

    pub(super) fn error(&self, gpu: &Gpu) -> Result<Option<SolveError>, GpuError> {
        let e = gpu.stream.clone_dtoh(&self.i32s[3]).map_err(GpuError::driver("download"))?;
        if e[0] == 0 {
            return Ok(None);
        }
        let pivot = gpu.stream.clone_dtoh(&self.f64s[5]).map_err(GpuError::driver("download"))?[0];
        Ok(Some(SolveError::NotPositiveDefinite {
            trajectory: e[1] as usize,
            frame: e[2] as usize,
            joint: e[3] as usize,
            pivot,
        }))
    }
}
