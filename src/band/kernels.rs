//! Small dense kernels on m x m column-major blocks (element (r, c) at
//! c * m + r). Columns are contiguous so the inner loops vectorize; leading
//! structural zeros (triangular coupling blocks) are skipped.

/// A non-positive pivot met in a Cholesky factorization: its row in the block.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NonPositivePivot {
    pub row: usize,
    pub value: f64,
}

/// In-place lower Cholesky: a = C C^T, C in the lower triangle (the strict
/// upper triangle is left as it was).
#[inline(always)]
pub fn cholesky(m: usize, a: &mut [f64]) -> Result<(), NonPositivePivot> {
    for j in 0..m {
        let pivot = a[j * m + j];
        if !(pivot > 0.0 && pivot.is_finite()) {
            return Err(NonPositivePivot { row: j, value: pivot });
        }
        let d = pivot.sqrt();
        a[j * m + j] = d;
        let inv = 1.0 / d;
        for v in &mut a[j * m + j + 1..(j + 1) * m] {
            *v *= inv;
        }
        for c in j + 1..m {
            let f = a[j * m + c];
            if f != 0.0 {
                let (left, right) = a.split_at_mut(c * m);
                let col_j = &left[j * m..(j + 1) * m];
                for (x, &y) in right[c..m].iter_mut().zip(&col_j[c..m]) {
                    *x -= f * y;
                }
            }
        }
    }
    Ok(())
}

/// Number of leading rows of each column that may be nonzero, as a
/// nondecreasing prefix bound (exact for the triangular couplings we build).
#[inline(always)]
fn column_extents(m: usize, a: &[f64], extents: &mut [usize]) {
    let mut running = 0;
    for c in 0..m {
        let col = &a[c * m..(c + 1) * m];
        let last = col.iter().rposition(|&v| v != 0.0).map_or(0, |r| r + 1);
        running = running.max(last);
        extents[c] = running;
    }
}

/// Solves W C^T = L for W in place of `l` (C lower triangular, from
/// [`cholesky`]); returns W's column extents in `extents`.
#[inline(always)]
pub fn solve_right_lower_t(m: usize, c: &[f64], l: &mut [f64], extents: &mut [usize]) {
    column_extents(m, l, extents);
    for j in 0..m {
        let e = extents[j];
        let (done, rest) = l.split_at_mut(j * m);
        let col = &mut rest[..e];
        for p in 0..j {
            let f = c[p * m + j];
            if f != 0.0 {
                for (x, &w) in col.iter_mut().zip(&done[p * m..p * m + e.min(extents[p])]) {
                    *x -= f * w;
                }
            }
        }
        let inv = 1.0 / c[j * m + j];
        for x in col.iter_mut() {
            *x *= inv;
        }
    }
}

/// S -= W W^T on the lower triangle (and mirrors it to the upper one).
#[inline(always)]
pub fn sub_outer(m: usize, w: &[f64], extents: &[usize], s: &mut [f64]) {
    for p in 0..m {
        let e = extents[p];
        let wp = &w[p * m..p * m + e];
        for c in 0..e {
            let f = wp[c];
            if f != 0.0 {
                for (x, &y) in s[c * m + c..c * m + e].iter_mut().zip(&wp[c..e]) {
                    *x -= f * y;
                }
            }
        }
    }
    mirror_lower(m, s);
}

/// The LM damping of a diagonal block: its diagonal scaled by (1 + lambda).
/// Every backend damps through this (the kernels through `damping_factor`
/// in common.cuh), except pcg's matrix-vector product, which adds
/// lambda d x to the undamped product instead (see `damped_matvec`).
#[inline(always)]
pub fn damp_diagonal(m: usize, a: &mut [f64], lambda: f64) {
    for j in 0..m {
        a[j * m + j] *= 1.0 + lambda;
    }
}

/// Copies the lower triangle onto the upper one.
#[inline(always)]
pub fn mirror_lower(m: usize, s: &mut [f64]) {
    for c in 0..m {
        for r in c + 1..m {
            s[r * m + c] = s[c * m + r];
        }
    }
}

/// x <- C^{-1} x (forward substitution, C lower triangular).
#[inline(always)]
pub fn solve_lower(m: usize, c: &[f64], x: &mut [f64]) {
    for j in 0..m {
        let v = x[j] / c[j * m + j];
        x[j] = v;
        if v != 0.0 {
            for (xi, &ci) in x[j + 1..m].iter_mut().zip(&c[j * m + j + 1..(j + 1) * m]) {
                *xi -= v * ci;
            }
        }
    }
}

/// x <- C^{-T} x (backward substitution).
#[inline(always)]
pub fn solve_lower_t(m: usize, c: &[f64], x: &mut [f64]) {
    for j in (0..m).rev() {
        let col = &c[j * m + j + 1..(j + 1) * m];
        let dot: f64 = col.iter().zip(&x[j + 1..m]).map(|(a, b)| a * b).sum();
        x[j] = (x[j] - dot) / c[j * m + j];
    }
}

/// y += A x.
#[inline(always)]
pub fn gemv_add(m: usize, a: &[f64], x: &[f64], y: &mut [f64]) {
    for (c, &xc) in x.iter().enumerate().take(m) {
        if xc != 0.0 {
            for (yi, &ai) in y[..m].iter_mut().zip(&a[c * m..(c + 1) * m]) {
                *yi += ai * xc;
            }
        }
    }
}

/// y -= A x.
#[inline(always)]
pub fn gemv_sub(m: usize, a: &[f64], x: &[f64], y: &mut [f64]) {
    for (c, &xc) in x.iter().enumerate().take(m) {
        if xc != 0.0 {
            for (yi, &ai) in y[..m].iter_mut().zip(&a[c * m..(c + 1) * m]) {
                *yi -= ai * xc;
            }
        }
    }
}

/// y += A^T x.
#[inline(always)]
pub fn gemv_t_add(m: usize, a: &[f64], x: &[f64], y: &mut [f64]) {
    for (c, yc) in y.iter_mut().enumerate().take(m) {
        *yc += a[c * m..(c + 1) * m].iter().zip(&x[..m]).map(|(p, q)| p * q).sum::<f64>();
    }
}

/// y -= A^T x.
#[inline(always)]
pub fn gemv_t_sub(m: usize, a: &[f64], x: &[f64], y: &mut [f64]) {
    for (c, yc) in y.iter_mut().enumerate().take(m) {
        *yc -= a[c * m..(c + 1) * m].iter().zip(&x[..m]).map(|(p, q)| p * q).sum::<f64>();
    }
}

/// Solves W C^T = L for W in place of `l`, with full-length column
/// operations of a compile-time size `M` (vectorizes; ignores zeros), each
/// column of W accumulated in registers.
#[inline(always)]
pub fn solve_right_lower_t_fixed<const M: usize>(c: &[f64], l: &mut [f64]) {
    for j in 0..M {
        let (done, rest) = l.split_at_mut(j * M);
        let mut col: [f64; M] = rest[..M].try_into().expect("block column of length M");
        for p in 0..j {
            let f = c[p * M + j];
            let wp: &[f64; M] = (&done[p * M..(p + 1) * M]).try_into().expect("block column of length M");
            for r in 0..M {
                col[r] -= f * wp[r];
            }
        }
        let inv = 1.0 / c[j * M + j];
        for (out, v) in rest[..M].iter_mut().zip(col) {
            *out = v * inv;
        }
    }
}

/// S -= W W^T (whole block) with full-length column operations of size `M`:
/// each column of S accumulated in registers over the columns of W (the
/// same subtractions, in the same order, per entry, as one rank-1 update
/// after another).
#[inline(always)]
pub fn sub_outer_fixed<const M: usize>(w: &[f64], s: &mut [f64]) {
    for c in 0..M {
        let mut acc: [f64; M] = s[c * M..(c + 1) * M].try_into().expect("block column of length M");
        for p in 0..M {
            let f = w[p * M + c];
            let wp: &[f64; M] = (&w[p * M..(p + 1) * M]).try_into().expect("block column of length M");
            for r in 0..M {
                acc[r] -= f * wp[r];
            }
        }
        s[c * M..(c + 1) * M].copy_from_slice(&acc);
    }
}

/// [`cholesky`] of a compile-time size: left-looking, each column
/// accumulated in registers over full-length columns of the factor so far
/// (the same subtractions per entry, in the same order; the rows above the
/// diagonal of the accumulator are not stored).
#[inline(always)]
pub fn cholesky_fixed<const M: usize>(a: &mut [f64]) -> Result<(), NonPositivePivot> {
    for j in 0..M {
        let (done, rest) = a.split_at_mut(j * M);
        let mut col: [f64; M] = rest[..M].try_into().expect("block column of length M");
        for p in 0..j {
            let f = done[p * M + j];
            let cp: &[f64; M] = (&done[p * M..(p + 1) * M]).try_into().expect("block column of length M");
            for r in 0..M {
                col[r] -= f * cp[r];
            }
        }
        let pivot = col[j];
        if !(pivot > 0.0 && pivot.is_finite()) {
            return Err(NonPositivePivot { row: j, value: pivot });
        }
        let d = pivot.sqrt();
        let inv = 1.0 / d;
        rest[j] = d;
        for r in j + 1..M {
            rest[r] = col[r] * inv;
        }
    }
    Ok(())
}
