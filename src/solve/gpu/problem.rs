//! The problem on the device: the specialization its kernels are compiled
//! for, and its targets and pin flags with the parameters that point at them.

use cudarc::driver::CudaSlice;

use super::GpuError;
use super::abi::{Params, ProblemPointers};
use super::arena::{Arena, ptr};
use super::registry::Spec;
use crate::problem::Problem;

pub(super) fn spec_of<const N: usize>(problem: &Problem<N>, single: bool) -> Result<Spec, GpuError> {
    let spec = Spec { dofs: N, frames_per_block: problem.k, stencils: problem.stencils.len(), single };
    if spec.m() > 31 {
        return Err(GpuError::BlockTooLarge(spec.m()));
    }
    Ok(spec)
}

/// The per-frame targets and pin flags on the device.
pub(super) struct ProblemBuffers {
    target_pos: CudaSlice<f64>,
    target_axis: CudaSlice<f64>,
    w_pos: CudaSlice<f64>,
    w_axis: CudaSlice<f64>,
    pinned: CudaSlice<u8>,
}

impl ProblemBuffers {
    /// Uploads `problem`'s targets and pins; returns them with the
    /// parameters that point at them.
    pub(super) fn upload<const N: usize>(
        arena: &mut Arena,
        problem: &Problem<N>,
        blocks: usize,
        m: usize,
    ) -> Result<(Self, Params<N>), GpuError> {
        let t = &problem.targets;
        let buffers = Self {
            target_pos: arena.upload(&t.position.iter().flat_map(|p| p.coords.iter().copied()).collect::<Vec<_>>())?,
            target_axis: arena.upload(&t.axis.iter().flat_map(|a| a.iter().copied()).collect::<Vec<_>>())?,
            w_pos: arena.upload(&t.w_position)?,
            w_axis: arena.upload(&t.w_axis)?,
            pinned: arena.upload(&problem.pinned.iter().map(|&p| p as u8).collect::<Vec<_>>())?,
        };
        let gpu = arena.gpu;
        let pointers = ProblemPointers {
            target_pos: ptr(gpu, &buffers.target_pos),
            target_axis: ptr(gpu, &buffers.target_axis),
            w_pos: ptr(gpu, &buffers.w_pos),
            w_axis: ptr(gpu, &buffers.w_axis),
            pinned: ptr(gpu, &buffers.pinned),
        };
        Ok((buffers, Params::<N>::new(problem, blocks, m, pointers)))
    }
}
