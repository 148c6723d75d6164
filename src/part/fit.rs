//! A smooth surface fitted to a mesh's vertices: a tensor-product cubic B-spline height field
//! z = f(x, y) in the part's own frame (up axis +z), uniform knots extended past the rectangle, so
//! that position, normal and curvature are continuous (C2) where facets and interpolated vertex
//! normals are not.
//!
//! The fit minimises sum_v (f(x_v, y_v) - z_v)^2 + rho sum_k lambda_k |D_k c|^2: least squares plus
//! difference penalties on the control values c along every x and every y control row (P-spline
//! style; `PENALTY`), rho the vertices per span. The penalties decide the control values the data
//! leave free (holes, corners outside the outline, the end spans) and make the system positive
//! definite; where the data determine the spline they hardly move it. A thin-plate bending energy
//! does worse: its natural boundary condition (no curvature) flattens a curved part wherever the
//! data leave the spline free, and an 8x6-cell sphere cap fitted with one span per cell came out
//! 0.45 mm and 1.7 deg off at its edges, whatever its weight (a third-order energy: 27 um, 0.12 deg).
//! Sixth differences (null space: quintics along each row) continue the data's shape into the end
//! spans instead (0.5 um, 0.004 deg); third differences at 1e-3 of that weight take over in gaps
//! wider than ~10 spans, where sixth alone would be ill-conditioned, and fill them like a quadratic;
//! second differences at 1e-12 only break ties where the vertices cannot pin a quadratic (a plate
//! given by its four corners). Quadratics are reproduced to ~1e-10 m.

use nalgebra::{Point3, Vector3};

/// The most knot spans per axis.
const MAX_SPANS: usize = 200;
/// Work bound for the banded Cholesky (multiply-adds, ~0.3 s on one core).
const CHOLESKY_BUDGET: f64 = 1.5e9;
/// Refine the knot spacing while some vertex is farther than this from the fit (m).
const REFINE_ABOVE_M: f64 = 1e-6;
/// (difference order, weight per control value relative to one vertex's squared residual).
const PENALTY: [(usize, f64); 3] = [(6, 1e-3), (3, 1e-6), (2, 1e-12)];
/// How far apart two coupled control values can be along an axis.
const REACH: usize = 6;

/// z = f(x, y): uniform cubic B-splines on knots extended past the rectangle
/// (spans + 3 control values per axis).
#[derive(Debug, Clone)]
pub struct HeightField {
    origin: [f64; 2],
    inv_step: [f64; 2],
    spans: [usize; 2],
    /// Index strides of the control grid in x and y: (spans y + 3, 1) once fitted.
    stride: [usize; 2],
    control: Vec<f64>,
}

/// How well a fit follows the vertices it was fitted to.
#[derive(Debug, Clone, Copy)]
pub struct FitReport {
    pub max_mm: f64,
    pub rms_mm: f64,
    /// The vertex with the largest |deviation|, part frame.
    pub worst: Point3<f64>,
    /// Knot spans in x and y.
    pub spans: [usize; 2],
}

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("a height-field fit needs at least {needed} vertices inside its rectangle; {count} are")]
    TooFewVertices { count: usize, needed: usize },
    #[error("vertex {vertex} has a non-finite coordinate ({value})")]
    NonFinite { vertex: usize, value: f64 },
    #[error("the fit rectangle x {x:?} m, y {y:?} m is not a finite rectangle of positive size")]
    BadRectangle { x: [f64; 2], y: [f64; 2] },
    #[error("the knot spacing {spacing} m is not a positive finite length")]
    BadSpacing { spacing: f64 },
    #[error(
        "vertices {first} and {second} lie over the same point (x, y) = ({x_mm:.3}, {y_mm:.3}) mm at different heights \
         ({z_first_mm:.3} and {z_second_mm:.3} mm): the part is not a height field over its up axis (+z)"
    )]
    Overhang { first: usize, second: usize, x_mm: f64, y_mm: f64, z_first_mm: f64, z_second_mm: f64 },
    #[error(
        "triangle {triangle} (vertices {corners:?}) faces sideways or down (unit normal z = {normal_z:.4} with the mesh \
         oriented upward): the part is not a height field over its up axis (+z)"
    )]
    FacingDown { triangle: usize, corners: [u32; 3], normal_z: f64 },
    #[error("triangle {triangle} refers to vertex {index}, but there are {vertices} vertices")]
    BadIndex { triangle: usize, index: u32, vertices: usize },
    #[error("the vertices do not determine a surface (they may all lie on one line): pivot {pivot} of {unknowns}")]
    Singular { pivot: usize, unknowns: usize },
}

impl HeightField {
    /// Least-squares fit to `vertices` (part frame) over the rectangle [x_min, x_max] x [y_min, y_max];
    /// vertices outside it are ignored. `spacing` is the wanted knot spacing in metres (a few mean edge
    /// lengths). While some vertex is more than 1 um off the fit and halving the spacing cuts the
    /// largest deviation at least threefold, it is halved, down to about the vertex spacing (a coarse
    /// mesh of a smooth part gets about one span per cell; noisy vertices keep it coarse); the spans
    /// are also bounded (200 per axis, and a solve budget: about 92 x 92 spans on a square, 106 x 85 on 5:4).
    pub fn fit(
        vertices: &[Point3<f64>],
        x: [f64; 2],
        y: [f64; 2],
        spacing: f64,
    ) -> Result<(Self, FitReport), FitError> {
        let finite = |r: [f64; 2]| r[0].is_finite() && r[1].is_finite() && r[1] > r[0];
        if !finite(x) || !finite(y) {
            return Err(FitError::BadRectangle { x, y });
        }
        if !(spacing.is_finite() && spacing > 0.0) {
            return Err(FitError::BadSpacing { spacing });
        }
        for (vertex, p) in vertices.iter().enumerate() {
            if let Some(&value) = p.coords.iter().find(|c| !c.is_finite()) {
                return Err(FitError::NonFinite { vertex, value });
            }
        }
        let extent = [x[1] - x[0], y[1] - y[0]];
        let slack = 1e-9 * extent[0].max(extent[1]);
        let inside =
            |p: &Point3<f64>| p.x >= x[0] - slack && p.x <= x[1] + slack && p.y >= y[0] - slack && p.y <= y[1] + slack;
        let used: Vec<usize> = (0..vertices.len()).filter(|&i| inside(&vertices[i])).collect();
        if used.len() < 3 {
            return Err(FitError::TooFewVertices { count: used.len(), needed: 3 });
        }
        let distinct = check_overhangs(vertices, &used, extent[0].max(extent[1]))?;

        // The knot spacing: the caller's, halved while some vertex is off the fit, but no finer
        // than the vertex spacing (the data could not pin finer spans) or the span and work bounds.
        let spans_at = |h: f64| extent.map(|e| ((e / h).round() as usize).clamp(1, MAX_SPANS));
        let mut finest = data_spacing(vertices, &used, distinct, x, y).max(extent[0].max(extent[1]) / MAX_SPANS as f64);
        while cholesky_work(spans_at(finest)) > CHOLESKY_BUDGET {
            finest *= 1.05;
        }
        // Halving pays on a smooth part (the deviations drop ~16x). Where they drop less than 3x the
        // vertices are noisy or creased: no more halvings, and if they dropped less than 2x the
        // coarser, smoother fit is kept.
        let mut h = spacing.max(finest);
        let mut coarser: Option<(Self, FitReport)> = None;
        loop {
            let field = Self::solve(vertices, &used, x, y, spans_at(h))?;
            let report = field.report(vertices, &used);
            let gain = coarser.as_ref().map_or(f64::INFINITY, |(_, r)| r.max_mm / report.max_mm);
            if gain < 2.0 {
                return Ok(coarser.unwrap());
            }
            if report.max_mm <= 1e3 * REFINE_ABOVE_M || h <= finest || gain < 3.0 {
                return Ok((field, report));
            }
            coarser = Some((field, report));
            h = (0.5 * h).max(finest);
        }
    }

    /// Refuses a mesh that is not a height field over +z: after orienting the triangles so that
    /// their projected area is positive, any triangle whose normal's z component is <= 0.
    pub fn check_triangles(vertices: &[Point3<f64>], triangles: &[[u32; 3]]) -> Result<(), FitError> {
        let mut normals = Vec::with_capacity(triangles.len());
        for (triangle, corners) in triangles.iter().enumerate() {
            if let Some(&index) = corners.iter().find(|&&i| i as usize >= vertices.len()) {
                return Err(FitError::BadIndex { triangle, index, vertices: vertices.len() });
            }
            let [a, b, c] = corners.map(|i| vertices[i as usize]);
            normals.push((b - a).cross(&(c - a)));
        }
        let sign = if normals.iter().map(|n| n.z).sum::<f64>() < 0.0 { -1.0 } else { 1.0 };
        for (triangle, n) in normals.iter().enumerate() {
            let normal_z = sign * n.z / n.norm();
            if normal_z.is_nan() || normal_z <= 0.0 {
                return Err(FitError::FacingDown { triangle, corners: triangles[triangle], normal_z });
            }
        }
        Ok(())
    }

    /// z, dz/dx, dz/dy at (x, y); outside the rectangle, the end spans' polynomials continued.
    #[inline]
    pub fn eval(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let [z, zx, zy, ..] = self.sums::<false>(x, y);
        (z, zx, zy)
    }

    /// [z, zx, zy, zxx, zxy, zyy] at (x, y).
    pub fn eval2(&self, x: f64, y: f64) -> [f64; 6] {
        self.sums::<true>(x, y)
    }

    /// The 4 x 4 control values of the span at (x, y) against the basis products (allocation-free,
    /// no search: uniform knots); the second derivatives only when `SECOND`.
    #[inline(always)]
    fn sums<const SECOND: bool>(&self, x: f64, y: f64) -> [f64; 6] {
        let (base, tx, ty) = self.locate(x, y);
        let (bx, dx, ddx) = (basis(tx), basis_d1(tx), if SECOND { basis_d2(tx) } else { [0.0; 4] });
        let (by, dy, ddy) = (basis(ty), basis_d1(ty), if SECOND { basis_d2(ty) } else { [0.0; 4] });
        let mut f = [0.0; 6];
        for a in 0..4 {
            let start = base + a * self.stride[0];
            let c: &[f64; 4] = self.control[start..start + 4].try_into().unwrap();
            let (mut r, mut ry, mut ryy) = (0.0, 0.0, 0.0);
            for b in 0..4 {
                let v = c[b];
                r += v * by[b];
                ry += v * dy[b];
                if SECOND {
                    ryy += v * ddy[b];
                }
            }
            f[0] += bx[a] * r;
            f[1] += dx[a] * r;
            f[2] += bx[a] * ry;
            if SECOND {
                f[3] += ddx[a] * r;
                f[4] += dx[a] * ry;
                f[5] += bx[a] * ryy;
            }
        }
        let [ix, iy] = self.inv_step;
        [f[0], f[1] * ix, f[2] * iy, f[3] * ix * ix, f[4] * ix * iy, f[5] * iy * iy]
    }

    /// Surface point and unit upward normal (-zx, -zy, 1)/|.| in the part frame.
    #[inline]
    pub fn point_normal(&self, x: f64, y: f64) -> (Point3<f64>, Vector3<f64>) {
        let (z, zx, zy) = self.eval(x, y);
        let n = Vector3::new(-zx, -zy, 1.0);
        (Point3::new(x, y, z), n / n.norm())
    }

    /// Control index of the span's first control value and the local coordinates (0..1 inside).
    #[inline(always)]
    fn locate(&self, x: f64, y: f64) -> (usize, f64, f64) {
        let span = |u: f64, n: usize| {
            // NaN and points left of the rectangle use span 0, right of it the last span (`as`
            // truncates, which is floor here, without the libm call floor() is on baseline x86-64).
            let i = if u >= 0.0 { (u as usize).min(n - 1) } else { 0 };
            (i, u - i as f64)
        };
        let (i, tx) = span((x - self.origin[0]) * self.inv_step[0], self.spans[0]);
        let (j, ty) = span((y - self.origin[1]) * self.inv_step[1], self.spans[1]);
        (i * self.stride[0] + j * self.stride[1], tx, ty)
    }

    fn report(&self, vertices: &[Point3<f64>], used: &[usize]) -> FitReport {
        let (mut worst, mut max, mut sum) = (used[0], 0.0f64, 0.0);
        for &i in used {
            let p = vertices[i];
            let d = (self.eval(p.x, p.y).0 - p.z).abs();
            sum += d * d;
            if d > max {
                (max, worst) = (d, i);
            }
        }
        FitReport {
            max_mm: 1e3 * max,
            rms_mm: 1e3 * (sum / used.len() as f64).sqrt(),
            worst: vertices[worst],
            spans: self.spans,
        }
    }

    /// Assembles and solves the normal equations for `spans` knot spans.
    fn solve(
        vertices: &[Point3<f64>],
        used: &[usize],
        x: [f64; 2],
        y: [f64; 2],
        spans: [usize; 2],
    ) -> Result<Self, FitError> {
        let count = spans.map(|s| s + 3);
        let step = [(x[1] - x[0]) / spans[0] as f64, (y[1] - y[0]) / spans[1] as f64];
        // Unknowns in rows along the axis with more control values: the band (REACH rows) is narrowest.
        let stride = if count[1] <= count[0] { [count[1], 1] } else { [1, count[0]] };
        let inner = count[0].min(count[1]);
        let mut band = Band::new(count[0] * count[1], REACH * inner + REACH);
        let mut rhs = vec![0.0; band.n];
        let mut field =
            Self { origin: [x[0], y[0]], inv_step: step.map(|h| 1.0 / h), spans, stride, control: Vec::new() };

        for &v in used {
            let p = vertices[v];
            let (base, tx, ty) = field.locate(p.x, p.y);
            let (bx, by) = (basis(tx), basis(ty));
            let mut index = [0usize; 16];
            let mut weight = [0.0; 16];
            for a in 0..4 {
                for b in 0..4 {
                    index[4 * a + b] = base + a * stride[0] + b * stride[1];
                    weight[4 * a + b] = bx[a] * by[b];
                }
            }
            for r in 0..16 {
                rhs[index[r]] += weight[r] * p.z;
                for q in 0..16 {
                    if index[q] <= index[r] {
                        *band.at(index[r], index[q]) += weight[r] * weight[q];
                    }
                }
            }
        }

        // Difference penalties along the x and y control rows (see `PENALTY`).
        let rho = used.len() as f64 / (spans[0] * spans[1]) as f64;
        for (order, lambda) in PENALTY {
            let px = differences(count[0], order);
            let py = differences(count[1], order);
            for i in 0..count[0] {
                for j in 0..count[1] {
                    let p = i * stride[0] + j * stride[1];
                    for k in i.saturating_sub(order)..=i {
                        *band.at(p, k * stride[0] + j * stride[1]) += lambda * rho * px[i * count[0] + k];
                    }
                    for l in j.saturating_sub(order)..=j {
                        *band.at(p, i * stride[0] + l * stride[1]) += lambda * rho * py[j * count[1] + l];
                    }
                }
            }
        }

        band.cholesky()?;
        band.solve(&mut rhs);
        // Stored with y contiguous, for `sums`.
        field.control = if stride[1] == 1 {
            rhs
        } else {
            (0..band.n).map(|u| rhs[(u / count[1]) * stride[0] + (u % count[1]) * stride[1]]).collect()
        };
        field.stride = [count[1], 1];
        Ok(field)
    }
}

/// D^T D (dense m x m, row-major) for D the `order`-th difference operator on m values.
fn differences(m: usize, order: usize) -> Vec<f64> {
    let mut stencil = vec![1.0];
    for _ in 0..order {
        let mut next = vec![0.0; stencil.len() + 1];
        for (k, s) in stencil.iter().enumerate() {
            next[k + 1] += s;
            next[k] -= s;
        }
        stencil = next;
    }
    let mut g = vec![0.0; m * m];
    for r in 0..(m + 1).saturating_sub(stencil.len()) {
        for (a, sa) in stencil.iter().enumerate() {
            for (b, sb) in stencil.iter().enumerate() {
                g[(r + a) * m + r + b] += sa * sb;
            }
        }
    }
    g
}

/// Uniform cubic B-spline basis on one span, t in [0, 1].
#[inline(always)]
fn basis(t: f64) -> [f64; 4] {
    let s = 1.0 - t;
    let t2 = t * t;
    let t3 = t2 * t;
    const SIXTH: f64 = 1.0 / 6.0;
    [s * s * s * SIXTH, (3.0 * t3 - 6.0 * t2 + 4.0) * SIXTH, (-3.0 * t3 + 3.0 * t2 + 3.0 * t + 1.0) * SIXTH, t3 * SIXTH]
}

#[inline(always)]
fn basis_d1(t: f64) -> [f64; 4] {
    let s = 1.0 - t;
    let t2 = t * t;
    [-0.5 * s * s, 1.5 * t2 - 2.0 * t, -1.5 * t2 + t + 0.5, 0.5 * t2]
}

#[inline(always)]
fn basis_d2(t: f64) -> [f64; 4] {
    [1.0 - t, 3.0 * t - 2.0, 1.0 - 3.0 * t, t]
}

/// Refuses two vertices over the same (x, y) (within 1e-7 of the extent) whose heights differ by
/// more than 10 times that (a slope over 84 degrees). Returns the number of distinct (x, y) cells.
fn check_overhangs(vertices: &[Point3<f64>], used: &[usize], extent: f64) -> Result<usize, FitError> {
    let tol = 1e-7 * extent;
    let key = |p: &Point3<f64>| ((p.x / tol).floor() as i64, (p.y / tol).floor() as i64);
    let mut cells: Vec<((i64, i64), usize)> = used.iter().map(|&i| (key(&vertices[i]), i)).collect();
    cells.sort_unstable();
    let mut distinct = 0;
    for (n, &((kx, ky), i)) in cells.iter().enumerate() {
        if n == 0 || cells[n - 1].0 != (kx, ky) {
            distinct += 1;
        }
        let p = vertices[i];
        for dx in -1..=1 {
            for dy in -1..=1 {
                let k = (kx + dx, ky + dy);
                let from = cells.partition_point(|c| c.0 < k);
                for &(_, j) in cells[from..].iter().take_while(|c| c.0 == k) {
                    let q = vertices[j];
                    let close = (p.x - q.x).abs() <= tol && (p.y - q.y).abs() <= tol;
                    if j > i && close && (p.z - q.z).abs() > 10.0 * tol {
                        let [x_mm, y_mm, z_first_mm, z_second_mm] = [p.x, p.y, p.z, q.z].map(|v| 1e3 * v);
                        return Err(FitError::Overhang { first: i, second: j, x_mm, y_mm, z_first_mm, z_second_mm });
                    }
                }
            }
        }
    }
    Ok(distinct)
}

/// About the vertex spacing: the area the vertices occupy (bins of about two vertex spacings
/// that hold one) over the number of distinct vertices.
fn data_spacing(vertices: &[Point3<f64>], used: &[usize], distinct: usize, x: [f64; 2], y: [f64; 2]) -> f64 {
    let (wx, wy) = (x[1] - x[0], y[1] - y[0]);
    let n = distinct.max(1) as f64;
    let bin = 2.0 * (wx * wy / n).sqrt();
    let bins = [((wx / bin).ceil() as usize).clamp(1, 4096), ((wy / bin).ceil() as usize).clamp(1, 4096)];
    let mut occupied = vec![false; bins[0] * bins[1]];
    for &i in used {
        let p = vertices[i];
        let bi = (((p.x - x[0]) / wx * bins[0] as f64) as usize).min(bins[0] - 1);
        let bj = (((p.y - y[0]) / wy * bins[1] as f64) as usize).min(bins[1] - 1);
        occupied[bi * bins[1] + bj] = true;
    }
    let area = occupied.iter().filter(|&&o| o).count() as f64 * (wx * wy) / (bins[0] * bins[1]) as f64;
    (area / n).sqrt()
}

/// Multiply-adds of the banded Cholesky for `spans`.
fn cholesky_work(spans: [usize; 2]) -> f64 {
    let band = (REACH * (spans[0].min(spans[1]) + 3) + REACH) as f64;
    ((spans[0] + 3) * (spans[1] + 3)) as f64 * band * band / 2.0
}

/// A symmetric positive definite band matrix, lower half by rows: row i holds columns i - width ..= i.
struct Band {
    n: usize,
    width: usize,
    data: Vec<f64>,
}

impl Band {
    fn new(n: usize, width: usize) -> Self {
        let width = width.min(n.saturating_sub(1));
        Self { n, width, data: vec![0.0; n * (width + 1)] }
    }

    #[inline(always)]
    fn at(&mut self, i: usize, j: usize) -> &mut f64 {
        debug_assert!(j <= i && i - j <= self.width);
        &mut self.data[i * (self.width + 1) + self.width + j - i]
    }

    /// In place: L with L L^T = A (row-oriented, dot products over contiguous row pieces).
    fn cholesky(&mut self) -> Result<(), FitError> {
        let (n, w) = (self.n, self.width);
        let stride = w + 1;
        for i in 0..n {
            let k0 = i.saturating_sub(w);
            let (before, rest) = self.data.split_at_mut(i * stride);
            let row_i = &mut rest[..stride];
            for j in k0..i {
                // L[i][k] at row_i[w + k - i], L[j][k] at row_j[w + k - j], k in k0..j.
                let row_j = &before[j * stride..(j + 1) * stride];
                let s = row_i[w + j - i] - dot(&row_i[w + k0 - i..w + j - i], &row_j[w + k0 - j..w]);
                row_i[w + j - i] = s * row_j[w];
            }
            let s = row_i[w] - dot(&row_i[w + k0 - i..w], &row_i[w + k0 - i..w]);
            if !s.is_finite() || s <= 1e-14 * row_i[w].abs() {
                return Err(FitError::Singular { pivot: i, unknowns: n });
            }
            // Keep the inverse of the diagonal: rows below divide by it.
            row_i[w] = 1.0 / s.sqrt();
        }
        Ok(())
    }

    /// Solves L L^T x = b in place (after `cholesky`).
    fn solve(&self, b: &mut [f64]) {
        let (n, w) = (self.n, self.width);
        let stride = w + 1;
        for i in 0..n {
            let k0 = i.saturating_sub(w);
            let row = &self.data[i * stride..(i + 1) * stride];
            b[i] = (b[i] - dot(&row[w + k0 - i..w], &b[k0..i])) * row[w];
        }
        for i in (0..n).rev() {
            let row = &self.data[i * stride..(i + 1) * stride];
            b[i] *= row[w];
            let k0 = i.saturating_sub(w);
            let bi = b[i];
            for (bk, l) in b[k0..i].iter_mut().zip(&row[w + k0 - i..w]) {
                *bk -= l * bi;
            }
        }
    }
}

/// Dot product with eight partial sums, so that it vectorizes.
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut s = [0.0; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ac.remainder().iter().zip(bc.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ac.zip(bc) {
        for k in 0..8 {
            s[k] += x[k] * y[k];
        }
    }
    (s[0] + s[4]) + (s[1] + s[5]) + (s[2] + s[6]) + (s[3] + s[7]) + tail
}

#[cfg(test)]
mod tests;
