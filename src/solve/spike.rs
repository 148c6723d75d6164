//! spike: exact parallel-in-time solve. The superblock chain is cut into P
//! interiors separated by P - 1 single-superblock separators; interiors are
//! factorized in parallel, the Schur complement on the separators (block
//! tridiagonal and SPD) is solved by block Thomas, and the interiors are
//! recovered by re-solving with the separator values on the right-hand side.

use rayon::prelude::*;

use super::direct::{Factor, factor_range, substitute};
use super::{Direct, LinearSolver, SolveError, damped_copy};
use crate::band::{BlockTridiagonal, kernels};

pub struct Spike {
    /// Partition count override; `None` uses [`Spike::partitions_for`].
    pub partitions: Option<usize>,
    factor: Factor,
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
    /// U = A_p^-1 E^L with E^L = L_{start-1} in the first block row: its first and last blocks.
    u_first: Vec<f64>,
    u_last: Vec<f64>,
    /// First and last blocks of y_p = A_p^-1 b_p.
    y_first: Vec<f64>,
    y_last: Vec<f64>,
}

/// One interior's share of the factor buffers.
struct Task<'a> {
    b: usize,
    p: usize,
    c: &'a mut [f64],
    w: &'a mut [f64],
    e: &'a mut [usize],
}

impl Spike {
    pub fn new(partitions: Option<usize>) -> Self {
        Self {
            partitions,
            factor: Factor::default(),
            reduced: BlockTridiagonal::zeros(0, 0, 1, 1),
            reduced_solver: Direct::default(),
        }
    }

    /// Default partition count: 4 interiors per worker thread so that the
    /// load balances, each at least 8 superblocks long so that the reduced
    /// system stays small next to the interiors.
    pub fn partitions_for(blocks: usize, threads: usize) -> usize {
        (4 * threads).min(blocks / 8).max(1)
    }

    fn parts(&self, blocks: usize) -> usize {
        let wanted = self
            .partitions
            .unwrap_or_else(|| Self::partitions_for(blocks, rayon::current_num_threads()));
        wanted.clamp(1, blocks.div_ceil(2).max(1))
    }
}

impl LinearSolver for Spike {
    fn name(&self) -> &'static str {
        "spike"
    }

    fn solve(
        &mut self,
        a: &BlockTridiagonal,
        lambda: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), SolveError> {
        let parts = self.parts(a.blocks);
        if parts == 1 {
            return self.reduced_solver.solve(a, lambda, rhs, x);
        }
        self.factor.resize(a);
        let (m, len, dim) = (a.m, a.block_len(), a.dim());
        x.copy_from_slice(rhs);

        // 1. Factor every interior of every trajectory, and its corners.
        let mut tasks = Vec::with_capacity(a.batch * parts);
        let (mut c_rest, mut w_rest, mut e_rest) = (
            &mut self.factor.c[..],
            &mut self.factor.w[..],
            &mut self.factor.extents[..],
        );
        for b in 0..a.batch {
            let mut taken = 0;
            for p in 0..parts {
                let (start, end) = interior(a.blocks, parts, p);
                let skip = start - taken;
                let blocks = end - start + 1;
                let (_, c) = std::mem::take(&mut c_rest).split_at_mut(skip * len);
                let (c, c_next) = c.split_at_mut(blocks * len);
                let (_, w) = std::mem::take(&mut w_rest).split_at_mut(skip * len);
                let (w, w_next) = w.split_at_mut(blocks * len);
                let (_, e) = std::mem::take(&mut e_rest).split_at_mut(skip * m);
                let (e, e_next) = e.split_at_mut(blocks * m);
                (c_rest, w_rest, e_rest) = (c_next, w_next, e_next);
                tasks.push(Task { b, p, c, w, e });
                taken = end + 1;
            }
            let tail = a.blocks - taken;
            c_rest = &mut std::mem::take(&mut c_rest)[tail * len..];
            w_rest = &mut std::mem::take(&mut w_rest)[tail * len..];
            e_rest = &mut std::mem::take(&mut e_rest)[tail * m..];
        }
        let rhs_all = &*x;
        let corners: Vec<Corners> = tasks
            .into_par_iter()
            .map(|Task { b, p, c, w, e }| {
                let (start, end) = interior(a.blocks, parts, p);
                let blocks = end - start + 1;
                factor_range(a, b, lambda[b], start, end, c, w, e)?;
                let mut y = rhs_all[b * dim + start * m..b * dim + (end + 1) * m].to_vec();
                substitute(m, blocks, c, w, &mut y);
                let mut v_last = vec![0.0; len];
                if p + 1 < parts {
                    // C_end^-T C_end^-1 L_end^T, column by column.
                    let (l_end, c_end) =
                        (&a.lower[a.block_range(b, end)], &c[(blocks - 1) * len..]);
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
                if p > 0 {
                    let l_left = &a.lower[a.block_range(b, start - 1)];
                    let mut column = vec![0.0; blocks * m];
                    for col in 0..m {
                        column.fill(0.0);
                        column[..m].copy_from_slice(&l_left[col * m..(col + 1) * m]);
                        substitute(m, blocks, c, w, &mut column);
                        u_first[col * m..(col + 1) * m].copy_from_slice(&column[..m]);
                        u_last[col * m..(col + 1) * m].copy_from_slice(&column[(blocks - 1) * m..]);
                    }
                }
                Ok(Corners {
                    v_last,
                    u_first,
                    u_last,
                    y_first: y[..m].to_vec(),
                    y_last: y[(blocks - 1) * m..].to_vec(),
                })
            })
            .collect::<Result<_, SolveError>>()?;

        // 2. The Schur complement on the separators, one reduced system per trajectory.
        let seps = parts - 1;
        if self.reduced.batch != a.batch || self.reduced.blocks != seps || self.reduced.m != m {
            self.reduced = BlockTridiagonal::zeros(a.batch, seps, a.dofs, m / a.dofs);
        }
        let mut reduced_rhs = vec![0.0; a.batch * seps * m];
        for b in 0..a.batch {
            for j in 0..seps {
                let (_, end_j) = interior(a.blocks, parts, j);
                let s = end_j + 1;
                let (left, right) = (&corners[b * parts + j], &corners[b * parts + j + 1]);
                let (l_end, l_sep) = (
                    &a.lower[a.block_range(b, end_j)],
                    &a.lower[a.block_range(b, s)],
                );
                let range = self.reduced.block_range(b, j);
                let sjj = &mut self.reduced.diag[range.clone()];
                damped_copy(&a.diag[a.block_range(b, s)], m, lambda[b], true, sjj);
                sub_product(m, l_end, &left.v_last, false, sjj);
                sub_product(m, l_sep, &right.u_first, true, sjj);
                let r = &mut reduced_rhs[(b * seps + j) * m..(b * seps + j + 1) * m];
                r.copy_from_slice(&x[b * dim + s * m..b * dim + (s + 1) * m]);
                kernels::gemv_sub(m, l_end, &left.y_last, r);
                kernels::gemv_t_sub(m, l_sep, &right.y_first, r);
                let sl = &mut self.reduced.lower[range];
                sl.fill(0.0);
                if j + 1 < seps {
                    let (_, end_next) = interior(a.blocks, parts, j + 1);
                    sub_product(
                        m,
                        &a.lower[a.block_range(b, end_next)],
                        &right.u_last,
                        false,
                        sl,
                    );
                }
            }
        }
        // The separators' damping is already in S: solve it undamped.
        let mut seps_x = vec![0.0; reduced_rhs.len()];
        self.reduced_solver.solve(
            &self.reduced,
            &vec![0.0; a.batch],
            &reduced_rhs,
            &mut seps_x,
        )?;

        // 3. Recover the interiors: move the separator values to the right-hand side.
        let traj_len = a.blocks * len;
        let (c_all, w_all) = (&self.factor.c, &self.factor.w);
        x.par_chunks_mut(dim).enumerate().for_each(|(b, xb)| {
            for j in 0..seps {
                let (_, end_j) = interior(a.blocks, parts, j);
                xb[(end_j + 1) * m..(end_j + 2) * m]
                    .copy_from_slice(&seps_x[(b * seps + j) * m..(b * seps + j + 1) * m]);
            }
            for p in 0..parts {
                let (start, end) = interior(a.blocks, parts, p);
                if p > 0 {
                    let (head, tail) = xb.split_at_mut(start * m);
                    kernels::gemv_sub(
                        m,
                        &a.lower[a.block_range(b, start - 1)],
                        &head[(start - 1) * m..],
                        &mut tail[..m],
                    );
                }
                if p + 1 < parts {
                    let (head, tail) = xb.split_at_mut((end + 1) * m);
                    kernels::gemv_t_sub(
                        m,
                        &a.lower[a.block_range(b, end)],
                        &tail[..m],
                        &mut head[end * m..],
                    );
                }
                let offset = b * traj_len;
                let (c, w) = (
                    &c_all[offset + start * len..offset + (end + 1) * len],
                    &w_all[offset + start * len..offset + (end + 1) * len],
                );
                substitute(m, end - start + 1, c, w, &mut xb[start * m..(end + 1) * m]);
            }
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
