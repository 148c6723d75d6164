//! Device-resident LM: every iteration (per-frame systems, the linear
//! solve, trial evaluation, per-trajectory acceptance) is a kernel on one
//! stream, the whole fixed-iteration solve is captured once as a CUDA
//! graph and replayed; the host only reads the result.

use cudarc::driver::sys::{CUevent_flags, CUgraphInstantiate_flags, CUstreamCaptureMode};
use cudarc::driver::{CudaGraph, CudaSlice, PinnedHostSlice, PushKernelArg};

use super::abi::{Approach, Band, Params};
use super::arena::{Arena, ptr};
use super::kernels::{Kernel, VECTOR_THREADS, grid, launch};
use super::linear::{Linear, first_segment_length, segment_levels};
use super::problem::{ProblemBuffers, spec_of};
use super::registry::Spec;
use super::settings::{GpuBackend, GpuSettings};
use super::state::StateBuffers;
use super::{Gpu, GpuError};
use crate::problem::{APPROACH_CAP_M, FrameApproach, Problem};
use crate::solve::LmReport;

pub(super) fn preload(gpu: &Gpu, spec: Spec) -> Result<(), GpuError> {
    for kernel in Kernel::ALL {
        gpu.registry.function(spec, kernel)?;
    }
    Ok(())
}

/// The LM's vectors on the device; q, delta, the gradient and diag(H) in
/// the band layout (trajectory b, frame f, joint j at b dim + f N + j).
struct LmBuffers {
    /// The initial q, which every replay starts from.
    q0: CudaSlice<f64>,
    q: CudaSlice<f64>,
    delta: CudaSlice<f64>,
    gradient: CudaSlice<f64>,
    h_diag: CudaSlice<f64>,
    /// Each frame's Gauss-Newton block, lower-packed.
    hf: CudaSlice<f64>,
    /// The active velocity-limit steps' curvature, per frame and joint.
    vstep: CudaSlice<f64>,
    /// evaluate's per-thread-block sums, read by accept.
    partial: CudaSlice<f64>,
}

/// A solve set up on the device: buffers allocated, targets uploaded, the
/// whole LM captured as one graph. `run` replays it from the initial q.
pub struct DeviceSolve<'g, const N: usize> {
    gpu: &'g Gpu,
    spec: Spec,
    settings: GpuSettings,
    asked: GpuSettings,
    batch: usize,
    frames: usize,
    buffers: LmBuffers,
    state: StateBuffers,
    linear: Linear,
    /// The solve in chunks of iterations, replayed in order; with a
    /// tolerance the host stops after the chunk in which the device converged.
    graphs: Vec<CudaGraph>,
    device_bytes: usize,
    /// Read by the graph's kernels; refilled by `reload`.
    targets: ProblemBuffers,
    /// The kernels' parameters, pointing at `targets`.
    params: Params<N>,
    /// The solution's way back once the solve is reloaded: page-locked, it
    /// comes back at the bus's speed, where a one-off solve would spend
    /// more on allocating it than it saves.
    pinned: Option<PinnedHostSlice<f64>>,
}

impl<'g, const N: usize> DeviceSolve<'g, N> {
    /// Prepares the solve of `problem` from `q0` (B*T*N, frame-major).
    /// Settings out of range are an error ([`GpuSettings::validate`]).
    pub fn new(gpu: &'g Gpu, problem: &Problem<N>, q0: &[f64], settings: GpuSettings) -> Result<Self, GpuError> {
        let mut solve = Self::prepare(gpu, problem, settings)?;
        solve.start_from(q0)?;
        Ok(solve)
    }

    /// [`Self::new`] but for the start, which [`Self::start_from`] gives
    /// (so that the device is set up while the host computes it).
    pub fn prepare(gpu: &'g Gpu, problem: &Problem<N>, settings: GpuSettings) -> Result<Self, GpuError> {
        settings.validate()?;
        let spec = spec_of(problem, settings.single)?;
        preload(gpu, spec)?;
        let (batch, frames, k) = (problem.batch(), problem.frames(), problem.k);
        let blocks = frames.div_ceil(k);
        let m = spec.m();
        let dim = blocks * m;
        let asked = settings;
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
        let (targets, params) = ProblemBuffers::upload(&mut arena, problem, blocks, m)?;
        let np = N * (N + 1) / 2;
        let eval_blocks = frames.div_ceil(VECTOR_THREADS as usize);
        let buffers = LmBuffers {
            q0: arena.zeros::<f64>(batch * frames * N)?,
            q: arena.zeros::<f64>(batch * frames * N)?,
            delta: arena.zeros::<f64>(batch * dim)?,
            gradient: arena.zeros::<f64>(batch * dim)?,
            h_diag: arena.zeros::<f64>(batch * dim)?,
            hf: arena.zeros::<f64>(batch * frames * np)?,
            vstep: arena.zeros::<f64>(batch * frames * N)?,
            partial: arena.zeros::<f64>(3 * batch * eval_blocks)?,
        };
        let state = StateBuffers::new(&mut arena, batch, settings.lm.iterations)?;
        let linear = Linear::new(&mut arena, spec, batch, blocks, &settings)?;
        let mut solve = Self {
            gpu,
            spec,
            settings,
            asked,
            batch,
            frames,
            buffers,
            state,
            linear,
            graphs: Vec::new(),
            device_bytes: arena.bytes,
            targets,
            params,
            pinned: None,
        };
        gpu.stream.synchronize().map_err(GpuError::driver("upload"))?;
        solve.graphs = solve.capture(&params)?;
        Ok(solve)
    }

    /// The start of the next solve: q0 (B*T*N, frame-major), uploaded.
    pub fn start_from(&mut self, q0: &[f64]) -> Result<(), GpuError> {
        assert_eq!(q0.len(), self.batch * self.frames * N, "a start of another shape than the solve's");
        self.gpu.stream.memcpy_htod(q0, &mut self.buffers.q0).map_err(GpuError::driver("upload"))
    }

    /// Points this solve at `problem` where the problem has the shape it
    /// was set up for (a re-posed part: the same frames, pairs and fields),
    /// uploading its targets into the buffers and capturing the graphs
    /// again; false, with the solve unchanged, where it does not fit. The
    /// start follows with [`Self::start_from`].
    pub fn reload(&mut self, problem: &Problem<N>) -> Result<bool, GpuError> {
        let fits = spec_of(problem, self.settings.single)? == self.spec
            && problem.batch() == self.batch
            && problem.frames() == self.frames;
        if !fits {
            return Ok(false);
        }
        let blocks = self.frames.div_ceil(self.spec.frames_per_block);
        let Some(params) = self.targets.refill(self.gpu, problem, blocks, self.spec.m())? else {
            return Ok(false);
        };
        // The kernels' parameters are part of the captured launches.
        self.graphs = self.capture(&params)?;
        self.params = params;
        if self.pinned.is_none() {
            // SAFETY: every value is written by read's copy before it is read.
            let pinned = unsafe { self.gpu.ctx.alloc_pinned_with_flags::<f64>(self.buffers.q0.len(), 0) };
            self.pinned = Some(pinned.map_err(GpuError::driver("page-locked allocation"))?);
        }
        Ok(true)
    }

    /// The solve as graphs, chunk by chunk (see [`chunks`]).
    fn capture(&mut self, params: &Params<N>) -> Result<Vec<CudaGraph>, GpuError> {
        let Self { gpu, spec, settings, batch, frames, buffers, state, linear, .. } = self;
        let (gpu, spec, batch, frames) = (*gpu, *spec, *batch, *frames);
        let k = spec.frames_per_block;
        let blocks = frames.div_ceil(k);
        let eval_blocks = frames.div_ceil(VECTOR_THREADS as usize);
        let b = &*buffers;
        let p = |s: &CudaSlice<f64>| ptr(gpu, s);
        let (pq, pdelta, pg, phd, phf, pvs, ppart) =
            (p(&b.q), p(&b.delta), p(&b.gradient), p(&b.h_diag), p(&b.hf), p(&b.vstep), p(&b.partial));
        let st = state.abi(gpu);
        let band0 =
            Band { ed: 0, el: 0, hf: phf, vstep: pvs, lambda: st.lambda, batch: batch as i32, blocks: blocks as i32 };
        let rule = settings.lm.rule();
        let iterations = settings.lm.iterations as i32;
        let padded = batch * blocks * k;
        let egrid = (eval_blocks as u32, batch as u32, 1);
        let eval_per = eval_blocks as i32;
        let b32 = batch as i32;
        let (start, null) = (-1i32, 0u64);
        // The trial cost at q + scale delta (delta 0: at q) and the decision on it, for iteration `it`.
        let evaluate = |it: i32, delta: u64, scale: &f64, g: u64, hd: u64| -> Result<(), GpuError> {
            launch!(
                gpu,
                spec,
                Kernel::Evaluate,
                egrid,
                VECTOR_THREADS,
                params,
                &st,
                &it,
                &pq,
                &delta,
                scale,
                &g,
                &hd,
                &ppart
            );
            Ok(())
        };
        let accept = |it: i32| -> Result<(), GpuError> {
            let one_per_trajectory = (batch as u32, 1, 1);
            launch!(
                gpu,
                spec,
                Kernel::Accept,
                one_per_trajectory,
                VECTOR_THREADS,
                params,
                &st,
                &it,
                &iterations,
                &rule,
                &ppart,
                &eval_per
            );
            Ok(())
        };
        // One LM iteration's launches, for iteration `it`.
        let iteration = |it: i32| -> Result<(), GpuError> {
            launch!(
                gpu,
                spec,
                Kernel::FrameSystems,
                grid(padded, 128),
                128,
                params,
                &st,
                &it,
                &pq,
                &phf,
                &pvs,
                &pg,
                &phd
            );
            linear.record(gpu, params, &st, it, band0, pg, -1.0, pdelta)?;
            evaluate(it, pdelta, &1.0, pg, phd)?;
            accept(it)?;
            // Shorter steps along a rejected one; trajectories that took theirs skip them.
            let steps: Vec<f64> = rule.backtrack_steps().collect();
            for (k, scale) in steps.iter().enumerate() {
                let last = (k + 1 == steps.len()) as i32;
                evaluate(it, pdelta, scale, pg, phd)?;
                launch!(
                    gpu,
                    spec,
                    Kernel::Backtrack,
                    (batch as u32, 1, 1),
                    VECTOR_THREADS,
                    params,
                    &st,
                    &it,
                    &rule,
                    scale,
                    &last,
                    &ppart,
                    &eval_per
                );
            }
            launch!(gpu, spec, Kernel::ConvergeCheck, (1, 1, 1), 256, params, &st, &it, &rule);
            launch!(gpu, spec, Kernel::ApplyStep, grid(batch * frames * N, 256), 256, params, &st, &it, &pq, &pdelta);
            Ok(())
        };
        let chunks = chunks(settings.lm.iterations, rule.tolerance > 0.0);
        let mut graphs = Vec::with_capacity(chunks.len());
        for (c, range) in chunks.iter().enumerate() {
            graphs.push(capture(gpu, || {
                if c == 0 {
                    gpu.stream.memcpy_dtod(&buffers.q0, &mut buffers.q).map_err(GpuError::driver("copy"))?;
                    // Warm starts (pcg) begin from zero in every solve, as on the CPU.
                    gpu.stream.memset_zeros(&mut buffers.delta).map_err(GpuError::driver("memset"))?;
                    launch!(gpu, spec, Kernel::LmReset, grid(batch, 64), 64, &st, &b32, &rule);
                    evaluate(start, null, &1.0, null, null)?;
                    accept(start)?;
                }
                range.clone().try_for_each(|it| iteration(it as i32))
            })?);
        }
        Ok(graphs)
    }

    /// Runs the solve (the chunks' graphs until converged or the last) and waits for it.
    pub fn run(&self) -> Result<(), GpuError> {
        for (c, graph) in self.graphs.iter().enumerate() {
            graph.launch().map_err(GpuError::driver("graph launch"))?;
            // Reading the flag waits for the chunk: one round trip per chunk, none per iteration.
            if c + 1 < self.graphs.len() && self.state.done(self.gpu)? > 0 {
                break;
            }
        }
        self.gpu.stream.synchronize().map_err(GpuError::driver("solve"))
    }

    /// Device time of `repeats` solves after `warmups`, in seconds each.
    pub fn time_replays(&self, warmups: usize, repeats: usize) -> Result<Vec<f64>, GpuError> {
        for _ in 0..warmups {
            self.run()?;
        }
        let mut times = Vec::with_capacity(repeats);
        for _ in 0..repeats {
            let timing = Some(CUevent_flags::CU_EVENT_DEFAULT);
            let start = self.gpu.stream.record_event(timing).map_err(GpuError::driver("event"))?;
            self.run()?;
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
    pub fn read(&mut self, q: &mut [f64]) -> Result<LmReport, GpuError> {
        if let Some(e) = self.state.error(self.gpu)? {
            return Err(e.into());
        }
        let download = GpuError::driver("download");
        match &mut self.pinned {
            None => self.gpu.stream.memcpy_dtoh(&self.buffers.q, q).map_err(download)?,
            Some(pinned) => {
                self.gpu.stream.memcpy_dtoh(&self.buffers.q, pinned).map_err(&download)?;
                // The copy is asynchronous, and with event tracking off (one stream) the
                // slice's own event is never recorded: wait for the stream itself.
                self.gpu.stream.synchronize().map_err(&download)?;
                q.copy_from_slice(pinned.as_slice().map_err(download)?);
            }
        }
        self.state.report(self.gpu, self.batch, self.settings.lm.iterations)
    }

    /// Every frame's closest approaches at the solution (up to
    /// [`APPROACH_CAP_M`]), measured where q is; `None` without clearance pairs.
    pub fn approaches(&self) -> Result<Option<Vec<FrameApproach>>, GpuError> {
        if self.params.n_pairs == 0 {
            return Ok(None);
        }
        let (gpu, n) = (self.gpu, self.batch * self.frames);
        let mut arena = Arena { gpu, bytes: 0 };
        let out = arena.zeros::<Approach>(n)?;
        let (pq, pout) = (ptr(gpu, &self.buffers.q), ptr(gpu, &out));
        launch!(gpu, self.spec, Kernel::Approaches, grid(n, 128), 128, &self.params, &pq, &APPROACH_CAP_M, &pout);
        let download = GpuError::driver("download");
        let records = gpu.stream.clone_dtoh(&out).map_err(&download)?;
        gpu.stream.synchronize().map_err(download)?;
        Ok(Some(records.iter().map(Approach::frame).collect()))
    }

    /// Whether this solve was set up with `settings` (as asked, before the
    /// segment length was fitted to the card).
    pub fn has_settings(&self, settings: &GpuSettings) -> bool {
        *settings == self.asked
    }

    /// CG iterations per trajectory over the whole solve (pcg only).
    pub fn pcg_iterations(&self) -> Result<Option<Vec<i32>>, GpuError> {
        self.linear.pcg_iterations(self.gpu)
    }
}

impl<const N: usize> Drop for DeviceSolve<'_, N> {
    fn drop(&mut self) {
        // A kept solve may end on another thread than it was made on: its
        // graphs are destroyed in the context (the allocations bind it themselves).
        let _ = self.gpu.ctx.bind_to_thread();
    }
}

/// Iterations per captured chunk when a tolerance can end the solve early:
/// short enough that a converged solve replays few skipped iterations, long
/// enough that the host's check per chunk costs nothing next to it.
const CHUNK_ITERATIONS: usize = 2;

/// The iteration ranges captured as one graph each: all in one without a
/// tolerance (the fixed protocol), chunks of [`CHUNK_ITERATIONS`] with one.
fn chunks(iterations: usize, tolerance: bool) -> Vec<std::ops::Range<usize>> {
    let step = if tolerance { CHUNK_ITERATIONS } else { iterations };
    (0..iterations).step_by(step).map(|a| a..(a + step).min(iterations)).collect()
}

/// Captures the launches `record` makes on the stream as one graph. The
/// capture ends even after a failed launch, so the stream stays usable.
fn capture(gpu: &Gpu, record: impl FnOnce() -> Result<(), GpuError>) -> Result<CudaGraph, GpuError> {
    gpu.stream
        .begin_capture(CUstreamCaptureMode::CU_STREAM_CAPTURE_MODE_RELAXED)
        .map_err(GpuError::driver("graph capture"))?;
    let recorded = record();
    let graph = gpu.stream.end_capture(CUgraphInstantiate_flags(0)).map_err(GpuError::driver("graph instantiation"));
    recorded?;
    graph?.ok_or(GpuError::Driver { what: "graph capture", error: "empty graph".into() })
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

#[cfg(test)]
mod tests {
    use super::chunks;

    #[test]
    fn the_protocol_is_one_graph_and_a_tolerance_cuts_chunks() {
        assert_eq!(chunks(32, false), vec![0..32]);
        assert_eq!(chunks(5, true), vec![0..2, 2..4, 4..5]);
        assert_eq!(chunks(1, true), vec![0..1]);
    }
}
