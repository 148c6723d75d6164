//! Device-resident LM: every iteration (per-frame systems, the linear
//! solve, trial evaluation, per-trajectory acceptance) is a kernel on one
//! stream, the whole fixed-iteration solve is captured once as a CUDA
//! graph and replayed; the host only reads the result.

use std::time::Instant;

use cudarc::driver::sys::{CUevent_flags, CUgraphInstantiate_flags, CUstreamCaptureMode};
use cudarc::driver::{CudaGraph, CudaSlice, DevicePtr, DeviceRepr, PushKernelArg, ValidAsZeroBits};

use super::abi::{Band, Cg, LmState, Params, ProblemPointers, Segments};
use super::kernels::{Kernel, launch};
use super::registry::{CG_ROWS, CG_THREADS, Spec};
use super::{Gpu, GpuError};
use crate::band::BlockTridiagonal;
use crate::problem::Problem;
use crate::solve::{LmReport, LmRule, LmSettings, PcgSettings, SolveError};

/// Which linear backend runs on the device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GpuBackend {
    /// Block Thomas, one team per trajectory.
    Direct,
    /// Parallel in time: segments, SPD reduced system solved recursively.
    Spike,
    /// Block-Jacobi preconditioned CG, device-side termination.
    Pcg,
}

#[derive(Debug, Clone, Copy)]
pub struct GpuSettings {
    pub backend: GpuBackend,
    pub lm: LmSettings,
    pub pcg: PcgSettings,
    /// spike: blocks per segment at the first level of the recursion.
    pub segment_length: usize,
    /// spike: blocks per segment at the deeper levels, which are few blocks
    /// and latency-bound (each level costs its segment length in serial steps).
    pub deep_segment_length: usize,
    /// Band and factors in f32 (for measuring what f64 buys).
    pub single: bool,
}

impl GpuSettings {
    pub fn new(backend: GpuBackend) -> Self {
        Self {
            backend,
            lm: LmSettings::default(),
            pcg: PcgSettings::default(),
            segment_length: 16,
            deep_segment_length: 4,
            single: false,
        }
    }
}

const VECTOR_THREADS: u32 = 256;

/// Allocations with a running total (the report's device bytes).
struct Arena<'g> {
    gpu: &'g Gpu,
    bytes: usize,
}

impl<'g> Arena<'g> {
    fn zeros<T: DeviceRepr + ValidAsZeroBits>(&mut self, len: usize) -> Result<CudaSlice<T>, GpuError> {
        let len = len.max(1);
        self.bytes += len * std::mem::size_of::<T>();
        self.gpu.stream.alloc_zeros::<T>(len).map_err(GpuError::driver("device allocation"))
    }

    fn upload<T: DeviceRepr>(&mut self, data: &[T]) -> Result<CudaSlice<T>, GpuError> {
        self.bytes += std::mem::size_of_val(data);
        self.gpu.stream.clone_htod(data).map_err(GpuError::driver("upload"))
    }
}

fn ptr<T>(gpu: &Gpu, s: &CudaSlice<T>) -> u64 {
    s.device_ptr(&gpu.stream).0
}

fn grid(n: usize, per: usize) -> (u32, u32, u32) {
    (n.div_ceil(per).max(1) as u32, 1, 1)
}

/// The shape of one level of the segment recursion: its blocks, cut into
/// `count` segments of `length`. A chain level (one segment, or a twisted
/// pair walking towards their separator) keeps G and u for its solve.
struct LevelShape {
    blocks: usize,
    length: usize,
    count: usize,
    chain: bool,
}

/// The recursion's levels for chains of `blocks` blocks, down to the level
/// that is one segment. direct: block Thomas from both ends (the twisted
/// factorization: two teams eliminate towards the middle block, level 1),
/// one segment for chains of fewer than 3 blocks.
fn segment_levels(blocks: usize, settings: &GpuSettings) -> Vec<LevelShape> {
    if settings.backend == GpuBackend::Direct {
        if blocks < 3 {
            return vec![LevelShape { blocks, length: blocks.max(1), count: 1, chain: true }];
        }
        let twisted = LevelShape { blocks, length: blocks.div_ceil(2), count: 2, chain: true };
        return vec![twisted, LevelShape { blocks: 1, length: 1, count: 1, chain: true }];
    }
    let mut length = settings.segment_length.max(2);
    let mut levels = Vec::new();
    let mut level_blocks = blocks;
    loop {
        let count = level_blocks.div_ceil(length).max(1);
        levels.push(LevelShape { blocks: level_blocks, length, count, chain: count == 1 });
        if count == 1 {
            return levels;
        }
        level_blocks = count - 1;
        length = settings.deep_segment_length.max(2);
    }
}

/// spike's first-level segment length: `settings.segment_length`, halved
/// (not below the deeper levels' length) while every segment of the shorter
/// length still gets a resident team: a chain too short to fill the card is
/// latency-bound, and shorter segments walk fewer blocks in series.
fn first_segment_length(settings: &GpuSettings, batch: usize, blocks: usize, resident_teams: usize) -> usize {
    let floor = settings.deep_segment_length.max(2);
    let mut length = settings.segment_length.max(2);
    while length / 2 >= floor && batch * blocks.div_ceil(length / 2) <= resident_teams {
        length /= 2;
    }
    length
}

/// One level of the segment recursion (level 0 is the LM's band).
struct Level {
    blocks: usize,
    segments: Segments,
    /// This level's explicit band and right-hand side (none at level 0).
    explicit: Option<(CudaSlice<u8>, CudaSlice<u8>, CudaSlice<f64>)>,
    x: Option<CudaSlice<f64>>,
    _storage: Vec<CudaSlice<u8>>,
    _reduced: Vec<CudaSlice<f64>>,
}

struct CgBuffers {
    cg: Cg,
    _f64: Vec<CudaSlice<f64>>,
    _i32: Vec<CudaSlice<i32>>,
    _pc: CudaSlice<u8>,
}

/// A linear backend's device buffers for B trajectories of `blocks` blocks.
struct Linear {
    spec: Spec,
    batch: usize,
    levels: Vec<Level>,
    cg: Option<CgBuffers>,
    pcg_iterations: usize,
}

impl Linear {
    fn new(
        arena: &mut Arena,
        spec: Spec,
        batch: usize,
        blocks: usize,
        settings: &GpuSettings,
    ) -> Result<Self, GpuError> {
        let (m, rb) = (spec.m(), spec.real_bytes());
        let mut levels = Vec::new();
        let mut cg = None;
        if settings.backend == GpuBackend::Pcg {
            let n = batch * blocks * m;
            let blocks_x = (blocks * m).div_ceil(VECTOR_THREADS as usize);
            // r and dir twice (this step's and the next), z, A dir; the composed band's rows (a
            // frame's joints and its joint's couplings to the frames_per_block frames either side).
            let lengths = [2 * n, 2 * n, n, n, 3 * batch * blocks_x, (spec.dofs + 2 * spec.frames_per_block) * n];
            let vectors: Vec<CudaSlice<f64>> =
                lengths.iter().map(|&len| arena.zeros::<f64>(len.max(1))).collect::<Result<_, _>>()?;
            let scalars: Vec<CudaSlice<f64>> = (0..4).map(|_| arena.zeros::<f64>(batch)).collect::<Result<_, _>>()?;
            let counters: Vec<CudaSlice<i32>> = (0..2).map(|_| arena.zeros::<i32>(batch)).collect::<Result<_, _>>()?;
            let pc = arena.zeros::<u8>(batch * blocks * m * (m + 1) / 2 * rb)?;
            let g = arena.gpu;
            cg = Some(CgBuffers {
                cg: Cg {
                    pc: ptr(g, &pc),
                    r: ptr(g, &vectors[0]),
                    dir: ptr(g, &vectors[1]),
                    z: ptr(g, &vectors[2]),
                    ad: ptr(g, &vectors[3]),
                    partial: ptr(g, &vectors[4]),
                    rows: ptr(g, &vectors[5]),
                    rz: ptr(g, &scalars[0]),
                    alpha: ptr(g, &scalars[1]),
                    beta: ptr(g, &scalars[2]),
                    target: ptr(g, &scalars[3]),
                    active: ptr(g, &counters[0]),
                    iterations: ptr(g, &counters[1]),
                    max_iterations: settings.pcg.max_iterations as i32,
                    tolerance: settings.pcg.tolerance,
                    blocks_x: blocks_x as i32,
                    n: n as i64,
                },
                _f64: vectors.into_iter().chain(scalars).collect(),
                _i32: counters,
                _pc: pc,
            });
        } else {
            let mut scale = 1i64;
            for LevelShape { blocks: level_blocks, length, count, chain } in segment_levels(blocks, settings) {
                let c = arena.zeros::<u8>(batch * level_blocks * spec.m() * (m + 1) / 2 * rb)?;
                let g = arena.gpu;
                let mut storage = vec![];
                let mut reduced = vec![];
                let mut segments = Segments {
                    length: length as i32,
                    count: count as i32,
                    origin_scale: scale,
                    c: ptr(g, &c),
                    sr: 0,
                    sl: 0,
                    sc: 0,
                    rr: 0,
                    rl: 0,
                    gt: 0,
                    u: 0,
                };
                if chain {
                    // The walk back's G_i and u_i per block.
                    let gt = arena.zeros::<u8>(batch * level_blocks * m * m * rb)?;
                    let u = arena.zeros::<f64>(batch * level_blocks * m)?;
                    segments.gt = ptr(g, &gt);
                    segments.u = ptr(g, &u);
                    storage.push(gt);
                    reduced.push(u);
                }
                if count > 1 {
                    let mats: Vec<CudaSlice<u8>> =
                        (0..3).map(|_| arena.zeros::<u8>(batch * count * m * m * rb)).collect::<Result<_, _>>()?;
                    let vecs: Vec<CudaSlice<f64>> =
                        (0..2).map(|_| arena.zeros::<f64>(batch * count * m)).collect::<Result<_, _>>()?;
                    segments.sr = ptr(g, &mats[0]);
                    segments.sl = ptr(g, &mats[1]);
                    segments.sc = ptr(g, &mats[2]);
                    segments.rr = ptr(g, &vecs[0]);
                    segments.rl = ptr(g, &vecs[1]);
                    storage.extend(mats);
                    reduced.extend(vecs);
                }
                storage.push(c);
                let explicit = if levels.is_empty() {
                    None
                } else {
                    Some((
                        arena.zeros::<u8>(batch * level_blocks * m * m * rb)?,
                        arena.zeros::<u8>(batch * level_blocks * m * m * rb)?,
                        arena.zeros::<f64>(batch * level_blocks * m)?,
                    ))
                };
                let x = if levels.is_empty() { None } else { Some(arena.zeros::<f64>(batch * level_blocks * m)?) };
                levels.push(Level {
                    blocks: level_blocks,
                    segments,
                    explicit,
                    x,
                    _storage: storage,
                    _reduced: reduced,
                });
                scale *= length as i64;
            }
        }
        Ok(Self { spec, batch, levels, cg, pcg_iterations: settings.pcg.max_iterations })
    }

    /// Records (or runs) one solve of the damped band `band0` with
    /// right-hand side `rhs_scale * rhs`, leaving the solution in `x`.
    #[allow(clippy::too_many_arguments)]
    fn record<const N: usize>(
        &self,
        gpu: &Gpu,
        params: &Params<N>,
        state: &LmState,
        iteration: i32,
        band0: Band,
        rhs: u64,
        rhs_scale: f64,
        x: u64,
    ) -> Result<(), GpuError> {
        let spec = self.spec;
        if let Some(c) = &self.cg {
            let cg = c.cg;
            // Short trajectories of a composed band: one kernel per solve (a
            // thread block per trajectory, on chip), not four launches per CG step.
            if band0.ed == 0 && band0.blocks as usize <= CG_ROWS * CG_THREADS / spec.m() {
                let grid = (self.batch as u32, 1, 1);
                let threads = CG_THREADS as u32;
                launch!(
                    gpu,
                    spec,
                    Kernel::CgFused,
                    grid,
                    threads,
                    params,
                    state,
                    &iteration,
                    &band0,
                    &cg,
                    &rhs,
                    &rhs_scale,
                    &x
                );
                return Ok(());
            }
            let rows = band0.blocks as usize * spec.m();
            let rgrid = (rows.div_ceil(VECTOR_THREADS as usize) as u32, self.batch as u32, 1);
            let tgrid =
                ((band0.blocks as usize * spec.team()).div_ceil(VECTOR_THREADS as usize) as u32, self.batch as u32, 1);
            let bgrid = (self.batch as u32, 1, 1);
            let v = VECTOR_THREADS;
            launch!(gpu, spec, Kernel::CgRows, rgrid, v, params, state, &iteration, &band0, &cg);
            launch!(gpu, spec, Kernel::CgInvert, tgrid, v, params, state, &iteration, &band0, &cg);
            launch!(gpu, spec, Kernel::CgStart, rgrid, v, params, state, &iteration, &band0, &cg, &rhs, &rhs_scale, &x);
            launch!(gpu, spec, Kernel::CgScale, bgrid, v, state, &iteration, &cg);
            launch!(gpu, spec, Kernel::CgResidual, rgrid, v, state, &iteration, &band0, &cg, &rhs, &rhs_scale, &x);
            launch!(gpu, spec, Kernel::CgInit, bgrid, v, state, &iteration, &cg);
            for step in 0..self.pcg_iterations as i32 {
                launch!(gpu, spec, Kernel::CgMatvec, rgrid, v, params, state, &iteration, &band0, &cg, &step);
                launch!(gpu, spec, Kernel::CgAlpha, bgrid, v, state, &iteration, &cg);
                launch!(gpu, spec, Kernel::CgUpdate, rgrid, v, state, &iteration, &band0, &cg, &x, &step);
                launch!(gpu, spec, Kernel::CgBeta, bgrid, v, state, &iteration, &cg, &step);
            }
            return Ok(());
        }
        let tpb = spec.threads_per_block();
        let teams_per_block = tpb / spec.team();
        let mut bands = vec![band0];
        let mut rhss = vec![(rhs, rhs_scale)];
        for (l, level) in self.levels.iter().enumerate() {
            let band = bands[l];
            let (r, scale) = rhss[l];
            let teams = self.batch * level.segments.count as usize;
            let sg = level.segments;
            // Chain levels (no spike rows): their own kernels.
            let factor = if sg.gt != 0 { Kernel::FactorChain } else { Kernel::FactorSegments };
            launch!(
                gpu,
                spec,
                factor,
                grid(teams, teams_per_block),
                tpb,
                params,
                state,
                &iteration,
                &band,
                &sg,
                &r,
                &scale
            );
            if let Some(next) = self.levels.get(l + 1) {
                let (ed, el, rhs_next) = next.explicit.as_ref().expect("deeper levels are explicit");
                let entries = self.batch * next.blocks * spec.m() * spec.m();
                let batch = self.batch as i32;
                let (ped, pel, prhs) = (ptr(gpu, ed), ptr(gpu, el), ptr(gpu, rhs_next));
                launch!(
                    gpu,
                    spec,
                    Kernel::Combine,
                    grid(entries, 256),
                    256,
                    state,
                    &iteration,
                    &batch,
                    &sg,
                    &ped,
                    &pel,
                    &prhs
                );
                bands.push(Band { ed: ped, el: pel, hf: 0, vstep: 0, lambda: 0, batch, blocks: next.blocks as i32 });
                rhss.push((prhs, 1.0));
            }
        }
        for l in (0..self.levels.len()).rev() {
            let level = &self.levels[l];
            let teams = self.batch * level.segments.count as usize;
            let xs = self.levels.get(l + 1).map_or(0, |n| ptr(gpu, n.x.as_ref().expect("deeper levels own x")));
            let xl = level.x.as_ref().map_or(x, |b| ptr(gpu, b));
            let (band, sg, (r, scale)) = (bands[l], level.segments, rhss[l]);
            if sg.gt != 0 {
                let g = grid(teams, teams_per_block);
                launch!(gpu, spec, Kernel::SolveChain, g, tpb, state, &iteration, &band, &sg, &xs, &xl);
                continue;
            }
            launch!(
                gpu,
                spec,
                Kernel::SolveSegments,
                grid(teams, teams_per_block),
                tpb,
                params,
                state,
                &iteration,
                &band,
                &sg,
                &r,
                &scale,
                &xs,
                &xl
            );
        }
        Ok(())
    }

    fn pcg_iterations(&self, gpu: &Gpu) -> Result<Option<Vec<i32>>, GpuError> {
        let Some(c) = &self.cg else { return Ok(None) };
        let counters = &c._i32[1];
        Ok(Some(gpu.stream.clone_dtoh(counters).map_err(GpuError::driver("download"))?))
    }
}

/// LM state buffers on the device.
struct StateBuffers {
    f64s: Vec<CudaSlice<f64>>,
    i32s: Vec<CudaSlice<i32>>,
    state: LmState,
}

impl StateBuffers {
    fn new(arena: &mut Arena, batch: usize, iterations: usize) -> Result<Self, GpuError> {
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

    fn error(&self, gpu: &Gpu) -> Result<Option<SolveError>, GpuError> {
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

fn spec_of<const N: usize>(problem: &Problem<N>, single: bool) -> Result<Spec, GpuError> {
    let spec = Spec { dofs: N, frames_per_block: problem.k, stencils: problem.stencils.len(), single };
    if spec.m() > 31 {
        return Err(GpuError::BlockTooLarge(spec.m()));
    }
    Ok(spec)
}

fn preload(gpu: &Gpu, spec: Spec) -> Result<(), GpuError> {
    for kernel in Kernel::ALL {
        gpu.registry.function(spec, kernel)?;
    }
    Ok(())
}

/// The per-frame targets and pin flags on the device, and the parameters
/// that point at them.
struct ProblemBuffers<const N: usize> {
    params: Params<N>,
    _f64: Vec<CudaSlice<f64>>,
    _pinned: CudaSlice<u8>,
}

impl<const N: usize> ProblemBuffers<N> {
    fn upload(arena: &mut Arena, problem: &Problem<N>, blocks: usize, m: usize) -> Result<Self, GpuError> {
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

/// A solve set up on the device: buffers allocated, targets uploaded, the
/// whole LM captured as one graph. `run` replays it from the initial q.
pub struct DeviceSolve<'g, const N: usize> {
    gpu: &'g Gpu,
    spec: Spec,
    settings: GpuSettings,
    batch: usize,
    q: CudaSlice<f64>,
    state: StateBuffers,
    linear: Linear,
    graph: CudaGraph,
    device_bytes: usize,
    _keep: Vec<CudaSlice<f64>>,
    _targets: ProblemBuffers<N>,
}

impl<'g, const N: usize> DeviceSolve<'g, N> {
    /// Prepares the solve of `problem` from `q0` (B*T*N, frame-major).
    pub fn new(gpu: &'g Gpu, problem: &Problem<N>, q0: &[f64], settings: GpuSettings) -> Result<Self, GpuError> {
        let spec = spec_of(problem, settings.single)?;
        preload(gpu, spec)?;
        let (batch, frames, k) = (problem.batch(), problem.frames(), problem.k);
        let blocks = frames.div_ceil(k);
        let m = spec.m();
        let dim = blocks * m;
        let settings = match settings.backend {
            GpuBackend::Spike => {
                let length = first_segment_length(&settings, batch, blocks, gpu.resident_teams(spec)?);
                GpuSettings { segment_length: length, ..settings }
            }
            _ => settings,
        };
        let need = estimate_bytes(spec, batch, frames, &settings);
        let free = gpu.free_memory()?;
        if need > free {
            return Err(GpuError::OutOfMemory { need_mib: (need >> 20) as u64, free_mib: (free >> 20) as u64 });
        }
        let mut arena = Arena { gpu, bytes: 0 };
        let targets = ProblemBuffers::upload(&mut arena, problem, blocks, m)?;
        let q0d = arena.upload(q0)?;
        let q = arena.zeros::<f64>(q0.len())?;
        let delta = arena.zeros::<f64>(batch * dim)?;
        let g = arena.zeros::<f64>(batch * dim)?;
        let hdiag = arena.zeros::<f64>(batch * dim)?;
        let np = N * (N + 1) / 2;
        let hf = arena.zeros::<f64>(batch * frames * np)?;
        let vstep = arena.zeros::<f64>(batch * frames * N)?;
        let eval_blocks = frames.div_ceil(VECTOR_THREADS as usize);
        let partial = arena.zeros::<f64>(3 * batch * eval_blocks)?;
        let state = StateBuffers::new(&mut arena, batch, settings.lm.iterations)?;
        let linear = Linear::new(&mut arena, spec, batch, blocks, &settings)?;
        let params = targets.params;
        let p = |s: &CudaSlice<f64>| ptr(gpu, s);
        let (pq, pdelta, pg, phd, phf, pvs, ppart) =
            (p(&q), p(&delta), p(&g), p(&hdiag), p(&hf), p(&vstep), p(&partial));
        let st = state.state;
        let band0 =
            Band { ed: 0, el: 0, hf: phf, vstep: pvs, lambda: st.lambda, batch: batch as i32, blocks: blocks as i32 };
        let rule = settings.lm.rule();
        let iterations = settings.lm.iterations as i32;
        let padded = batch * blocks * k;
        let egrid = (eval_blocks as u32, batch as u32, 1);
        let eval_per = eval_blocks as i32;

        gpu.stream.synchronize().map_err(GpuError::driver("upload"))?;
        gpu.stream
            .begin_capture(CUstreamCaptureMode::CU_STREAM_CAPTURE_MODE_RELAXED)
            .map_err(GpuError::driver("graph capture"))?;
        let mut q = q;
        let mut delta = delta;
        let captured = (|| -> Result<(), GpuError> {
            gpu.stream.memcpy_dtod(&q0d, &mut q).map_err(GpuError::driver("copy"))?;
            // Warm starts (pcg) begin from zero in every solve, as on the CPU.
            gpu.stream.memset_zeros(&mut delta).map_err(GpuError::driver("memset"))?;
            let b32 = batch as i32;
            launch!(gpu, spec, Kernel::LmReset, grid(batch, 64), 64, &st, &b32, &rule);
            let (start, null) = (-1i32, 0u64);
            launch!(
                gpu,
                spec,
                Kernel::Evaluate,
                egrid,
                VECTOR_THREADS,
                &params,
                &st,
                &start,
                &pq,
                &null,
                &null,
                &null,
                &ppart
            );
            launch!(
                gpu,
                spec,
                Kernel::Accept,
                (batch as u32, 1, 1),
                VECTOR_THREADS,
                &params,
                &st,
                &start,
                &iterations,
                &rule,
                &ppart,
                &eval_per
            );
            for it in 0..iterations {
                launch!(
                    gpu,
                    spec,
                    Kernel::FrameSystems,
                    grid(padded, 128),
                    128,
                    &params,
                    &st,
                    &it,
                    &pq,
                    &phf,
                    &pvs,
                    &pg,
                    &phd
                );
                linear.record(gpu, &params, &st, it, band0, pg, -1.0, pdelta)?;
                launch!(
                    gpu,
                    spec,
                    Kernel::Evaluate,
                    egrid,
                    VECTOR_THREADS,
                    &params,
                    &st,
                    &it,
                    &pq,
                    &pdelta,
                    &pg,
                    &phd,
                    &ppart
                );
                launch!(
                    gpu,
                    spec,
                    Kernel::Accept,
                    (batch as u32, 1, 1),
                    VECTOR_THREADS,
                    &params,
                    &st,
                    &it,
                    &iterations,
                    &rule,
                    &ppart,
                    &eval_per
                );
                if rule.tolerance > 0.0 {
                    launch!(gpu, spec, Kernel::ConvergeCheck, (1, 1, 1), 256, &params, &st, &it, &rule);
                }
                launch!(
                    gpu,
                    spec,
                    Kernel::ApplyStep,
                    grid(batch * frames * N, 256),
                    256,
                    &params,
                    &st,
                    &it,
                    &pq,
                    &pdelta
                );
            }
            Ok(())
        })();
        // End the capture even after a failed launch, so the stream stays usable.
        let graph =
            gpu.stream.end_capture(CUgraphInstantiate_flags(0)).map_err(GpuError::driver("graph instantiation"));
        captured?;
        let graph = graph?.ok_or(GpuError::Driver { what: "graph capture", error: "empty graph".into() })?;
        Ok(Self {
            gpu,
            spec,
            settings,
            batch,
            q,
            state,
            linear,
            graph,
            device_bytes: arena.bytes,
            _keep: vec![q0d, delta, g, hdiag, hf, vstep, partial],
            _targets: targets,
        })
    }

    /// Runs the whole solve (one graph launch) and waits for it.
    pub fn run(&self) -> Result<(), GpuError> {
        self.graph.launch().map_err(GpuError::driver("graph launch"))?;
        self.gpu.stream.synchronize().map_err(GpuError::driver("solve"))
    }

    /// Device time of `repeats` replays after `warmups`, in seconds each.
    pub fn time_replays(&self, warmups: usize, repeats: usize) -> Result<Vec<f64>, GpuError> {
        for _ in 0..warmups {
            self.run()?;
        }
        let mut times = Vec::with_capacity(repeats);
        for _ in 0..repeats {
            let timing = Some(CUevent_flags::CU_EVENT_DEFAULT);
            let start = self.gpu.stream.record_event(timing).map_err(GpuError::driver("event"))?;
            self.graph.launch().map_err(GpuError::driver("graph launch"))?;
            let end = self.gpu.stream.record_event(timing).map_err(GpuError::driver("event"))?;
            let ms = start.elapsed_ms(&end).map_err(GpuError::driver("event timing"))?;
            times.push(ms as f64 / 1e3);
        }
        Ok(times)
    }

    /// Bytes this solve allocated on the device.
    pub fn device_bytes(&self) -> usize {
        self.device_bytes
    }

    /// spike: superblocks per segment at the first level (as chosen for
    /// this problem, see [`first_segment_length`]) and at the deeper ones.
    pub fn spike_segments(&self) -> Option<[usize; 2]> {
        (self.settings.backend == GpuBackend::Spike)
            .then_some([self.settings.segment_length, self.settings.deep_segment_length])
    }

    pub fn spec(&self) -> Spec {
        self.spec
    }

    /// Copies the solution into `q` and returns the LM record, or the
    /// pivot error the factorization reported.
    pub fn read(&self, q: &mut [f64]) -> Result<LmReport, GpuError> {
        if let Some(e) = self.state.error(self.gpu)? {
            return Err(e.into());
        }
        let stream = &self.gpu.stream;
        let dl = |e| GpuError::driver("download")(e);
        stream.memcpy_dtoh(&self.q, q).map_err(dl)?;
        let trace = stream.clone_dtoh(&self.state.f64s[3]).map_err(dl)?;
        let damping = stream.clone_dtoh(&self.state.f64s[4]).map_err(dl)?;
        let accepted = stream.clone_dtoh(&self.state.i32s[2]).map_err(dl)?;
        let done = stream.clone_dtoh(&self.state.i32s[1]).map_err(dl)?[0];
        let iterations = if done > 0 { done as usize } else { self.settings.lm.iterations };
        let b = self.batch;
        let mut report = LmReport { iterations, ..Default::default() };
        report.cost_trace = (0..=iterations).map(|i| trace[i * b..(i + 1) * b].to_vec()).collect();
        report.damping = (0..iterations).map(|i| damping[i * b..(i + 1) * b].to_vec()).collect();
        report.accepted =
            (0..iterations).map(|i| accepted[i * b..(i + 1) * b].iter().map(|&a| a != 0).collect()).collect();
        Ok(report)
    }

    /// CG iterations per trajectory over the whole solve (pcg only).
    pub fn pcg_iterations(&self) -> Result<Option<Vec<i32>>, GpuError> {
        self.linear.pcg_iterations(self.gpu)
    }
}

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
    let targets = ProblemBuffers::upload(&mut arena, problem, blocks, spec.m())?;
    let params = targets.params;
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

fn estimate_bytes(spec: Spec, batch: usize, frames: usize, settings: &GpuSettings) -> usize {
    let (n, m, rb) = (spec.dofs, spec.m(), spec.real_bytes());
    let blocks = frames.div_ceil(spec.frames_per_block);
    let per_frame = 8 * (8 + 2 * n + n * (n + 1) / 2 + n) + 1;
    let vectors = 3 * blocks * m * 8;
    let linear = match settings.backend {
        // r and dir twice, z, A dir and the composed rows; the preconditioner.
        GpuBackend::Pcg => (6 + n + 2 * spec.frames_per_block) * blocks * m * 8 + blocks * m * (m + 1) / 2 * rb,
        _ => segment_levels(blocks, settings)
            .iter()
            .enumerate()
            .map(|(l, s)| {
                // Factors; 3 m x m blocks and 2 vectors per segment; a chain level's G and u per
                // block; deeper levels' explicit band, rhs and x.
                let factors = s.blocks * m * (m + 1) / 2 * rb;
                let reduced = if s.count > 1 { s.count * (3 * m * m * rb + 2 * m * 8) } else { 0 };
                let walk = if s.chain { s.blocks * (m * m * rb + m * 8) } else { 0 };
                let explicit = if l > 0 { s.blocks * (2 * m * m * rb + 2 * m * 8) } else { 0 };
                factors + reduced + walk + explicit
            })
            .sum(),
    };
    batch * (frames * per_frame + vectors + linear) + (64 << 20)
}

/// Solves explicit bands on the device: (A + lambda_b diag A) x = rhs for
/// every trajectory b (the oracle tests' entry point).
pub fn band_solve<const N: usize>(
    gpu: &Gpu,
    a: &BlockTridiagonal,
    lambda: &[f64],
    rhs: &[f64],
    settings: GpuSettings,
) -> Result<Vec<f64>, GpuError> {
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
    let st = state.state;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_chains_get_shorter_first_segments_while_the_card_holds_them() {
        let settings = GpuSettings::new(GpuBackend::Spike);
        // An H100 holds 3168 teams of the sample's specialization (132 SMs x 6 blocks x 4).
        let length = |batch, blocks| first_segment_length(&settings, batch, blocks, 3168);
        assert_eq!(length(4, 60), 4, "T = 120: 60 blocks each");
        assert_eq!(length(4, 480), 4, "T = 960");
        assert_eq!(length(4, 3840), 8, "T = 7680: 3840 teams of 4 would not fit, 1920 of 8 do");
        assert_eq!(length(4, 30720), 16, "T = 61440: fills the card at the longest length");
        assert_eq!(length(1, 539_904), 16, "the sample at 1152x912");
        let short = GpuSettings { segment_length: 3, deep_segment_length: 2, ..settings };
        assert_eq!(first_segment_length(&short, 1, 10, 3168), 3, "never below the deeper levels' length");
    }
}
