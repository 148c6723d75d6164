//! direct on one trajectory from both ends at once (a twisted block
//! factorization): one worker assembles and factors superblocks 0..h
//! forward, another assembles h.. and factors h+1.. backward from the end,
//! each chunk while it is still in cache; block h takes both Schur
//! complements, and the halves substitute back outward from it. The same
//! work as the one-way sweep, on two cores.
//!
//! Backward, the coupling of block i to its predecessor i + 1 is
//! A(i, i+1) = L_i^T: its W'_i = L_i^T C_{i+1}^-T replaces L_i in `lower`.

use super::SolveError;
use super::direct::{AssembleBlocks, Origin, backward, factor};
use crate::band::{BlockTridiagonal, kernels};

/// Superblocks per pipeline stage: small enough to stay in cache between
/// being assembled and being factored.
pub(crate) const PIPELINE_CHUNK: usize = 1024;

/// The fewest superblocks the two-ended sweep takes (one on each side of h).
pub(crate) const MIN_BLOCKS: usize = 3;

// The helpers below take the block size as a const `M` (0: any, then `m`),
// so that the kernels of the common sizes get constant loop bounds.

/// Solves W C^T = L for W in place of `l` (see [`kernels::solve_right_lower_t`]).
#[inline(always)]
fn to_w<const M: usize>(m: usize, c: &[f64], l: &mut [f64], extents: &mut [usize]) {
    if M == 0 { kernels::solve_right_lower_t(m, c, l, extents) } else { kernels::solve_right_lower_t_fixed::<M>(c, l) }
}

/// S -= W W^T (see [`kernels::sub_outer`]).
#[inline(always)]
fn sub_w<const M: usize>(m: usize, w: &[f64], extents: &[usize], s: &mut [f64]) {
    if M == 0 { kernels::sub_outer(m, w, extents, s) } else { kernels::sub_outer_fixed::<M>(w, s) }
}

/// Cholesky of a diagonal block (see [`kernels::cholesky_fixed`]).
#[inline(always)]
fn cholesky<const M: usize>(m: usize, d: &mut [f64]) -> Result<(), kernels::NonPositivePivot> {
    if M == 0 { kernels::cholesky(m, d) } else { kernels::cholesky_fixed::<M>(d) }
}

/// A square m x m column-major block transposed in place.
fn transpose_in_place(m: usize, a: &mut [f64]) {
    for c in 0..m {
        for r in c + 1..m {
            a.swap(c * m + r, r * m + c);
        }
    }
}

/// The part of the band from block `base` on, as the backward worker sees it.
struct Upper<'a> {
    base: usize,
    diag: &'a mut [f64],
    lower: &'a mut [f64],
    extents: &'a mut [usize],
    x: &'a mut [f64],
}

impl Upper<'_> {
    /// Factors blocks `range` backward (from its end), each against its
    /// predecessor (the next block up, already factored unless it is `top`),
    /// with the forward substitution of x in the same sweep.
    #[inline(always)]
    fn factor<const M: usize>(
        &mut self,
        m: usize,
        range: std::ops::Range<usize>,
        top: usize,
        lambda: f64,
        origin: Origin,
    ) -> Result<(), SolveError> {
        let m = if M == 0 { m } else { M };
        let len = m * m;
        for i in range.rev() {
            let at = i - self.base;
            let (diag_here, diag_up) = self.diag.split_at_mut((at + 1) * len);
            let d = &mut diag_here[at * len..];
            kernels::damp_diagonal(m, d, lambda);
            let (x_here, x_up) = self.x.split_at_mut((at + 1) * m);
            if i + 1 < top {
                let (l, e) = (&mut self.lower[at * len..(at + 1) * len], &mut self.extents[at * m..(at + 1) * m]);
                transpose_in_place(m, l);
                to_w::<M>(m, &diag_up[..len], l, e);
                sub_w::<M>(m, l, e, d);
            }
            cholesky::<M>(m, d).map_err(|p| origin.error(m, i, p))?;
            let xi = &mut x_here[at * m..];
            if i + 1 < top {
                kernels::gemv_sub(m, &self.lower[at * len..(at + 1) * len], &x_up[..m], xi);
            }
            kernels::solve_lower(m, d, xi);
        }
        Ok(())
    }

    /// Back substitution of blocks base+1..top, outward from block `base`,
    /// whose x is final.
    #[inline(always)]
    fn substitute<const M: usize>(&mut self, m: usize, top: usize) {
        let m = if M == 0 { m } else { M };
        let len = m * m;
        for at in 1..top - self.base {
            let (done, rest) = self.x.split_at_mut(at * m);
            let xi = &mut rest[..m];
            kernels::gemv_t_sub(m, &self.lower[(at - 1) * len..at * len], &done[(at - 1) * m..], xi);
            kernels::solve_lower_t(m, &self.diag[at * len..(at + 1) * len], xi);
        }
    }
}

/// Assembles and factors one trajectory from both ends (see the module
/// doc), fills `g` and `h_diag` and solves (A + lambda diag A) x = -g.
/// Needs at least [`MIN_BLOCKS`] superblocks.
#[allow(clippy::too_many_arguments)]
pub(crate) fn assemble_and_solve(
    a: &mut BlockTridiagonal,
    lambda: f64,
    assemble: &AssembleBlocks,
    extents: &mut Vec<usize>,
    g: &mut [f64],
    h_diag: &mut [f64],
    x: &mut [f64],
) -> Result<(), SolveError> {
    match a.m {
        7 => sweep::<7>(a, lambda, assemble, extents, g, h_diag, x),
        14 => sweep::<14>(a, lambda, assemble, extents, g, h_diag, x),
        21 => sweep::<21>(a, lambda, assemble, extents, g, h_diag, x),
        _ => sweep::<0>(a, lambda, assemble, extents, g, h_diag, x),
    }
}

/// [`assemble_and_solve`] for block size `M` (constant loop bounds; 0: any).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sweep<const M: usize>(
    a: &mut BlockTridiagonal,
    lambda: f64,
    assemble: &AssembleBlocks,
    extents: &mut Vec<usize>,
    g: &mut [f64],
    h_diag: &mut [f64],
    x: &mut [f64],
) -> Result<(), SolveError> {
    let (blocks, dofs, len) = (a.blocks, a.dofs, a.block_len());
    let m = if M == 0 { a.m } else { M };
    assert!(blocks >= MIN_BLOCKS, "the two-ended sweep needs {MIN_BLOCKS} superblocks, got {blocks}");
    extents.resize(a.dim(), 0);
    let origin = Origin { trajectory: 0, first_block: 0, dofs };
    let h = blocks / 2;
    let (diag_lo, diag_hi) = a.diag.split_at_mut(h * len);
    let (lower_lo, lower_hi) = a.lower.split_at_mut(h * len);
    let (g_lo, g_hi) = g.split_at_mut(h * m);
    let (hd_lo, hd_hi) = h_diag.split_at_mut(h * m);
    let (x_lo, x_hi) = x.split_at_mut(h * m);
    let (ext_lo, ext_hi) = extents.split_at_mut(h * m);
    let mut upper = Upper { base: h, diag: diag_hi, lower: lower_hi, extents: ext_hi, x: x_hi };
    let (forward, backward_half) = rayon::join(
        || -> Result<(), SolveError> {
            let mut start = 0;
            while start < h {
                let end = (start + PIPELINE_CHUNK).min(h);
                let (s, e) = (start * len..end * len, start * m..end * m);
                assemble(
                    start..end,
                    &mut diag_lo[s.clone()],
                    &mut lower_lo[s],
                    &mut g_lo[e.clone()],
                    &mut hd_lo[e.clone()],
                );
                x_lo[e.clone()].iter_mut().zip(&g_lo[e]).for_each(|(xi, gi)| *xi = -gi);
                factor(m, start, end, lambda, diag_lo, lower_lo, ext_lo, Some(&mut *x_lo), origin)?;
                start = end;
            }
            // The sweep leaves its last coupling as L_{h-1}: make it W_{h-1}.
            let c = &diag_lo[(h - 1) * len..];
            to_w::<M>(m, c, &mut lower_lo[(h - 1) * len..], &mut ext_lo[(h - 1) * m..]);
            Ok(())
        },
        || -> Result<(), SolveError> {
            let u = &mut upper;
            let mut end = blocks;
            while end > h {
                let start = end.saturating_sub(PIPELINE_CHUNK).max(h);
                let (s, e) = ((start - h) * len..(end - h) * len, (start - h) * m..(end - h) * m);
                assemble(
                    start..end,
                    &mut u.diag[s.clone()],
                    &mut u.lower[s],
                    &mut g_hi[e.clone()],
                    &mut hd_hi[e.clone()],
                );
                u.x[e.clone()].iter_mut().zip(&g_hi[e]).for_each(|(xi, gi)| *xi = -gi);
                u.factor::<M>(m, start.max(h + 1)..end, blocks, lambda, origin)?;
                end = start;
            }
            Ok(())
        },
    );
    forward?;
    backward_half?;
    // Block h: damped, less both halves' Schur complements, factored and solved.
    let (w_lo, e_lo) = (&lower_lo[(h - 1) * len..], &ext_lo[(h - 1) * m..h * m]);
    {
        let u = &mut upper;
        let (d, up) = u.diag.split_at_mut(len);
        kernels::damp_diagonal(m, d, lambda);
        sub_w::<M>(m, w_lo, e_lo, d);
        let (l, e) = (&mut u.lower[..len], &mut u.extents[..m]);
        transpose_in_place(m, l);
        to_w::<M>(m, &up[..len], l, e);
        sub_w::<M>(m, l, e, d);
        cholesky::<M>(m, d).map_err(|p| origin.error(m, h, p))?;
        let (xh, x_up) = u.x.split_at_mut(m);
        kernels::gemv_sub(m, w_lo, &x_lo[(h - 1) * m..], xh);
        kernels::gemv_sub(m, &u.lower[..len], &x_up[..m], xh);
        kernels::solve_lower(m, d, xh);
        kernels::solve_lower_t(m, d, xh);
    }
    // Outward from block h: the lower half (its top block couples to h), the upper half.
    let xh = &upper.x[..m];
    kernels::gemv_t_sub(m, w_lo, xh, &mut x_lo[(h - 1) * m..h * m]);
    rayon::join(|| backward(m, h, diag_lo, lower_lo, x_lo), || upper.substitute::<M>(m, blocks));
    Ok(())
}
