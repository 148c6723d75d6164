//! The device's linear backends: their buffers for B trajectories of a
//! chain of blocks, and the kernels that solve the damped band once,
//! recorded into the LM's graph (or run alone, as `band_solve` does).

use cudarc::driver::{CudaSlice, PushKernelArg};

use super::abi::{Band, Cg, LmState, Params, Segments};
use super::arena::{Arena, ptr};
use super::kernels::{Kernel, VECTOR_THREADS, grid, launch};
use super::registry::{CG_ROWS, CG_THREADS, Spec};
use super::settings::{GpuBackend, GpuSettings};
use super::{Gpu, GpuError};

/// The shape of one level of the segment recursion: its blocks, cut into
/// `count` segments of `length`. A chain level (one segment, or a twisted
/// pair walking towards their separator) keeps G and u for its solve.
pub(super) struct LevelShape {
    pub(super) blocks: usize,
    pub(super) length: usize,
    pub(super) count: usize,
    pub(super) chain: bool,
}

/// The recursion's levels for chains of `blocks` blocks, down to the level
/// that is one segment. direct: block Thomas from both ends (the twisted
/// factorization: two teams eliminate towards the middle block, level 1),
/// one segment for chains of fewer than 3 blocks.
pub(super) fn segment_levels(blocks: usize, settings: &GpuSettings) -> Vec<LevelShape> {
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
pub(super) fn first_segment_length(
    settings: &GpuSettings,
    batch: usize,
    blocks: usize,
    resident_teams: usize,
) -> usize {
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
pub(super) struct Linear {
    spec: Spec,
    batch: usize,
    levels: Vec<Level>,
    cg: Option<CgBuffers>,
    pcg_iterations: usize,
}

impl Linear {
    pub(super) fn new(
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
    pub(super) fn record<const N: usize>(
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

    pub(super) fn pcg_iterations(&self, gpu: &Gpu) -> Result<Option<Vec<i32>>, GpuError> {
        let Some(c) = &self.cg else { return Ok(None) };
        let counters = &c._i32[1];
        Ok(Some(gpu.stream.clone_dtoh(counters).map_err(GpuError::driver("download"))?))
    }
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
