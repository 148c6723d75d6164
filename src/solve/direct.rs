//! direct: block Thomas / block Cholesky, sequential over superblocks,
//! parallel over trajectories. Factors in place: the band's diagonal blocks
//! become C_i (lower triangles), its coupling blocks W_i = L_i C_i^-T.

use rayon::prelude::*;

use super::{LinearSolver, SolveError, Solved, twisted};
use crate::band::{BlockTridiagonal, kernels};

/// Column extents of the W blocks, sized once and reused across LM iterations.
#[derive(Default)]
pub struct Direct {
    extents: Vec<usize>,
}

/// Names a failing pivot: which trajectory and where its blocks start.
#[derive(Clone, Copy)]
pub(crate) struct Origin {
    pub trajectory: usize,
    pub first_block: usize,
    pub dofs: usize,
}

impl Origin {
    pub(crate) fn error(&self, m: usize, block: usize, pivot: kernels::NonPositivePivot) -> SolveError {
        let frames_per_block = m / self.dofs;
        SolveError::NotPositiveDefinite {
            trajectory: self.trajectory,
            frame: (self.first_block + block) * frames_per_block + pivot.row / self.dofs,
            joint: pivot.row % self.dofs,
            pivot: pivot.value,
        }
    }
}

/// Factors superblocks `start..end` of a chain cut out of the whole (the
/// slices cover blocks `0..end`), damping each diagonal block by
/// (1 + lambda) and running the forward substitution of `x` (when given) in
/// the same sweep. Blocks `..start` must be factored already, all but their
/// last coupling block, which a sweep leaves as L (and the next one turns
/// into W): so a chain can be factored in pieces.
#[allow(clippy::too_many_arguments)]
pub(crate) fn factor(
    m: usize,
    start: usize,
    end: usize,
    lambda: f64,
    diag: &mut [f64],
    lower: &mut [f64],
    extents: &mut [usize],
    x: Option<&mut [f64]>,
    origin: Origin,
) -> Result<(), SolveError> {
    match m {
        7 => factor_m::<7>(7, start, end, lambda, diag, lower, extents, x, origin),
        14 => factor_m::<14>(14, start, end, lambda, diag, lower, extents, x, origin),
        21 => factor_m::<21>(21, start, end, lambda, diag, lower, extents, x, origin),
        _ => factor_m::<0>(m, start, end, lambda, diag, lower, extents, x, origin),
    }
}

/// [`factor`] specialized for block size `M` (constant loop bounds; 0: any).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn factor_m<const M: usize>(
    m: usize,
    start: usize,
    end: usize,
    lambda: f64,
    diag: &mut [f64],
    lower: &mut [f64],
    extents: &mut [usize],
    mut x: Option<&mut [f64]>,
    origin: Origin,
) -> Result<(), SolveError> {
    let m = if M == 0 { m } else { M };
    let len = m * m;
    if start > 0 {
        // The previous sweep left its last coupling block as L: make it W.
        let (c, l) = (&diag[(start - 1) * len..start * len], &mut lower[(start - 1) * len..start * len]);
        if M == 0 {
            kernels::solve_right_lower_t(m, c, l, &mut extents[(start - 1) * m..start * m]);
        } else {
            kernels::solve_right_lower_t_fixed::<M>(c, l);
        }
    }
    for i in start..end {
        let d = &mut diag[i * len..(i + 1) * len];
        kernels::damp_diagonal(m, d, lambda);
        if i > 0 {
            let w = &lower[(i - 1) * len..i * len];
            if M == 0 {
                kernels::sub_outer(m, w, &extents[(i - 1) * m..i * m], d);
            } else {
                kernels::sub_outer_fixed::<M>(w, d);
            }
        }
        let factored = if M == 0 { kernels::cholesky(m, d) } else { kernels::cholesky_fixed::<M>(d) };
        factored.map_err(|p| origin.error(m, i, p))?;
        if let Some(x) = x.as_deref_mut() {
            if i > 0 {
                let (done, rest) = x.split_at_mut(i * m);
                kernels::gemv_sub(m, &lower[(i - 1) * len..i * len], &done[(i - 1) * m..], &mut rest[..m]);
            }
            kernels::solve_lower(m, d, &mut x[i * m..(i + 1) * m]);
        }
        if i + 1 < end {
            let l = &mut lower[i * len..(i + 1) * len];
            if M == 0 {
                kernels::solve_right_lower_t(m, d, l, &mut extents[i * m..(i + 1) * m]);
            } else {
                kernels::solve_right_lower_t_fixed::<M>(d, l);
            }
        }
    }
    Ok(())
}

/// Forward substitution with factors from [`factor`].
pub(crate) fn forward(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    let len = m * m;
    for i in 0..blocks {
        if i > 0 {
            let (done, rest) = x.split_at_mut(i * m);
            kernels::gemv_sub(m, &w[(i - 1) * len..i * len], &done[(i - 1) * m..], &mut rest[..m]);
        }
        kernels::solve_lower(m, &c[i * len..(i + 1) * len], &mut x[i * m..(i + 1) * m]);
    }
}

/// Backward substitution with factors from [`factor`].
pub(crate) fn backward(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    match m {
        7 => backward_m::<7>(7, blocks, c, w, x),
        14 => backward_m::<14>(14, blocks, c, w, x),
        21 => backward_m::<21>(21, blocks, c, w, x),
        _ => backward_m::<0>(m, blocks, c, w, x),
    }
}

/// [`backward`] specialized for block size `M` (constant loop bounds; 0: any).
#[inline(always)]
fn backward_m<const M: usize>(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    let m = if M == 0 { m } else { M };
    let len = m * m;
    for i in (0..blocks).rev() {
        if i + 1 < blocks {
            let (head, tail) = x.split_at_mut((i + 1) * m);
            kernels::gemv_t_sub(m, &w[i * len..(i + 1) * len], &tail[..m], &mut head[i * m..]);
        }
        kernels::solve_lower_t(m, &c[i * len..(i + 1) * len], &mut x[i * m..(i + 1) * m]);
    }
}

/// [`forward`] for m right-hand sides at once: `x` holds one m x m
/// (column-major) block per superblock; each factor block is read once.
pub(crate) fn forward_multi(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    let len = m * m;
    for i in 0..blocks {
        let (done, rest) = x.split_at_mut(i * len);
        let xi = &mut rest[..len];
        for col in 0..m {
            let xc = &mut xi[col * m..(col + 1) * m];
            if i > 0 {
                kernels::gemv_sub(m, &w[(i - 1) * len..i * len], &done[(i - 1) * len + col * m..], xc);
            }
            kernels::solve_lower(m, &c[i * len..(i + 1) * len], xc);
        }
    }
}

/// [`backward`] for m right-hand sides at once (layout as [`forward_multi`]).
/// W_i and C_i are transposed once per block so that every update is a
/// contiguous column operation instead of a dot product.
pub(crate) fn backward_multi(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    let len = m * m;
    let (mut wt, mut ct) = (vec![0.0; len], vec![0.0; len]);
    for i in (0..blocks).rev() {
        transpose(m, &c[i * len..(i + 1) * len], &mut ct);
        let (head, tail) = x.split_at_mut((i + 1) * len);
        let xi = &mut head[i * len..];
        if i + 1 < blocks {
            transpose(m, &w[i * len..(i + 1) * len], &mut wt);
            // X_i -= W_i^T X_{i+1}, column by column as axpys over W_i^T's columns.
            for col in 0..m {
                let (xc, next) = (&mut xi[col * m..(col + 1) * m], &tail[col * m..(col + 1) * m]);
                for (p, &f) in next.iter().enumerate() {
                    if f != 0.0 {
                        for (v, &t) in xc.iter_mut().zip(&wt[p * m..(p + 1) * m]) {
                            *v -= f * t;
                        }
                    }
                }
            }
        }
        // X_i = C_i^-T X_i: back substitution with columns of C^T (rows of C).
        for col in 0..m {
            let xc = &mut xi[col * m..(col + 1) * m];
            for j in (0..m).rev() {
                let v = xc[j] / ct[j * m + j];
                xc[j] = v;
                if v != 0.0 {
                    for (xr, &t) in xc[..j].iter_mut().zip(&ct[j * m..j * m + j]) {
                        *xr -= v * t;
                    }
                }
            }
        }
    }
}

/// out = a^T for m x m column-major blocks.
fn transpose(m: usize, a: &[f64], out: &mut [f64]) {
    for col in 0..m {
        for row in 0..m {
            out[row * m + col] = a[col * m + row];
        }
    }
}

/// Assembles superblocks `range` into slices holding exactly those blocks:
/// (range, diag, lower, gradient, diag(H)).
pub type AssembleBlocks<'a> =
    dyn Fn(std::ops::Range<usize>, &mut [f64], &mut [f64], &mut [f64], &mut [f64]) + Sync + 'a;

impl Direct {
    /// Assembles and solves one trajectory, (A + lambda diag A) x = -g,
    /// filling `g` and `h_diag`: from both ends at once, each block factored
    /// while still in cache (see `twisted`); a chain shorter than that needs
    /// is assembled whole, then factored.
    pub fn assemble_and_solve(
        &mut self,
        a: &mut BlockTridiagonal,
        lambda: f64,
        assemble: &AssembleBlocks,
        g: &mut [f64],
        h_diag: &mut [f64],
        x: &mut [f64],
    ) -> Result<(), SolveError> {
        if a.blocks >= twisted::MIN_BLOCKS {
            return twisted::assemble_and_solve(a, lambda, assemble, &mut self.extents, g, h_diag, x);
        }
        assemble(0..a.blocks, &mut a.diag, &mut a.lower, g, h_diag);
        let rhs: Vec<f64> = g.iter().map(|v| -v).collect();
        self.solve(a, &[lambda], &rhs, x)
    }
}

impl LinearSolver for Direct {
    fn name(&self) -> &'static str {
        "direct"
    }

    fn as_pipelined(&mut self) -> Option<&mut Direct> {
        Some(self)
    }

    fn solve(&mut self, a: &mut BlockTridiagonal, lambda: &[f64], rhs: &[f64], x: &mut [f64]) -> Solved {
        let (m, blocks, dofs, dim, traj_len) = (a.m, a.blocks, a.dofs, a.dim(), a.blocks * a.block_len());
        self.extents.resize(a.batch * dim, 0);
        x.copy_from_slice(rhs);
        a.diag
            .par_chunks_mut(traj_len)
            .zip(a.lower.par_chunks_mut(traj_len))
            .zip(self.extents.par_chunks_mut(dim))
            .zip(x.par_chunks_mut(dim))
            .enumerate()
            .try_for_each(|(b, (((d, l), e), xb))| {
                let origin = Origin { trajectory: b, first_block: 0, dofs };
                factor(m, 0, blocks, lambda[b], d, l, e, Some(&mut *xb), origin)?;
                backward(m, blocks, d, l, xb);
                Ok(())
            })
    }
}
