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

/// The per-frame targets and pin flags on the device, and the parameters
/// that point at them.
pub(super) struct ProblemBuffers<const N: usize> {
    pub(super) params: Params<N>,
    _f64: Vec<CudaSlice<f64>>,
    _pinned: CudaSlice<u8>,
}

impl<const N: usize> ProblemBuffers<N> {
    pub(super) fn upload(arena: &mut Arena, problem: &Problem<N>, blocks: usize, m: usize) -> Result<Self, GpuError> {
        let t = &problem.targets;
        let target_pos = arena.upload(&t.position.iter().flat_map(|p| p.coords.iter().copied()).collect::<Vec<_>>())?;
        let target_axis = arena.upload(&t.axis.iter().flat_map(|a| a.iter().copied()).collect::<Vec<_>>())?;
        let w_pos = arena.upload(&t.w_position)?;
        let w_axis = arena.upload(&t.w_axis)?;
        let pinned = arena.upload(&problem.pinned.iter().map(|&p| p as u8).collect::<Vec<_>>())?;
        let gpu = arena.gpu;
        let pointers = ProblemPointers {
            target_pos: ptr(gpu, &target_pos),
            target_axis: ptr(gpu, &target_axis),
            w_pos: ptr(gpu, &w_pos),
            w_axis: ptr(gpu, &w_axis),
            pinned: ptr(gpu, &pinned),
        };
        Ok(Self {
            params: Params::<N>::new(problem, blocks, m, pointers),
            _f64: vec![target_pos, target_axis, w_pos, w_axis],
            _pinned: pinned,
        })
    }
}
