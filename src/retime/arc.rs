//! The path by distance along it: frames are a pixel apart in the image's
//! plane, but farther apart on the sloped parts of a curved surface, so a
//! constant pace in frames is not a constant speed over the surface. The
//! joint path is resampled at equal steps of distance (u = 0, 1, 2, ...,
//! one reference spacing apart) for the time scaling, and its samples are
//! mapped back to frames.

use rayon::prelude::*;

use super::tridiagonal::solve_in_runs;

/// Resampled points per parallel run.
const RUN: usize = 1 << 14;

/// Frame positions along the path, in reference spacings.
#[derive(Debug, Clone)]
pub struct ArcLength {
    /// u of each frame: 0 first, strictly increasing.
    knots: Vec<f64>,
}

impl ArcLength {
    /// From the distance between consecutive frames, in reference spacings
    /// (each clamped to at least a thousandth of one, so u keeps increasing).
    pub fn new(spacing: &[f64]) -> Self {
        let mut knots = Vec::with_capacity(spacing.len() + 1);
        let mut u = 0.0;
        knots.push(u);
        for &d in spacing {
            u += d.max(1e-3);
            knots.push(u);
        }
        // The last frame at a whole number of steps: the resampled path ends where the frames do.
        let end = u.round().max(1.0);
        for k in &mut knots {
            *k *= end / u.max(f64::MIN_POSITIVE);
        }
        Self { knots }
    }

    /// Resampled points u = 0, 1, ..., the last frame's u.
    pub fn samples(&self) -> usize {
        self.knots.last().map_or(0, |&u| u.round() as usize + 1)
    }

    /// Frames x dofs `q` resampled at u = 0, 1, ...: a natural cubic spline
    /// per joint through the frames at their u, evaluated in parallel runs.
    pub fn resample(&self, q: &[f64], dofs: usize) -> Vec<f64> {
        let m = self.second_derivatives(q, dofs);
        let mut out = vec![0.0; self.samples() * dofs];
        out.par_chunks_mut(RUN * dofs).enumerate().for_each(|(c, run)| {
            let first = c * RUN;
            // The segment of the run's first point (the knot before it), walked on from there.
            let mut i = self.knots.partition_point(|&x| x < first as f64).saturating_sub(1);
            for (k, row) in (first..).zip(run.chunks_exact_mut(dofs)) {
                let u = k as f64;
                while i + 2 < self.knots.len() && self.knots[i + 1] < u {
                    i += 1;
                }
                let (u0, u1) = (self.knots[i], self.knots[i + 1]);
                let h = u1 - u0;
                let (a, b) = ((u1 - u) / h, (u - u0) / h);
                for (j, o) in row.iter_mut().enumerate() {
                    let (y0, y1) = (q[i * dofs + j], q[(i + 1) * dofs + j]);
                    let (m0, m1) = (m[i * dofs + j], m[(i + 1) * dofs + j]);
                    *o = a * y0 + b * y1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
                }
            }
        });
        out
    }

    /// [`Self::nearest_frame`] of every resampled point, in parallel.
    pub fn nearest_frames(&self) -> Vec<usize> {
        (0..self.samples()).into_par_iter().map(|k| self.nearest_frame(k)).collect()
    }

    /// The frame nearest resampled point `k`.
    pub fn nearest_frame(&self, k: usize) -> usize {
        let u = k as f64;
        let after = self.knots.partition_point(|&x| x < u).min(self.knots.len() - 1);
        if after > 0 && u - self.knots[after - 1] < self.knots[after] - u { after - 1 } else { after }
    }

    /// The frame parameter (fractional frame index) at `u`.
    pub fn frame_at(&self, u: f64) -> f64 {
        self.frame_in(self.knots.partition_point(|&x| x < u), u)
    }

    /// [`Self::frame_at`] of every value in place: a program's samples, in
    /// order along the path, are found by walking the knots from the last
    /// one (a search only where a value goes back), in parallel runs.
    pub fn frames_at(&self, us: &mut [f64]) {
        us.par_chunks_mut(1 << 16).for_each(|run| {
            // The run's first value is searched for.
            let (mut at, mut last) = (0, f64::INFINITY);
            for u in run.iter_mut() {
                // NaN compares false and is searched for, as frame_at does.
                if *u >= last {
                    while at < self.knots.len() && self.knots[at] < *u {
                        at += 1;
                    }
                } else {
                    at = self.knots.partition_point(|&x| x < *u);
                }
                last = *u;
                *u = self.frame_in(at, *u);
            }
        });
    }

    /// The frame parameter at `u`, `after` the index of the first knot at or past it.
    fn frame_in(&self, after: usize, u: f64) -> f64 {
        let n = self.knots.len();
        let after = after.clamp(1, n - 1);
        let (u0, u1) = (self.knots[after - 1], self.knots[after]);
        (after - 1) as f64 + ((u - u0) / (u1 - u0)).clamp(0.0, 1.0)
    }

    /// Natural-spline second derivatives over the non-uniform knots, frames x dofs.
    fn second_derivatives(&self, q: &[f64], dofs: usize) -> Vec<f64> {
        let h = |i: usize| self.knots[i + 1] - self.knots[i];
        let slope = |k: usize, j: usize| (q[(k + 1) * dofs + j] - q[k * dofs + j]) / h(k);
        // h[i-1] M[i-1] + 2 (h[i-1] + h[i]) M[i] + h[i] M[i+1] = 6 (slope[i] - slope[i-1]): the
        // off-diagonals are half the diagonal, so a value's influence at most halves per frame.
        solve_in_runs(
            self.knots.len(),
            dofs,
            96,
            |i| [h(i - 1), 2.0 * (h(i - 1) + h(i)), h(i)],
            |i, j| 6.0 * (slope(i, j) - slope(i - 1, j)),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equal_spacing_resamples_to_the_frames_themselves() {
        let arc = ArcLength::new(&[1.0; 9]);
        let q: Vec<f64> = (0..10).flat_map(|f| [f as f64 * 0.1, (f as f64).sin()]).collect();
        assert_eq!(arc.samples(), 10);
        let r = arc.resample(&q, 2);
        assert!(r.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-12));
        assert_eq!(arc.nearest_frame(3), 3);
        assert!((arc.frame_at(4.5) - 4.5).abs() < 1e-12);
    }

    #[test]
    fn frames_at_is_frame_at_of_each_value() {
        let mut next = crate::testing::uniform(5);
        let spacing: Vec<f64> = (0..5000).map(|_| 0.2 + 3.0 * next()).collect();
        let arc = ArcLength::new(&spacing);
        let end = arc.knots[arc.knots.len() - 1];
        // In order along the path (with repeats and both ends passed), then backwards
        // steps and NaN among them, over more than one parallel run.
        let mut us: Vec<f64> = (0..200_000).map(|k| -1.0 + (end + 2.0) * k as f64 / 199_999.0).collect();
        us[1000] = us[999];
        for k in (5000..200_000).step_by(7919) {
            us[k] = end * next();
        }
        us[70_000] = f64::NAN;
        let expected: Vec<f64> = us.iter().map(|&u| arc.frame_at(u)).collect();
        arc.frames_at(&mut us);
        for (k, (a, b)) in us.iter().zip(&expected).enumerate() {
            assert!(a == b || (a.is_nan() && b.is_nan()), "value {k}: {a} against {b}");
        }
    }

    #[test]
    fn a_path_twice_as_long_in_its_middle_gets_twice_the_samples_there() {
        // Frames 0..=4 one step apart, 4..=8 two steps apart: 12 steps in all.
        let spacing = [1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 2.0];
        let arc = ArcLength::new(&spacing);
        assert_eq!(arc.samples(), 13);
        assert_eq!(arc.nearest_frame(12), 8);
        assert!((arc.frame_at(8.0) - 6.0).abs() < 1e-12);
        // A path linear in u is resampled exactly: q = u.
        let u = [0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 12.0];
        let r = arc.resample(&u, 1);
        assert!(r.iter().enumerate().all(|(k, v)| (v - k as f64).abs() < 1e-12), "{r:?}");
    }

    /// Over many parallel runs, each resampled point is the spline through its two knots.
    #[test]
    fn resampling_in_parallel_runs_matches_each_point_located_on_its_own() {
        let mut next = crate::testing::uniform(11);
        let spacing: Vec<f64> = (0..60_000).map(|_| 0.3 + 1.7 * next()).collect();
        let arc = ArcLength::new(&spacing);
        let q: Vec<f64> = (0..=spacing.len()).flat_map(|f| [(f as f64 * 1e-3).sin(), next()]).collect();
        let m = arc.second_derivatives(&q, 2);
        let (r, nearest) = (arc.resample(&q, 2), arc.nearest_frames());
        assert!(arc.samples() > 4 * RUN);
        let last = arc.knots.len() - 2;
        for k in (0..arc.samples()).step_by(97).chain([RUN - 1, RUN, RUN + 1, arc.samples() - 1]) {
            let u = k as f64;
            let i = arc.knots.partition_point(|&x| x < u).saturating_sub(1).min(last);
            let (u0, u1) = (arc.knots[i], arc.knots[i + 1]);
            let (h, a, b) = (u1 - u0, (u1 - u) / (u1 - u0), (u - u0) / (u1 - u0));
            for j in 0..2 {
                let (m0, m1) = (m[i * 2 + j], m[(i + 1) * 2 + j]);
                let v = a * q[i * 2 + j]
                    + b * q[(i + 1) * 2 + j]
                    + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
                assert_eq!(r[k * 2 + j], v, "point {k} joint {j}");
            }
            assert_eq!(nearest[k], arc.nearest_frame(k));
        }
    }
}
