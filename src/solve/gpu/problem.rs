//! The problem on the device: the specialization its kernels are compiled
//! for, and its targets, pin flags and clearance geometry with the
//! parameters that point at them.

use cudarc::driver::{CudaSlice, DeviceRepr, ValidAsZeroBits};

use super::GpuError;
use super::abi::{Capsule, ClearancePair, Obstacle, Params, ProblemPointers};
use super::arena::{Arena, ptr};
use super::clearance::Records;
use super::registry::Spec;
use crate::problem::Problem;

pub(super) fn spec_of<const N: usize>(problem: &Problem<N>, single: bool) -> Result<Spec, GpuError> {
    let spec = Spec { dofs: N, frames_per_block: problem.k, stencils: problem.stencils.len(), single };
    if spec.m() > 31 {
        return Err(GpuError::BlockTooLarge(spec.m()));
    }
    Ok(spec)
}

/// The per-frame targets, the pin flags and the clearance geometry on the device.
pub(super) struct ProblemBuffers {
    target_pos: CudaSlice<f64>,
    target_axis: CudaSlice<f64>,
    w_pos: CudaSlice<f64>,
    w_axis: CudaSlice<f64>,
    pinned: CudaSlice<u8>,
    /// Without a clearance objective, none.
    _clearance: Option<ClearanceBuffers>,
}

/// The clearance records and every distinct field's node values (once).
struct ClearanceBuffers {
    _capsules: CudaSlice<Capsule>,
    _obstacles: CudaSlice<Obstacle>,
    _pairs: CudaSlice<ClearancePair>,
    _fields: Vec<CudaSlice<f64>>,
}

/// `data` on the device (one zeroed record where it is empty: no
/// zero-length allocations).
fn upload_records<T: DeviceRepr + ValidAsZeroBits>(arena: &mut Arena, data: &[T]) -> Result<CudaSlice<T>, GpuError> {
    if data.is_empty() { arena.zeros(1) } else { arena.upload(data) }
}

impl ProblemBuffers {
    /// Uploads `problem`'s targets and pins, and its clearance records
    /// with each distinct distance field's node values once; returns them
    /// with the parameters that point at them.
    pub(super) fn upload<const N: usize>(
        arena: &mut Arena,
        problem: &Problem<N>,
        blocks: usize,
        m: usize,
    ) -> Result<(Self, Params<N>), GpuError> {
        let t = &problem.targets;
        let gpu = arena.gpu;
        let mut clearance = None;
        let mut at = (0, 0, 0);
        if let Some(c) = problem.clearance.as_deref().filter(|c| !c.pairs.is_empty()) {
            let mut records = Records::of(c);
            let fields = records.fields.iter().map(|f| arena.upload(&f.values)).collect::<Result<Vec<_>, _>>()?;
            records.point_at(&fields.iter().map(|f| ptr(gpu, f)).collect::<Vec<_>>());
            let buffers = ClearanceBuffers {
                _capsules: upload_records(arena, &records.capsules)?,
                _obstacles: upload_records(arena, &records.obstacles)?,
                _pairs: upload_records(arena, &records.pairs)?,
                _fields: fields,
            };
            at = (ptr(gpu, &buffers._capsules), ptr(gpu, &buffers._obstacles), ptr(gpu, &buffers._pairs));
            clearance = Some(buffers);
        }
        let buffers = Self {
            target_pos: arena.upload(&t.position.iter().flat_map(|p| p.coords.iter().copied()).collect::<Vec<_>>())?,
            target_axis: arena.upload(&t.axis.iter().flat_map(|a| a.iter().copied()).collect::<Vec<_>>())?,
            w_pos: arena.upload(&t.w_position)?,
            w_axis: arena.upload(&t.w_axis)?,
            pinned: arena.upload(&problem.pinned.iter().map(|&p| p as u8).collect::<Vec<_>>())?,
            _clearance: clearance,
        };
        let pointers = ProblemPointers {
            target_pos: ptr(gpu, &buffers.target_pos),
            target_axis: ptr(gpu, &buffers.target_axis),
            w_pos: ptr(gpu, &buffers.w_pos),
            w_axis: ptr(gpu, &buffers.w_axis),
            pinned: ptr(gpu, &buffers.pinned),
        };
        let mut params = Params::<N>::new(problem, blocks, m, pointers);
        // Without pairs (n_pairs = 0) the kernels read none of the records.
        (params.capsules, params.obstacles, params.pairs) = at;
        Ok((buffers, params))
    }
}
