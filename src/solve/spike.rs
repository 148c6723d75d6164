//! spike: exact parallel-in-time solve. The superblock chain is cut into P
//! interiors separated by P - 1 single-superblock separators; interiors are
//! factorized in parallel (in place), the Schur complement on the
//! separators (block tridiagonal and SPD) is solved by block Thomas, and
//! the interiors are recovered by re-solving with the separator values
//! moved to the right-hand side.

use rayon::prelude::*;

use super::direct::{Origin, backward, backward_multi, factor, forward, forward_multi};
use super::{Direct, LinearSolver, SolveError, Solved, check_setting};
use crate::band::{BlockTridiagonal, kernels};

pub struct Spike {
    /// Partition count override, at least 1 (a solve with 0 is an error);
    /// `None` uses [`Spike::partitions_for`]. A chain is cut into at most
    /// half its superblocks (rounded up), so one count serves chains of
    /// every length.
    pub partitions: Option<usize>,
    extents: Vec<usize>,
    reduced: BlockTridiagonal,
    reduced_solver: Direct,
}

/// Where interior p of a chain of `blocks` superblocks starts and ends (inclusive).
fn interior(blocks: usize, parts: usize, p: usize) -> (usize, usize) {
    let free = blocks - (parts - 1);
    let start = p * free / parts + p;
    let end = (p + 1) * free / parts + p - 1;
    (start, end)
}

/// What one interior contributes to the separator system.
struct Corners {
    /// V[last] = (A_p^-1)_{last,last} L_end^T (coupling to the right separator).
    v_last: Vec<f64>,
    /// U = A_p^-1 E^L, E^L = L_{start-1} in the first block row: first and last blocks.
    u_first: Vec<f64>,
    u_last: Vec<f64>,
    /// First and last blocks of y_p = A_p^-1 b_p.
    y_first: Vec<f64>,
    y_last: Vec<f64>,
}

/// One interior's blocks, and the coupling to its left separator.
struct Task<'a> {
    b: usize,
    p: usize,
    diag: &'a mut [f64],
    lower: &'a mut [f64],
    extents: &'a mut [usize],
    left: Option<&'a [f64]>,
}

impl Spike {
    pub fn new(partitions: Option<usize>) -> Self {
        Self {
            partitions,
            extents: Vec::new(),
            reduced: BlockTridiagonal::zeros(0, 0, 1, 1),
            reduced_solver: Direct::default(),
        }
    }

    /// Default partition count: interiors of about 1024 superblocks, so that
    /// an interior's factors and spike columns stay in cache while they are
    /// swept (measured: 2.5x faster than 16 long interiors at 576x456), and
    /// at least 4 per worker thread so that the load balances; never
    /// shorter than 8 superblocks, so the reduced system stays small.
    pub fn partitions_for(blocks: usize, threads: usize) -> usize {
        (blocks / 1024).max(4 * threads).min(blocks / 8).max(1)
    }

    fn parts(&self, blocks: usize) -> Result<usize, SolveError> {
        if let Some(parts) = self.partitions {
            check_setting(parts >= 1, "spike.partitions", parts, "at least 1")?;
        }
        let wanted = self.partitions.unwrap_or_else(|| Self::partitions_for(blocks, rayon::current_num_threads()));
        Ok(wanted.min(blocks.div_ceil(2).max(1)))
    }
}

/// Splits one trajectory's blocks into interiors (mutable) and separators' coupling blocks.
#[allow(clippy::too_many_arguments)]
fn split_interiors<'a>(
    b: usize,
    blocks: usize,
    parts: usize,
    m: usize,
    mut diag: &'a mut [f64],
    mut lower: &'a mut [f64],
    mut extents: &'a mut [usize],
    tasks: &mut Vec<Task<'a>>,
) {
    let len = m * m;
    let mut taken = 0;
    let mut left: Option<&'a [f64]> = None;
    for p in 0..parts {
        let (start, end) = interior(blocks, parts, p);
        let count = end - start + 1;
        // The separator before this interior (if any) is skipped, its L kept for reading.
        let skip = start - taken;
        let (_, rest_d) = std::mem::take(&mut diag).split_at_mut(skip * len);
        let (sep_l, rest_l) = std::mem::take(&mut lower).split_at_mut(skip * len);
        let (_, rest_e) = std::mem::take(&mut extents).split_at_mut(skip * m);
        if skip > 0 {
            left = Some(&*sep_l);
        }
        let (d, next_d) = rest_d.split_at_mut(count * len);
        let (l, next_l) = rest_l.split_at_mut(count * len);
        let (e, next_e) = rest_e.split_at_mut(count * m);
        (diag, lower, extents) = (next_d, next_l, next_e);
        tasks.push(Task { b, p, diag: d, lower: l, extents: e, left: if p > 0 { left } else { None } });
        taken = end + 1;
    }
}

impl LinearSolver for Spike {
    fn name(&self) -> &'static str {
        "spike"
    }

    fn solve(&mut self, a: &mut BlockTridiagonal, lambda: &[f64], rhs: &[f64], x: &mut [f64]) -> Solved {
        let parts = self.parts(a.blocks)?;
        if parts == 1 {
            return self.reduced_solver.solve(a, lambda, rhs, x);
        }
        let (m, len, dim, dofs, blocks) = (a.m, a.block_len(), a.dim(), a.dofs, a.blocks);
        let traj_len = blocks * len;
        self.extents.resize(a.batch * dim, 0);
        x.copy_from_slice(rhs);
        // The separators' diagonal blocks, damped, before the interiors are overwritten.
        let seps = parts - 1;
        if self.reduced.batch != a.batch || self.reduced.blocks != seps || self.reduced.m != m {
            self.reduced = BlockTridiagonal::zeros(a.batch, seps, dofs, m / dofs);
        }
        for (b, &damping) in lambda.iter().enumerate().take(a.batch) {
            for j in 0..seps {
                let s = interior(blocks, parts, j).1 + 1;
                let range = self.reduced.block_range(b, j);
                let sjj = &mut self.reduced.diag[range];
                sjj.copy_from_slice(&a.diag[a.block_range(b, s)]);
                kernels::damp_diagonal(m, sjj, damping);
            }
        }

        // 1. Factor every interior of every trajectory, and its corners.
        let mut tasks = Vec::with_capacity(a.batch * parts);
        for ((b, d), (l, e)) in
            a.diag.chunks_mut(traj_len).enumerate().zip(a.lower.chunks_mut(traj_len).zip(self.extents.chunks_mut(dim)))
        {
            split_interiors(b, blocks, parts, m, d, l, e, &mut tasks);
        }
        let rhs_all = &*x;
        let corners: Vec<Corners> = tasks
            .into_par_iter()
            .map(|Task { b, p, diag, lower, extents, left }| {
                let (start, end) = interior(blocks, parts, p);
                let count = end - start + 1;
                let origin = Origin { trajectory: b, first_block: start, dofs };
                let mut y = rhs_all[b * dim + start * m..b * dim + (end + 1) * m].to_vec();
                factor(m, 0, count, lambda[b], diag, lower, extents, Some(&mut y), origin)?;
                backward(m, count, diag, lower, &mut y);
                let mut v_last = vec![0.0; len];
                if p + 1 < parts {
                    // C_end^-T C_end^-1 L_end^T, column by column (L_end is left unfactored).
                    let (l_end, c_end) = (&lower[(count - 1) * len..], &diag[(count - 1) * len..]);
                    for col in 0..m {
                        let v = &mut v_last[col * m..(col + 1) * m];
                        for (r, vr) in v.iter_mut().enumerate() {
                            *vr = l_end[r * m + col];
                        }
                        kernels::solve_lower(m, c_end, v);
                        kernels::solve_lower_t(m, c_end, v);
                    }
                }
                let (mut u_first, mut u_last) = (vec![0.0; len], vec![0.0; len]);
                if let Some(l_left) = left {
                    // All m spike columns in one forward and one backward sweep.
                    let mut spikes = vec![0.0; count * len];
                    spikes[..len].copy_from_slice(l_left);
                    forward_multi(m, count, diag, lower, &mut spikes);
                    backward_multi(m, count, diag, lower, &mut spikes);
                    u_first.copy_from_slice(&spikes[..len]);
                    u_last.copy_from_slice(&spikes[(count - 1) * len..]);
                }
                Ok(Corners { v_last, u_first, u_last, y_first: y[..m].to_vec(), y_last: y[(count - 1) * m..].to_vec() })
            })
            .collect::<Result<_, SolveError>>()?;

        // 2. The Schur complement on the separators, one reduced system per trajectory.
        let mut reduced_rhs = vec![0.0; a.batch * seps * m];
        for b in 0..a.batch {
            for j in 0..seps {
                let (_, end_j) = interior(blocks, parts, j);
                let s = end_j + 1;
                let (left, right) = (&corners[b * parts + j], &corners[b * parts + j + 1]);
                let (l_end, l_sep) = (&a.lower[a.block_range(b, end_j)], &a.lower[a.block_range(b, s)]);
                let range = self.reduced.block_range(b, j);
                let sjj = &mut self.reduced.diag[range.clone()];
                sub_product(m, l_end, &left.v_last, false, sjj);
                sub_product(m, l_sep, &right.u_first, true, sjj);
                let r = &mut reduced_rhs[(b * seps + j) * m..(b * seps + j + 1) * m];
                r.copy_from_slice(&x[b * dim + s * m..b * dim + (s + 1) * m]);
                kernels::gemv_sub(m, l_end, &left.y_last, r);
                kernels::gemv_t_sub(m, l_sep, &right.y_first, r);
                let sl = &mut self.reduced.lower[range];
                sl.fill(0.0);
                if j + 1 < seps {
                    let (_, end_next) = interior(blocks, parts, j + 1);
                    sub_product(m, &a.lower[a.block_range(b, end_next)], &right.u_last, false, sl);
                }
            }
        }
        // The separators' damping is already in S: solve it undamped.
        let mut seps_x = vec![0.0; reduced_rhs.len()];
        self.reduced_solver.solve(&mut self.reduced, &vec![0.0; a.batch], &reduced_rhs, &mut seps_x)?;

        // 3. Recover the interiors in parallel: move the separator values to
        //    the right-hand side and re-solve with the interior factors.
        let (diag, lower) = (&a.diag, &a.lower);
        let mut pieces = Vec::with_capacity(a.batch * parts);
        for (b, xb) in x.chunks_mut(dim).enumerate() {
            let mut rest = xb;
            let mut taken = 0;
            for p in 0..parts {
                let (start, end) = interior(blocks, parts, p);
                let (sep, tail) = std::mem::take(&mut rest).split_at_mut((start - taken) * m);
                if p > 0 {
                    sep.copy_from_slice(&seps_x[(b * seps + p - 1) * m..(b * seps + p) * m]);
                }
                let (piece, next) = tail.split_at_mut((end - start + 1) * m);
                pieces.push((b, p, piece));
                rest = next;
                taken = end + 1;
            }
        }
        pieces.into_par_iter().for_each(|(b, p, xs)| {
            let (start, end) = interior(blocks, parts, p);
            let at = |i: usize| b * traj_len + i * len..b * traj_len + (i + 1) * len;
            if p > 0 {
                let left = &seps_x[(b * seps + p - 1) * m..(b * seps + p) * m];
                kernels::gemv_sub(m, &lower[at(start - 1)], left, &mut xs[..m]);
            }
            if p + 1 < parts {
                let right = &seps_x[(b * seps + p) * m..(b * seps + p + 1) * m];
                let count = end - start + 1;
                kernels::gemv_t_sub(m, &lower[at(end)], right, &mut xs[(count - 1) * m..]);
            }
            let range = at(start).start..at(end).end;
            forward(m, end - start + 1, &diag[range.clone()], &lower[range.clone()], xs);
            backward(m, end - start + 1, &diag[range.clone()], &lower[range], xs);
        });
        Ok(())
    }
}

/// out -= op(l) v column by column, op(l) = l or l^T.
fn sub_product(m: usize, l: &[f64], v: &[f64], transpose: bool, out: &mut [f64]) {
    for col in 0..m {
        let (vc, oc) = (&v[col * m..(col + 1) * m], &mut out[col * m..(col + 1) * m]);
        if transpose {
            kernels::gemv_t_sub(m, l, vc, oc);
        } else {
            kernels::gemv_sub(m, l, vc, oc);
        }
    }
}
