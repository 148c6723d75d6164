//! direct: block Thomas / block Cholesky, sequential over superblocks,
//! parallel over trajectories.

use rayon::prelude::*;

use super::{LinearSolver, SolveError, damped_copy};
use crate::band::{BlockTridiagonal, kernels};

/// Factorization workspace, sized once and reused across LM iterations.
#[derive(Default)]
pub struct Direct {
    factor: Factor,
}

/// Block Cholesky factors C_i (lower triangles of `c`) and W_i = L_i C_i^-T.
#[derive(Default)]
pub(crate) struct Factor {
    pub c: Vec<f64>,
    pub w: Vec<f64>,
    pub extents: Vec<usize>,
}

impl Factor {
    pub fn resize(&mut self, a: &BlockTridiagonal) {
        let len = a.diag.len();
        if self.c.len() != len {
            self.c = vec![0.0; len];
            self.w = vec![0.0; len];
            self.extents = vec![0; a.batch * a.blocks * a.m];
        }
    }
}

/// Factors superblocks `first..=last` of trajectory `b` on their own (as if
/// cut out of the chain). `c`, `w` and `extents` hold exactly those blocks.
/// Common block sizes get code specialized for them (constant loop bounds).
pub(crate) fn factor_range(
    a: &BlockTridiagonal,
    b: usize,
    lambda: f64,
    first: usize,
    last: usize,
    c: &mut [f64],
    w: &mut [f64],
    extents: &mut [usize],
) -> Result<(), SolveError> {
    match a.m {
        7 => factor_range_m::<7>(a, b, lambda, first, last, c, w, extents),
        14 => factor_range_m::<14>(a, b, lambda, first, last, c, w, extents),
        21 => factor_range_m::<21>(a, b, lambda, first, last, c, w, extents),
        _ => factor_range_m::<0>(a, b, lambda, first, last, c, w, extents),
    }
}

/// [`factor_range`] with block size `M` known at compile time (0: use `a.m`).
#[allow(clippy::too_many_arguments)]
fn factor_range_m<const M: usize>(
    a: &BlockTridiagonal,
    b: usize,
    lambda: f64,
    first: usize,
    last: usize,
    c: &mut [f64],
    w: &mut [f64],
    extents: &mut [usize],
) -> Result<(), SolveError> {
    let m = if M == 0 { a.m } else { M };
    let len = m * m;
    for i in first..=last {
        let k = i - first;
        damped_copy(
            &a.diag[a.block_range(b, i)],
            m,
            lambda,
            true,
            &mut c[k * len..(k + 1) * len],
        );
        if k > 0 {
            let (wc, cc) = (&w[(k - 1) * len..k * len], &mut c[k * len..(k + 1) * len]);
            kernels::sub_outer(m, wc, &extents[(k - 1) * m..k * m], cc);
        }
        kernels::cholesky(m, &mut c[k * len..(k + 1) * len])
            .map_err(|p| SolveError::pivot(a, b, i, p.row, p.value))?;
        if i < last {
            let wk = &mut w[k * len..(k + 1) * len];
            wk.copy_from_slice(&a.lower[a.block_range(b, i)]);
            kernels::solve_right_lower_t(
                m,
                &c[k * len..(k + 1) * len],
                wk,
                &mut extents[k * m..(k + 1) * m],
            );
        }
    }
    Ok(())
}

/// Solves with the factors of [`factor_range`] (`blocks` of them); `x`
/// holds the right-hand side of those blocks on entry.
pub(crate) fn substitute(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    match m {
        7 => substitute_m::<7>(blocks, c, w, x),
        14 => substitute_m::<14>(blocks, c, w, x),
        21 => substitute_m::<21>(blocks, c, w, x),
        _ => substitute_general(m, blocks, c, w, x),
    }
}

fn substitute_m<const M: usize>(blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    substitute_general(M, blocks, c, w, x)
}

#[inline(always)]
fn substitute_general(m: usize, blocks: usize, c: &[f64], w: &[f64], x: &mut [f64]) {
    let (first, last) = (0, blocks - 1);
    let len = m * m;
    for i in first..=last {
        if i > first {
            let (done, rest) = x.split_at_mut(i * m);
            kernels::gemv_sub(
                m,
                &w[(i - 1) * len..i * len],
                &done[(i - 1) * m..],
                &mut rest[..m],
            );
        }
        kernels::solve_lower(m, &c[i * len..(i + 1) * len], &mut x[i * m..(i + 1) * m]);
    }
    for i in (first..=last).rev() {
        if i < last {
            let (head, tail) = x.split_at_mut((i + 1) * m);
            kernels::gemv_t_sub(
                m,
                &w[i * len..(i + 1) * len],
                &tail[..m],
                &mut head[i * m..],
            );
        }
        kernels::solve_lower_t(m, &c[i * len..(i + 1) * len], &mut x[i * m..(i + 1) * m]);
    }
}

impl LinearSolver for Direct {
    fn name(&self) -> &'static str {
        "direct"
    }

    fn solve(
        &mut self,
        a: &BlockTridiagonal,
        lambda: &[f64],
        rhs: &[f64],
        x: &mut [f64],
    ) -> Result<(), SolveError> {
        self.factor.resize(a);
        let (dim, traj_len) = (a.dim(), a.blocks * a.block_len());
        x.copy_from_slice(rhs);
        let f = &mut self.factor;
        f.c.par_chunks_mut(traj_len)
            .zip(f.w.par_chunks_mut(traj_len))
            .zip(f.extents.par_chunks_mut(dim))
            .zip(x.par_chunks_mut(dim))
            .enumerate()
            .try_for_each(|(b, (((c, w), e), xb))| {
                factor_range(a, b, lambda[b], 0, a.blocks - 1, c, w, e)?;
                substitute(a.m, a.blocks, c, w, xb);
                Ok(())
            })
    }
}
