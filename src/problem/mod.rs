//! The whole-trajectory least-squares problem: per-frame and temporal
//! residuals, their cost, and the Gauss-Newton system assembled straight
//! into the reblocked block-tridiagonal band (no global Jacobian).

mod approach;
mod clearance;
mod clearance_memo;
mod clearance_track;
mod weights;

pub use approach::{APPROACH_CAP_M, FrameApproach};
pub use clearance::{Clearance, MAX_CAPSULES, Margins, Other, Pair, PairState, TooManyCapsules, hinge};
pub use clearance_track::PairTrack;
pub use weights::{WeightError, Weights};

use std::sync::Arc;

use nalgebra::{Point3, SMatrix, SVector, Vector3};
use rayon::prelude::*;

use crate::band::BlockTridiagonal;
use crate::robot::{Chain, Kinematics};

/// A temporal stencil on joint positions: residual_j = w_j sum_a c_a q_{s+a, j}.
#[derive(Debug, Clone)]
pub struct Stencil<const N: usize> {
    /// Coefficients, already divided by dt^order.
    pub coeffs: Vec<f64>,
    pub weight: [f64; N],
}

impl<const N: usize> Stencil<N> {
    pub fn order(&self) -> usize {
        self.coeffs.len() - 1
    }
}

/// Per-frame targets of B trajectories of T frames each.
#[derive(Debug, Clone)]
pub struct Targets {
    pub batch: usize,
    pub frames: usize,
    pub position: Vec<Point3<f64>>,
    pub axis: Vec<Vector3<f64>>,
    /// Per-frame tracking weights (tight in the image, loose in overscan).
    pub w_position: Vec<f64>,
    pub w_axis: Vec<f64>,
}

/// One trajectory's targets, as a toolpath holds them.
pub struct PathTargets<'a> {
    pub position: &'a [Point3<f64>],
    pub axis: &'a [Vector3<f64>],
    /// Per frame: tracked tightly (an image pixel) or loosely (a turnaround).
    pub tight: &'a dyn Fn(usize) -> bool,
}

impl Targets {
    /// Targets of one or more trajectories of equal length (a batch), with
    /// the tight or loose tracking weights of `weights` per frame.
    pub fn new(paths: &[PathTargets], weights: &Weights) -> Self {
        let frames = paths.first().map_or(0, |p| p.position.len());
        let mut t = Targets {
            batch: paths.len(),
            frames,
            position: Vec::with_capacity(paths.len() * frames),
            axis: Vec::with_capacity(paths.len() * frames),
            w_position: Vec::with_capacity(paths.len() * frames),
            w_axis: Vec::with_capacity(paths.len() * frames),
        };
        for path in paths {
            t.position.extend_from_slice(path.position);
            t.axis.extend_from_slice(path.axis);
            for f in 0..path.position.len() {
                let (wp, wa) = if (path.tight)(f) {
                    (weights.position, weights.axis)
                } else {
                    (weights.overscan_position, weights.overscan_axis)
                };
                t.w_position.push(wp);
                t.w_axis.push(wa);
            }
        }
        t
    }

    /// B windows of `horizon` frames of trajectory 0 starting at `starts`
    /// (a batch of shorter problems cut from one program).
    pub fn windows(&self, starts: &[usize], horizon: usize) -> Self {
        let cut = |v: &[f64]| starts.iter().flat_map(|&s| v[s..s + horizon].iter().copied()).collect();
        Targets {
            batch: starts.len(),
            frames: horizon,
            position: starts.iter().flat_map(|&s| self.position[s..s + horizon].iter().copied()).collect(),
            axis: starts.iter().flat_map(|&s| self.axis[s..s + horizon].iter().copied()).collect(),
            w_position: cut(&self.w_position),
            w_axis: cut(&self.w_axis),
        }
    }
}

/// The problem for a chain of N joints.
pub struct Problem<const N: usize> {
    pub kin: Kinematics<N>,
    pub targets: Targets,
    pub dt: f64,
    /// Joint-limit penalty thresholds (limits moved inward by the margin).
    pub limit_lo: [f64; N],
    pub limit_hi: [f64; N],
    pub w_limit: f64,
    pub rest: SVector<f64, N>,
    pub w_rest: f64,
    pub stencils: Vec<Stencil<N>>,
    /// Velocity-limit penalty: |q_t+1 - q_t| / dt beyond `velocity_max`.
    pub velocity_max: [f64; N],
    pub w_velocity_limit: f64,
    /// Frames held at their initial value (every trajectory).
    pub pinned: Vec<bool>,
    /// Frames per superblock: the largest stencil order (>= 1).
    pub k: usize,
    /// Collision clearance, where the job checks it.
    pub clearance: Option<Arc<Clearance>>,
}

/// Binomial finite-difference coefficients of order d (forward difference).
fn difference(order: usize) -> Vec<f64> {
    match order {
        1 => vec![-1.0, 1.0],
        2 => vec![1.0, -2.0, 1.0],
        3 => vec![-1.0, 3.0, -3.0, 1.0],
        _ => unreachable!("stencil orders are 1..=3"),
    }
}

impl<const N: usize> Problem<N> {
    pub fn new(
        chain: &Chain,
        targets: Targets,
        weights: &Weights,
        rest: SVector<f64, N>,
        dt: f64,
    ) -> Result<Self, crate::robot::RobotError> {
        let kin = Kinematics::<N>::new(chain)?;
        let mut limit_lo = [f64::NEG_INFINITY; N];
        let mut limit_hi = [f64::INFINITY; N];
        let mut velocity_max = [f64::INFINITY; N];
        for (j, joint) in chain.joints.iter().enumerate() {
            let l = joint.limits;
            if l.lower.is_finite() && l.upper.is_finite() {
                let margin = weights.limit_margin.min(0.25 * (l.upper - l.lower));
                limit_lo[j] = l.lower + margin;
                limit_hi[j] = l.upper - margin;
            }
            velocity_max[j] = l.velocity * weights.velocity_limit_fraction;
        }
        let mut stencils = Vec::new();
        for (order, w) in [(1, weights.velocity), (2, weights.acceleration), (3, weights.jerk)] {
            if w > 0.0 {
                let scale = dt.powi(order as i32);
                stencils.push(Stencil {
                    coeffs: difference(order).into_iter().map(|c| c / scale).collect(),
                    weight: std::array::from_fn(|j| w * weights.dof_scale(j)),
                });
            }
        }
        let k = weights.frames_per_block();
        let frames = targets.frames;
        Ok(Self {
            kin,
            targets,
            dt,
            limit_lo,
            limit_hi,
            w_limit: weights.limit,
            rest,
            w_rest: weights.rest,
            stencils,
            velocity_max,
            w_velocity_limit: weights.velocity_limit,
            pinned: vec![false; frames],
            k,
            clearance: None,
        })
    }

    /// The same objective on other targets (no frames pinned).
    pub fn with_targets(&self, targets: Targets) -> Self {
        let frames = targets.frames;
        Self {
            kin: self.kin.clone(),
            targets,
            dt: self.dt,
            limit_lo: self.limit_lo,
            limit_hi: self.limit_hi,
            w_limit: self.w_limit,
            rest: self.rest,
            w_rest: self.w_rest,
            stencils: self.stencils.clone(),
            velocity_max: self.velocity_max,
            w_velocity_limit: self.w_velocity_limit,
            pinned: vec![false; frames],
            k: self.k,
            clearance: self.clearance.clone(),
        }
    }

    pub fn batch(&self) -> usize {
        self.targets.batch
    }

    pub fn frames(&self) -> usize {
        self.targets.frames
    }

    /// Superblocks per trajectory.
    pub fn blocks(&self) -> usize {
        self.frames().div_ceil(self.k)
    }

    /// An empty band of the right shape.
    pub fn band(&self) -> BlockTridiagonal {
        BlockTridiagonal::zeros(self.batch(), self.blocks(), N, self.k)
    }

    fn q_at(q: &[f64], index: usize) -> SVector<f64, N> {
        SVector::from_column_slice(&q[index * N..(index + 1) * N])
    }

    /// Per-frame cost of frame `index` (trajectory-major) at configuration `qt`.
    pub fn frame_cost(&self, index: usize, qt: &SVector<f64, N>) -> f64 {
        let (p, z, clearance) = match self.clearance.as_deref().filter(|c| !c.surely_clear(index, qt.as_slice())) {
            Some(c) => {
                let (p, z, body) = self.kin.point_axis_body(qt);
                let (cost, slack) = c.cost(&body);
                c.note(index, self.batch() * self.frames(), qt.as_slice(), slack);
                (p, z, cost)
            }
            None => {
                let (p, z) = self.kin.tool_point_axis(qt);
                (p, z, 0.0)
            }
        };
        let (wp, wa) = (self.targets.w_position[index], self.targets.w_axis[index]);
        let mut cost = wp * wp * (p - self.targets.position[index]).norm_squared()
            + wa * wa * (z - self.targets.axis[index]).norm_squared();
        for j in 0..N {
            let excess = self.limit_excess(j, qt[j]);
            cost += self.w_limit * self.w_limit * excess * excess;
            let d = qt[j] - self.rest[j];
            cost += self.w_rest * self.w_rest * d * d;
        }
        0.5 * cost + clearance
    }

    fn limit_excess(&self, j: usize, v: f64) -> f64 {
        if v > self.limit_hi[j] {
            v - self.limit_hi[j]
        } else if v < self.limit_lo[j] {
            v - self.limit_lo[j]
        } else {
            0.0
        }
    }

    /// Velocity-limit residual (unweighted) and its sign at velocity v.
    fn velocity_excess(&self, j: usize, v: f64) -> Option<(f64, f64)> {
        let excess = v.abs() - self.velocity_max[j];
        (excess > 0.0 && self.w_velocity_limit > 0.0).then(|| (excess, v.signum()))
    }

    /// Temporal cost of the stencils starting at frame `s` of trajectory `b`.
    fn temporal_cost(&self, q: &[f64], b: usize, s: usize) -> f64 {
        let t = self.frames();
        let base = b * t;
        let mut cost = 0.0;
        for st in &self.stencils {
            let order = st.order();
            if s + order >= t {
                continue;
            }
            for j in 0..N {
                let r: f64 = st.coeffs.iter().enumerate().map(|(a, c)| c * q[(base + s + a) * N + j]).sum();
                cost += st.weight[j] * st.weight[j] * r * r;
            }
        }
        if s + 1 < t {
            for j in 0..N {
                let v = (q[(base + s + 1) * N + j] - q[(base + s) * N + j]) / self.dt;
                if let Some((excess, _)) = self.velocity_excess(j, v) {
                    cost += self.w_velocity_limit * self.w_velocity_limit * excess * excess;
                }
            }
        }
        0.5 * cost
    }

    /// Total cost of each trajectory at `q` (B*T*N, frame-major).
    pub fn cost(&self, q: &[f64], out: &mut [f64]) {
        let t = self.frames();
        const CHUNK: usize = 4096;
        out.par_iter_mut().enumerate().for_each(|(b, c)| {
            *c = (0..t.div_ceil(CHUNK))
                .into_par_iter()
                .map(|chunk| {
                    (chunk * CHUNK..((chunk + 1) * CHUNK).min(t))
                        .map(|s| {
                            let index = b * t + s;
                            self.frame_cost(index, &Self::q_at(q, index)) + self.temporal_cost(q, b, s)
                        })
                        .sum::<f64>()
                })
                .sum();
        });
    }

    /// Every residual, in a fixed order (frames, then stencils, then the
    /// velocity-limit terms): for diagnostics and finite-difference checks.
    pub fn residuals(&self, q: &[f64]) -> Vec<f64> {
        let t = self.frames();
        let mut out = Vec::new();
        for index in 0..self.batch() * t {
            let qt = Self::q_at(q, index);
            let (p, z) = self.kin.tool_point_axis(&qt);
            let (wp, wa) = (self.targets.w_position[index], self.targets.w_axis[index]);
            out.extend((p - self.targets.position[index]).iter().map(|e| wp * e));
            out.extend((z - self.targets.axis[index]).iter().map(|e| wa * e));
            for j in 0..N {
                out.push(self.w_limit * self.limit_excess(j, qt[j]));
                out.push(self.w_rest * (qt[j] - self.rest[j]));
            }
            if let Some(c) = &self.clearance {
                out.extend(c.residuals(&self.kin.body_state(&qt).1).into_iter().map(|(r, _)| r));
            }
        }
        for b in 0..self.batch() {
            let base = b * t;
            for st in &self.stencils {
                for s in 0..t.saturating_sub(st.order()) {
                    for j in 0..N {
                        let r: f64 = st.coeffs.iter().enumerate().map(|(a, c)| c * q[(base + s + a) * N + j]).sum();
                        out.push(st.weight[j] * r);
                    }
                }
            }
            for s in 0..t.saturating_sub(1) {
                for j in 0..N {
                    let v = (q[(base + s + 1) * N + j] - q[(base + s) * N + j]) / self.dt;
                    let excess = self.velocity_excess(j, v).map_or(0.0, |(e, _)| e);
                    out.push(self.w_velocity_limit * excess);
                }
            }
        }
        out
    }

    /// Assembles H = J^T J (band), g = J^T r and diag(H) at `q`; `g` and
    /// `h_diag` use the band's unknown layout (B * dim).
    pub fn assemble(&self, q: &[f64], band: &mut BlockTridiagonal, g: &mut [f64], h_diag: &mut [f64]) {
        let (dim, traj_len) = (band.dim(), band.blocks * band.block_len());
        for (b, (((d, l), gb), hb)) in band
            .diag
            .chunks_mut(traj_len)
            .zip(band.lower.chunks_mut(traj_len))
            .zip(g.chunks_mut(dim))
            .zip(h_diag.chunks_mut(dim))
            .enumerate()
        {
            self.assemble_blocks(q, b, 0..band.blocks, d, l, gb, hb);
        }
    }

    /// Assembles superblocks `range` of trajectory `b` into chunks that hold
    /// exactly those blocks (and their gradient), and copies diag(H) into
    /// `h_diag`: the unit of work when assembly is pipelined with a
    /// factorization.
    #[allow(clippy::too_many_arguments)]
    pub fn assemble_blocks(
        &self,
        q: &[f64],
        b: usize,
        range: std::ops::Range<usize>,
        diag: &mut [f64],
        lower: &mut [f64],
        g: &mut [f64],
        h_diag: &mut [f64],
    ) {
        let m = self.k * N;
        let len = m * m;
        let template = self.stencil_template(len);
        diag.par_chunks_mut(len)
            .zip(lower.par_chunks_mut(len))
            .zip(g.par_chunks_mut(m))
            .zip(h_diag.par_chunks_mut(m))
            .enumerate()
            .for_each(|(offset, (((d, l), gi), h))| {
                self.assemble_block(q, b, range.start + offset, &template, d, l, gi);
                for (j, hj) in h.iter_mut().enumerate() {
                    *hj = d[j * m + j];
                }
            });
    }

    /// Smoothing stencils are constant in q: their share of an interior
    /// superblock is the same everywhere, computed once per assembly.
    fn stencil_template(&self, len: usize) -> (Vec<f64>, Vec<f64>) {
        let mut template = (vec![0.0; len], vec![0.0; len]);
        let order = self.stencils.iter().map(Stencil::order).max().unwrap_or(0);
        self.stencil_hessian(order, order + 3 * self.k + order, &mut template.0, &mut template.1);
        template
    }

    /// Adds the smoothing stencils' (constant) Hessian entries of the
    /// superblock starting at frame `t0`, in a trajectory of `t` frames.
    fn stencil_hessian(&self, t0: usize, t: usize, d: &mut [f64], l: &mut [f64]) {
        let k = self.k;
        for s in t0.saturating_sub(k)..(t0 + k).min(t) {
            for st in &self.stencils {
                if s + st.order() >= t {
                    continue;
                }
                for j in 0..N {
                    let w2 = st.weight[j] * st.weight[j];
                    for (a, ca) in st.coeffs.iter().enumerate() {
                        for (bb, cb) in st.coeffs.iter().enumerate() {
                            add_entry(d, l, k, t0, s + a, s + bb, j, N, w2 * ca * cb);
                        }
                    }
                }
            }
        }
    }

    /// Gauss-Newton block and gradient of the per-frame terms of frame `index`.
    pub fn frame_system(&self, index: usize, qt: &SVector<f64, N>) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
        let clearance = self.clearance.as_deref().filter(|c| !c.surely_clear(index, qt.as_slice()));
        let (s, body) = match clearance {
            Some(_) => {
                let (s, body) = self.kin.body_state(qt);
                (s, Some(body))
            }
            None => (self.kin.tool_state(qt), None),
        };
        let (wp, wa) = (self.targets.w_position[index], self.targets.w_axis[index]);
        let ep = (s.position - self.targets.position[index]) * (wp * wp);
        let ea = (s.axis - self.targets.axis[index]) * (wa * wa);
        let mut h: SMatrix<f64, N, N> =
            s.jac_position.transpose() * s.jac_position * (wp * wp) + s.jac_axis.transpose() * s.jac_axis * (wa * wa);
        let mut grad: SVector<f64, N> = s.jac_position.transpose() * ep + s.jac_axis.transpose() * ea;
        let (wl2, wr2) = (self.w_limit * self.w_limit, self.w_rest * self.w_rest);
        for j in 0..N {
            let excess = self.limit_excess(j, qt[j]);
            if excess != 0.0 {
                h[(j, j)] += wl2;
                grad[j] += wl2 * excess;
            }
            h[(j, j)] += wr2;
            grad[j] += wr2 * (qt[j] - self.rest[j]);
        }
        if let (Some(c), Some(body)) = (clearance, body) {
            let slack = c.add_system(&body, &mut h, &mut grad);
            c.note(index, self.batch() * self.frames(), qt.as_slice(), slack);
        }
        (h, grad)
    }

    #[allow(clippy::too_many_arguments)]
    fn assemble_block(
        &self,
        q: &[f64],
        b: usize,
        i: usize,
        template: &(Vec<f64>, Vec<f64>),
        d: &mut [f64],
        l: &mut [f64],
        g: &mut [f64],
    ) {
        let (k, t) = (self.k, self.frames());
        let m = k * N;
        let t0 = i * k;
        let order = self.stencils.iter().map(Stencil::order).max().unwrap_or(0);
        if t0 >= order && t0 + 2 * k + order <= t {
            d.copy_from_slice(&template.0);
            l.copy_from_slice(&template.1);
        } else {
            d.fill(0.0);
            l.fill(0.0);
            self.stencil_hessian(t0, t, d, l);
        }
        g.fill(0.0);
        for a in 0..k {
            let frame = t0 + a;
            if frame >= t {
                continue;
            }
            let index = b * t + frame;
            let (h, grad) = self.frame_system(index, &Self::q_at(q, index));
            let o = a * N;
            for c in 0..N {
                for r in 0..N {
                    d[(o + c) * m + o + r] += h[(r, c)];
                }
                g[o + c] += grad[c];
            }
        }
        // Temporal terms touching this superblock: gradients for its frames,
        // velocity-limit Hessian entries into D_i and L_i.
        let first = t0.saturating_sub(self.k);
        let last = (t0 + k).min(t);
        let base = b * t;
        for s in first..last {
            for st in &self.stencils {
                if s + st.order() >= t {
                    continue;
                }
                for j in 0..N {
                    let w2 = st.weight[j] * st.weight[j];
                    let r: f64 = st.coeffs.iter().enumerate().map(|(a, c)| c * q[(base + s + a) * N + j]).sum();
                    for (a, ca) in st.coeffs.iter().enumerate() {
                        if (t0..t0 + k).contains(&(s + a)) {
                            g[(s + a - t0) * N + j] += w2 * ca * r;
                        }
                    }
                }
            }
            if s + 1 < t {
                for j in 0..N {
                    let v = (q[(base + s + 1) * N + j] - q[(base + s) * N + j]) / self.dt;
                    if let Some((excess, sign)) = self.velocity_excess(j, v) {
                        let w2 = self.w_velocity_limit * self.w_velocity_limit;
                        let c = [-sign / self.dt, sign / self.dt];
                        for (a, ca) in c.iter().enumerate() {
                            if (t0..t0 + k).contains(&(s + a)) {
                                g[(s + a - t0) * N + j] += w2 * ca * excess;
                            }
                            for (bb, cb) in c.iter().enumerate() {
                                add_entry(d, l, k, t0, s + a, s + bb, j, N, w2 * ca * cb);
                            }
                        }
                    }
                }
            }
        }
        // Padding frames past the end, and pinned frames, are identity rows with zero gradient.
        for a in 0..k {
            let frame = t0 + a;
            if frame >= t || self.pinned[frame] {
                let o = a * N;
                for j in 0..N {
                    for c in 0..m {
                        d[c * m + o + j] = 0.0;
                        d[(o + j) * m + c] = 0.0;
                        l[(o + j) * m + c] = 0.0;
                    }
                    d[(o + j) * m + o + j] = 1.0;
                    g[o + j] = 0.0;
                }
            }
            // Rows of the next superblock's pinned frames in L_i.
            let next = t0 + k + a;
            if next >= t || self.pinned[next] {
                let o = a * N;
                for j in 0..N {
                    for c in 0..m {
                        l[c * m + o + j] = 0.0;
                    }
                }
            }
        }
    }
}

/// Adds h to H(frame fa, frame fb) at joint j when that entry belongs to
/// superblock `t0` (both frames in it: D) or couples it to the next (L).
#[allow(clippy::too_many_arguments)]
#[inline]
fn add_entry(d: &mut [f64], l: &mut [f64], k: usize, t0: usize, fa: usize, fb: usize, j: usize, n: usize, h: f64) {
    let m = k * n;
    if fb < t0 || fb >= t0 + k {
        return;
    }
    let lb = fb - t0;
    if fa >= t0 && fa < t0 + k {
        d[(lb * n + j) * m + (fa - t0) * n + j] += h;
    } else if fa >= t0 + k && fa < t0 + 2 * k {
        l[(lb * n + j) * m + (fa - t0 - k) * n + j] += h;
    }
}
