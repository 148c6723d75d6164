//! The joint path as a function of the frame parameter s: a natural cubic spline per joint.
//!
//! Cubic, because it is the smoothest C2 interpolant of the frames and its derivatives can be
//! bounded exactly on a segment (q''' is constant there, q'' linear, q' quadratic); C2 in s is
//! what makes the joint acceleration continuous in time and the joint jerk bounded.

use super::tridiagonal::solve_in_runs;

/// Knots at s = 0, 1, ..., frames - 1; values and second derivatives stored frame-major.
pub(crate) struct PathSpline {
    dofs: usize,
    frames: usize,
    y: Vec<f64>,
    m: Vec<f64>,
}

/// q', q'', q''' of every joint at one s: a workspace reused across evaluations.
pub(crate) struct Derivatives {
    pub d1: Vec<f64>,
    pub d2: Vec<f64>,
    pub d3: Vec<f64>,
}

impl Derivatives {
    pub fn new(dofs: usize) -> Self {
        Self { d1: vec![0.0; dofs], d2: vec![0.0; dofs], d3: vec![0.0; dofs] }
    }
}

impl PathSpline {
    /// `q` is frames x dofs, frame-major, at least two frames.
    pub fn new(q: &[f64], dofs: usize) -> Self {
        let frames = q.len() / dofs;
        // M[i-1] + 4 M[i] + M[i+1] = 6 (y[i-1] - 2 y[i] + y[i+1]), M = 0 at both ends; a
        // value's influence decays by 2 - sqrt(3) per frame (0.27^48 < 1e-27).
        let y = |i: usize, j: usize| q[i * dofs + j];
        let m = solve_in_runs(
            frames,
            dofs,
            48,
            |_| [1.0, 4.0, 1.0],
            |i, j| 6.0 * (y(i - 1, j) - 2.0 * y(i, j) + y(i + 1, j)),
        );
        Self { dofs, frames, y: q.to_vec(), m }
    }

    pub fn dofs(&self) -> usize {
        self.dofs
    }

    /// The largest parameter value, frames - 1.
    pub fn end(&self) -> f64 {
        (self.frames - 1) as f64
    }

    /// Segment index and offset in it; s is clamped to the path.
    #[inline]
    fn locate(&self, s: f64) -> (usize, f64) {
        let s = s.clamp(0.0, self.end());
        let i = s.floor().min((self.frames - 2) as f64);
        (i as usize, s - i)
    }

    /// q(s) of every joint into `out` (dofs long).
    #[inline]
    pub fn position(&self, s: f64, out: &mut [f64]) {
        let (i, x) = self.locate(s);
        let w = 1.0 - x;
        let (a, b) = (i * self.dofs, (i + 1) * self.dofs);
        let cw = w * (w * w - 1.0) / 6.0;
        let cx = x * (x * x - 1.0) / 6.0;
        for (j, o) in out.iter_mut().enumerate() {
            *o = w * self.y[a + j] + x * self.y[b + j] + cw * self.m[a + j] + cx * self.m[b + j];
        }
    }

    /// q'(s), q''(s), q'''(s) of every joint (q''' is that of the segment holding s).
    #[inline]
    pub fn derivatives(&self, s: f64, out: &mut Derivatives) {
        let (i, x) = self.locate(s);
        let w = 1.0 - x;
        let (a, b) = (i * self.dofs, (i + 1) * self.dofs);
        let c0 = (1.0 - 3.0 * w * w) / 6.0;
        let c1 = (3.0 * x * x - 1.0) / 6.0;
        for j in 0..self.dofs {
            let (m0, m1) = (self.m[a + j], self.m[b + j]);
            out.d1[j] = self.y[b + j] - self.y[a + j] + c0 * m0 + c1 * m1;
            out.d2[j] = w * m0 + x * m1;
            out.d3[j] = m1 - m0;
        }
    }

    /// Exact maxima of |q'|, |q''|, |q'''| of `joint` over segment `i` (s in [i, i + 1]).
    pub fn segment_peaks(&self, i: usize, joint: usize) -> [f64; 3] {
        let (a, b) = (i * self.dofs + joint, (i + 1) * self.dofs + joint);
        let (m0, m1) = (self.m[a], self.m[b]);
        let dy = self.y[b] - self.y[a];
        let mut d1 = (dy - (2.0 * m0 + m1) / 6.0).abs().max((dy + (m0 + 2.0 * m1) / 6.0).abs());
        // q' is quadratic; its vertex lies inside the segment where q'' changes sign.
        if m0 * m1 < 0.0 {
            let x = m0 / (m0 - m1);
            let w = 1.0 - x;
            d1 = d1.max((dy + ((1.0 - 3.0 * w * w) * m0 + (3.0 * x * x - 1.0) * m1) / 6.0).abs());
        }
        [d1, m0.abs().max(m1.abs()), (m1 - m0).abs()]
    }
}
