//! Solves of explicit bands on the device, outside the LM (the oracle
//! tests' entry point).

use cudarc::driver::PushKernelArg;

use super::abi::{Band, Params};
use super::arena::{Arena, ptr};
use super::kernels::{Kernel, grid, launch};
use super::linear::Linear;
use super::lm::preload;
use super::registry::Spec;
use super::settings::GpuSettings;
use super::state::StateBuffers;
use super::{Gpu, GpuError};
use crate::band::BlockTridiagonal;
use crate::solve::LmRule;

/// Solves explicit bands on the device: (A + lambda_b diag A) x = rhs for
/// every trajectory b (the oracle tests' entry point).
pub fn band_solve<const N: usize>(
    gpu: &Gpu,
    a: &BlockTridiagonal,
    lambda: &[f64],
    rhs: &[f64],
    settings: GpuSettings,
) -> Result<Vec<f64>, GpuError> {
    settings.validate()?;
    assert_eq!(a.dofs, N, "band and specialization disagree on the joint count");
    let spec = Spec { dofs: N, frames_per_block: a.m / a.dofs, stencils: 0, single: settings.single };
    if spec.m() > 31 {
        return Err(GpuError::BlockTooLarge(spec.m()));
    }
    preload(gpu, spec)?;
    let mut arena = Arena { gpu, bytes: 0 };
    let to_real = |v: &[f64]| -> Vec<u8> {
        if settings.single {
            v.iter().flat_map(|&x| (x as f32).to_ne_bytes()).collect()
        } else {
            v.iter().flat_map(|&x| x.to_ne_bytes()).collect()
        }
    };
    let ed = arena.upload(&to_real(&a.diag))?;
    let el = arena.upload(&to_real(&a.lower))?;
    let lam = arena.upload(lambda)?;
    let b = arena.upload(rhs)?;
    let x = arena.zeros::<f64>(rhs.len())?;
    let state = StateBuffers::new(&mut arena, a.batch, 1)?;
    let linear = Linear::new(&mut arena, spec, a.batch, a.blocks, &settings)?;
    let pinned = arena.zeros::<u8>(a.blocks * spec.frames_per_block)?;
    let mut params: Params<N> = unsafe { std::mem::zeroed() };
    params.batch = a.batch as i32;
    params.frames = (a.blocks * spec.frames_per_block) as i32;
    params.blocks = a.blocks as i32;
    params.dim = a.dim() as i32;
    params.pinned = ptr(gpu, &pinned);
    let band = Band {
        ed: ptr(gpu, &ed),
        el: ptr(gpu, &el),
        hf: 0,
        vstep: 0,
        lambda: ptr(gpu, &lam),
        batch: a.batch as i32,
        blocks: a.blocks as i32,
    };
    let st = state.abi(gpu);
    // The explicit band carries its own damping: the state's is unused.
    let (b32, rule) = (a.batch as i32, LmRule { initial_damping: 0.0, ..settings.lm.rule() });
    launch!(gpu, spec, Kernel::LmReset, grid(a.batch, 64), 64, &st, &b32, &rule);
    linear.record(gpu, &params, &st, 0, band, ptr(gpu, &b), 1.0, ptr(gpu, &x))?;
    gpu.stream.synchronize().map_err(GpuError::driver("band solve"))?;
    if let Some(e) = state.error(gpu)? {
        return Err(e.into());
    }
    gpu.stream.clone_dtoh(&x).map_err(GpuError::driver("download"))
}
