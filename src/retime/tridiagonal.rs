//! The path splines' tridiagonal systems, solved in parallel runs. They are
//! diagonally dominant, so a value depends on the right-hand side of a frame
//! `d` frames away only by a factor that decays geometrically with `d`: each
//! run solves its frames with `margin` more on either side (taken as zero
//! beyond them) and keeps its own, exact to far below rounding.

use rayon::prelude::*;

/// Frames per parallel run.
const RUN: usize = 1 << 15;

/// Solves rows 1..n-1 of `lower(i) x[i-1] + diagonal(i) x[i] + upper(i) x[i+1]
/// = rhs(i, j)` for every column j < `dofs`, with x[0] = x[n-1] = 0 (a
/// natural spline's ends); `row(i)` is [lower, diagonal, upper]. Returns x,
/// frame-major (n x dofs). `margin`: frames beyond which a value's influence
/// is negligible (its decay per frame to the power `margin` below 1e-25).
pub(crate) fn solve_in_runs(
    n: usize,
    dofs: usize,
    margin: usize,
    row: impl Fn(usize) -> [f64; 3] + Sync,
    rhs: impl Fn(usize, usize) -> f64 + Sync,
) -> Vec<f64> {
    let mut x = vec![0.0; n * dofs];
    if n < 3 {
        return x;
    }
    x.par_chunks_mut(RUN * dofs).enumerate().for_each(|(r, out)| {
        let first = r * RUN;
        let (a, b) = (first.max(1), (first + RUN).min(n - 1));
        if a >= b {
            return;
        }
        let (lo, hi) = (a.saturating_sub(margin).max(1), (b + margin).min(n - 1));
        let solved = thomas(lo, hi, dofs, &row, &rhs);
        out[(a - first) * dofs..(b - first) * dofs].copy_from_slice(&solved[(a - lo) * dofs..(b - lo) * dofs]);
    });
    x
}

/// Rows lo..hi by the Thomas algorithm, x[lo - 1] and x[hi] taken as zero.
fn thomas(
    lo: usize,
    hi: usize,
    dofs: usize,
    row: &impl Fn(usize) -> [f64; 3],
    rhs: &impl Fn(usize, usize) -> f64,
) -> Vec<f64> {
    let len = hi - lo;
    let mut c = vec![0.0; len];
    let mut m = vec![0.0; len * dofs];
    for k in 0..len {
        let i = lo + k;
        let [lower, diagonal, upper] = row(i);
        let lower = if k == 0 { 0.0 } else { lower };
        let denominator = diagonal - lower * if k == 0 { 0.0 } else { c[k - 1] };
        c[k] = upper / denominator;
        for j in 0..dofs {
            let previous = if k == 0 { 0.0 } else { m[(k - 1) * dofs + j] };
            m[k * dofs + j] = (rhs(i, j) - lower * previous) / denominator;
        }
    }
    for k in (0..len.saturating_sub(1)).rev() {
        for j in 0..dofs {
            m[k * dofs + j] -= c[k] * m[(k + 1) * dofs + j];
        }
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Over several runs, with uneven rows as a non-uniform spline has, the
    /// solution satisfies every row to rounding and matches one sweep over all.
    #[test]
    fn runs_solve_the_whole_system_as_one_sweep_does() {
        let mut next = crate::testing::uniform(3);
        let n = 3 * RUN + 17;
        let h: Vec<f64> = (0..n).map(|_| 1e-3 + 3.0 * next()).collect();
        let b: Vec<f64> = (0..2 * n).map(|_| next() - 0.5).collect();
        let row = |i: usize| [h[i - 1], 2.0 * (h[i - 1] + h[i]), h[i]];
        let rhs = |i: usize, j: usize| b[i * 2 + j];
        let x = solve_in_runs(n, 2, 96, row, rhs);
        let whole = thomas(1, n - 1, 2, &row, &rhs);
        for i in 1..n - 1 {
            let [l, d, u] = row(i);
            for j in 0..2 {
                let lhs = l * x[(i - 1) * 2 + j] + d * x[i * 2 + j] + u * x[(i + 1) * 2 + j];
                assert!((lhs - rhs(i, j)).abs() < 1e-12, "row {i} column {j}: {lhs} against {}", rhs(i, j));
                let one = whole[(i - 1) * 2 + j];
                assert!(
                    (x[i * 2 + j] - one).abs() <= 1e-14 * one.abs().max(1e-3),
                    "row {i}: {} against {one}",
                    x[i * 2 + j]
                );
            }
        }
        assert_eq!([x[0], x[1], x[(n - 1) * 2], x[(n - 1) * 2 + 1]], [0.0; 4]);
    }
}
