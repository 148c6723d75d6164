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
use crate::solve::PcgSettings;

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
    let mut length = settings.segment_length;
    let mut levels = Vec::new();
    let mut level_blocks = blocks;
    loop {
        let count = level_blocks.div_ceil(length).max(1);
        levels.push(LevelShape { blocks: level_blocks, length, count, chain: count == 1 });
        if count == 1 {
            return levels;
        }
        level_blocks = count - 1;
        length = settings.deep_segment_length;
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
    let floor = settings.deep_segment_length;
    let mut length = settings.segment_length;
    while length / 2 >= floor && batch * blocks.div_ceil(length / 2) <= resident_teams {
        length /= 2;
    }
    length
}

/// One level of the segment recursion (level 0 is the LM's band).
struct Level {
    blocks: usize,
    length: usize,
    count: usize,
    /// Block j of this level is level-0 block (j + 1) origin_scale - 1.
    origin_scale: i64,
    /// The Cholesky factor of each block, lower-packed.
    factors: CudaSlice<u8>,
    /// A chain level's walk back (G_i and u_i per block).
    walk: Option<Walk>,
    /// A level of several segments: what each contributes to the reduced
    /// system on the separators.
    separators: Option<Separators>,
    /// Deeper levels: their explicit band, right-hand side and solution.
    explicit: Option<Explicit>,
}

/// G_i and u_i per block (`gt` and `u` of `Segments` in kernels/segments.cu).
struct Walk {
    g: CudaSlice<u8>,
    u: CudaSlice<f64>,
}

/// Per segment: three m x m blocks and two vectors (`sr`, `sl`, `sc`, `rr`
/// and `rl` of `Segments` in kernels/segments.cu).
struct Separators {
    sr: CudaSlice<u8>,
    sl: CudaSlice<u8>,
    sc: CudaSlice<u8>,
    rr: CudaSlice<f64>,
    rl: CudaSlice<f64>,
}

/// A deeper level's band (D and L blocks), right-hand side and solution.
struct Explicit {
    diag: CudaSlice<u8>,
    lower: CudaSlice<u8>,
    rhs: CudaSlice<f64>,
    x: CudaSlice<f64>,
}

impl Level {
    /// The kernels' view of this level.
    fn segments(&self, gpu: &Gpu) -> Segments {
        let (gt, u) = self.walk.as_ref().map_or((0, 0), |w| (ptr(gpu, &w.g), ptr(gpu, &w.u)));
        let [sr, sl, sc, rr, rl] = self
            .separators
            .as_ref()
            .map_or([0; 5], |s| [ptr(gpu, &s.sr), ptr(gpu, &s.sl), ptr(gpu, &s.sc), ptr(gpu, &s.rr), ptr(gpu, &s.rl)]);
        Segments {
            length: self.length as i32,
            count: self.count as i32,
            origin_scale: self.origin_scale,
            c: ptr(gpu, &self.factors),
            sr,
            sl,
            sc,
            rr,
            rl,
            gt,
            u,
        }
    }
}

/// pcg's buffers (what each holds: `Cg` in kernels/pcg.cu).
struct CgBuffers {
    r: CudaSlice<f64>,
    dir: CudaSlice<f64>,
    z: CudaSlice<f64>,
    ad: CudaSlice<f64>,
    partial: CudaSlice<f64>,
    rows: CudaSlice<f64>,
    rz: CudaSlice<f64>,
    alpha: CudaSlice<f64>,
    beta: CudaSlice<f64>,
    target: CudaSlice<f64>,
    active: CudaSlice<i32>,
    iterations: CudaSlice<i32>,
    pc: CudaSlice<u8>,
    max_iterations: i32,
    tolerance: f64,
    blocks_x: i32,
    n: i64,
}

impl CgBuffers {
    fn new(arena: &mut Arena, spec: Spec, batch: usize, blocks: usize, pcg: &PcgSettings) -> Result<Self, GpuError> {
        let (m, rb) = (spec.m(), spec.real_bytes());
        let n = batch * blocks * m;
        let blocks_x = (blocks * m).div_ceil(VECTOR_THREADS as usize);
        Ok(Self {
            // r and dir twice (this step's and the next).
            r: arena.zeros::<f64>(2 * n)?,
            dir: arena.zeros::<f64>(2 * n)?,
            z: arena.zeros::<f64>(n)?,
            ad: arena.zeros::<f64>(n)?,
            partial: arena.zeros::<f64>(3 * batch * blocks_x)?,
            // The composed band's rows: a frame's joints and its joint's
            // couplings to the frames_per_block frames either side.
            rows: arena.zeros::<f64>((spec.dofs + 2 * spec.frames_per_block) * n)?,
            rz: arena.zeros::<f64>(batch)?,
            alpha: arena.zeros::<f64>(batch)?,
            beta: arena.zeros::<f64>(batch)?,
            target: arena.zeros::<f64>(batch)?,
            active: arena.zeros::<i32>(batch)?,
            iterations: arena.zeros::<i32>(batch)?,
            pc: arena.zeros::<u8>(batch * blocks * m * (m + 1) / 2 * rb)?,
            max_iterations: pcg.max_iterations as i32,
            tolerance: pcg.tolerance,
            blocks_x: blocks_x as i32,
            n: n as i64,
        })
    }

    /// The kernels' view of the buffers.
    fn abi(&self, gpu: &Gpu) -> Cg {
        Cg {
            pc: ptr(gpu, &self.pc),
            rows: ptr(gpu, &self.rows),
            r: ptr(gpu, &self.r),
            dir: ptr(gpu, &self.dir),
            z: ptr(gpu, &self.z),
            ad: ptr(gpu, &self.ad),
            partial: ptr(gpu, &self.partial),
            rz: ptr(gpu, &self.rz),
            alpha: ptr(gpu, &self.alpha),
            beta: ptr(gpu, &self.beta),
            target: ptr(gpu, &self.target),
            active: ptr(gpu, &self.active),
            iterations: ptr(gpu, &self.iterations),
            max_iterations: self.max_iterations,
            tolerance: self.tolerance,
            blocks_x: self.blocks_x,
            n: self.n,
        }
    }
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
            cg = Some(CgBuffers::new(arena, spec, batch, blocks, &settings.pcg)?);
        } else {
            let mut scale = 1i64;
            for LevelShape { blocks: level_blocks, length, count, chain } in segment_levels(blocks, settings) {
                let factors = arena.zeros::<u8>(batch * level_blocks * m * (m + 1) / 2 * rb)?;
                let walk = if chain {
                    Some(Walk {
                        g: arena.zeros::<u8>(batch * level_blocks * m * m * rb)?,
                        u: arena.zeros::<f64>(batch * level_blocks * m)?,
                    })
                } else {
                    None
                };
                let separators = if count > 1 {
                    Some(Separators {
                        sr: arena.zeros::<u8>(batch * count * m * m * rb)?,
                        sl: arena.zeros::<u8>(batch * count * m * m * rb)?,
                        sc: arena.zeros::<u8>(batch * count * m * m * rb)?,
                        rr: arena.zeros::<f64>(batch * count * m)?,
                        rl: arena.zeros::<f64>(batch * count * m)?,
                    })
                } else {
                    None
                };
                let explicit = if levels.is_empty() {
                    None
                } else {
                    Some(Explicit {
                        diag: arena.zeros::<u8>(batch * level_blocks * m * m * rb)?,
                        lower: arena.zeros::<u8>(batch * level_blocks * m * m * rb)?,
                        rhs: arena.zeros::<f64>(batch * level_blocks * m)?,
                        x: arena.zeros::<f64>(batch * level_blocks * m)?,
                    })
                };
                let origin_scale = scale;
                levels.push(Level {
                    blocks: level_blocks,
                    length,
                    count,
                    origin_scale,
                    factors,
                    walk,
                    separators,
                    explicit,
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
            let cg = c.abi(gpu);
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
            let teams = self.batch * level.count;
            let sg = level.segments(gpu);
            // Chain levels (no spike rows): their own kernels.
            let factor = if level.walk.is_some() { Kernel::FactorChain } else { Kernel::FactorSegments };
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
                let Explicit { diag: ed, lower: el, rhs: rhs_next, .. } =
                    next.explicit.as_ref().expect("deeper levels are explicit");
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
            let teams = self.batch * level.count;
            let xs = self
                .levels
                .get(l + 1)
                .map_or(0, |n| ptr(gpu, &n.explicit.as_ref().expect("deeper levels are explicit").x));
            let xl = level.explicit.as_ref().map_or(x, |e| ptr(gpu, &e.x));
            let (band, sg, (r, scale)) = (bands[l], level.segments(gpu), rhss[l]);
            if level.walk.is_some() {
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
        Ok(Some(gpu.stream.clone_dtoh(&c.iterations).map_err(GpuError::driver("download"))?))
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
