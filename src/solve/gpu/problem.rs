//! The problem on the device: the specialization its kernels are compiled
//! for, and its targets, pin flags and clearance geometry with the
//! parameters that point at them.

use std::sync::Arc;

use cudarc::driver::{CudaSlice, DeviceRepr, ValidAsZeroBits};

use super::GpuError;
use super::abi::{Capsule, ClearancePair, Obstacle, Params, ProblemPointers};
use super::arena::{Arena, ptr};
use super::clearance::Records;
use super::registry::Spec;
use crate::part::DistanceField;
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
    clearance: Option<ClearanceBuffers>,
}

/// The clearance records and every distinct field's node values (once).
struct ClearanceBuffers {
    capsules: CudaSlice<Capsule>,
    obstacles: CudaSlice<Obstacle>,
    pairs: CudaSlice<ClearancePair>,
    fields: Vec<CudaSlice<f64>>,
    /// The fields uploaded, held so that a reload skips those it already has
    /// (a re-posed part moves its obstacles' poses, not their fields).
    sources: Vec<Arc<DistanceField>>,
}

/// `data` on the device (one zeroed record where it is empty: no
/// zero-length allocations).
fn upload_records<T: DeviceRepr + ValidAsZeroBits>(arena: &mut Arena, data: &[T]) -> Result<CudaSlice<T>, GpuError> {
    if data.is_empty() { arena.zeros(1) } else { arena.upload(data) }
}

/// `data` into `slice` when it holds exactly as many (an empty `data` fits
/// the one record `upload_records` allocates for it); false when not.
fn refill_slice<T: DeviceRepr>(gpu: &super::Gpu, data: &[T], slice: &mut CudaSlice<T>) -> Result<bool, GpuError> {
    if data.is_empty() {
        return Ok(slice.len() == 1);
    }
    if data.len() != slice.len() {
        return Ok(false);
    }
    gpu.stream.memcpy_htod(data, slice).map_err(GpuError::driver("upload"))?;
    Ok(true)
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
                capsules: upload_records(arena, &records.capsules)?,
                obstacles: upload_records(arena, &records.obstacles)?,
                pairs: upload_records(arena, &records.pairs)?,
                fields,
                sources: records.fields.iter().map(|&f| f.clone()).collect(),
            };
            at = (ptr(gpu, &buffers.capsules), ptr(gpu, &buffers.obstacles), ptr(gpu, &buffers.pairs));
            clearance = Some(buffers);
        }
        let buffers = Self {
            target_pos: arena.upload(&t.position.iter().flat_map(|p| p.coords.iter().copied()).collect::<Vec<_>>())?,
            target_axis: arena.upload(&t.axis.iter().flat_map(|a| a.iter().copied()).collect::<Vec<_>>())?,
            w_pos: arena.upload(&t.w_position)?,
            w_axis: arena.upload(&t.w_axis)?,
            pinned: arena.upload(&problem.pinned.iter().map(|&p| p as u8).collect::<Vec<_>>())?,
            clearance,
        };
        let params = buffers.params(gpu, problem, blocks, m, at);
        Ok((buffers, params))
    }

    /// Uploads `problem`'s targets, pins and clearance records into these
    /// buffers where it has the same shape as the problem they were made
    /// for (a re-posed part: the same frames, pairs and fields), and returns
    /// the parameters; None where it does not fit them.
    pub(super) fn refill<const N: usize>(
        &mut self,
        gpu: &super::Gpu,
        problem: &Problem<N>,
        blocks: usize,
        m: usize,
    ) -> Result<Option<Params<N>>, GpuError> {
        let t = &problem.targets;
        let mut at = (0, 0, 0);
        let clearance = problem.clearance.as_deref().filter(|c| !c.pairs.is_empty());
        match (clearance, self.clearance.as_mut()) {
            (None, None) => {}
            (Some(c), Some(buffers)) => {
                let mut records = Records::of(c);
                if records.fields.len() != buffers.fields.len() {
                    return Ok(None);
                }
                let held = records.fields.iter().zip(&mut buffers.fields).zip(&mut buffers.sources);
                for ((&field, slice), source) in held {
                    if !Arc::ptr_eq(field, source) {
                        if !refill_slice(gpu, &field.values, slice)? {
                            return Ok(None);
                        }
                        *source = field.clone();
                    }
                }
                records.point_at(&buffers.fields.iter().map(|f| ptr(gpu, f)).collect::<Vec<_>>());
                let fits = refill_slice(gpu, &records.capsules, &mut buffers.capsules)?
                    && refill_slice(gpu, &records.obstacles, &mut buffers.obstacles)?
                    && refill_slice(gpu, &records.pairs, &mut buffers.pairs)?;
                if !fits {
                    return Ok(None);
                }
                at = (ptr(gpu, &buffers.capsules), ptr(gpu, &buffers.obstacles), ptr(gpu, &buffers.pairs));
            }
            _ => return Ok(None),
        }
        let position: Vec<f64> = t.position.iter().flat_map(|p| p.coords.iter().copied()).collect();
        let axis: Vec<f64> = t.axis.iter().flat_map(|a| a.iter().copied()).collect();
        let pinned: Vec<u8> = problem.pinned.iter().map(|&p| p as u8).collect();
        let fits = refill_slice(gpu, &position, &mut self.target_pos)?
            && refill_slice(gpu, &axis, &mut self.target_axis)?
            && refill_slice(gpu, &t.w_position, &mut self.w_pos)?
            && refill_slice(gpu, &t.w_axis, &mut self.w_axis)?
            && refill_slice(gpu, &pinned, &mut self.pinned)?;
        Ok(fits.then(|| self.params(gpu, problem, blocks, m, at)))
    }

    fn params<const N: usize>(
        &self,
        gpu: &super::Gpu,
        problem: &Problem<N>,
        blocks: usize,
        m: usize,
        clearance: (u64, u64, u64),
    ) -> Params<N> {
        let pointers = ProblemPointers {
            target_pos: ptr(gpu, &self.target_pos),
            target_axis: ptr(gpu, &self.target_axis),
            w_pos: ptr(gpu, &self.w_pos),
            w_axis: ptr(gpu, &self.w_axis),
            pinned: ptr(gpu, &self.pinned),
        };
        let mut params = Params::<N>::new(problem, blocks, m, pointers);
        // Without pairs (n_pairs = 0) the kernels read none of the records.
        (params.capsules, params.obstacles, params.pairs) = clearance;
        params
    }
}
