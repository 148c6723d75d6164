//! Speed over a stretch as a function of the path parameter, for stretches that neither start
//! nor end at rest: sdot^2 = x(s), a uniform cubic B-spline in s.
//!
//! x comes from a time-optimal parameterisation (reachability analysis: backward pass for the
//! sets of reachable x, forward pass taking the largest path acceleration) under the velocity
//! and acceleration limits, both scaled by kappa. The B-spline with the optimum as control
//! values is C2, so sddot = x'/2 and the path jerk sdddot = sdot x''/2 are continuous, and it
//! stays within a knot's reach of the optimum, which the margin 1 - kappa absorbs. With
//! x'(s) = x''(s) = 0 where a stretch meets the image cruise, the joins are jerk-continuous.
//! Jerk is left to the caller's check, which lowers the acceleration scale until it passes.

use super::profile::State;
use super::spline::{Derivatives, PathSpline};

/// Gauss-Legendre nodes and weights on [0, 1].
const GAUSS: [(f64, f64); 5] = [
    (0.046_910_077_030_668, 0.118_463_442_528_094_5),
    (0.230_765_344_947_158_5, 0.239_314_335_249_683_2),
    (0.5, 0.284_444_444_444_444_4),
    (0.769_234_655_052_841_5, 0.239_314_335_249_683_2),
    (0.953_089_922_969_332, 0.118_463_442_528_094_5),
];
/// Sub-intervals of the quadrature over a knot interval.
const QUADRATURE: usize = 4;
/// Spacing (frames) of the grid the optimum is computed on.
const FINE: f64 = 0.25;
/// Fewest grid and knot intervals per stretch.
const MIN_INTERVALS: usize = 8;
/// Control values held at the pinned speed at each pinned end: the B-spline's value and two
/// derivatives there then match the cruise.
const PINNED: usize = 3;

/// sdot^2 over s in [0, length] (relative to the stretch start): knot spacing `knot`,
/// control values c[0..n + 3] for the n knot intervals, and the time at each knot.
#[derive(Clone, Debug)]
pub(crate) struct SpeedCurve {
    knot: f64,
    c: Vec<f64>,
    times: Vec<f64>,
}

impl SpeedCurve {
    fn new(knot: f64, c: Vec<f64>) -> Self {
        let mut curve = Self { knot, c, times: Vec::new() };
        let n = curve.intervals();
        let mut times = Vec::with_capacity(n + 1);
        times.push(0.0);
        for k in 0..n {
            times.push(times[k] + curve.elapsed(k, 1.0));
        }
        curve.times = times;
        curve
    }

    fn intervals(&self) -> usize {
        self.c.len() - 3
    }

    pub fn duration(&self) -> f64 {
        self.times[self.intervals()]
    }

    /// Frames covered.
    pub fn length(&self) -> f64 {
        self.intervals() as f64 * self.knot
    }

    /// The same curve `k` times as fast.
    pub fn scaled(&self, k: f64) -> Self {
        Self {
            knot: self.knot,
            c: self.c.iter().map(|c| c * k * k).collect(),
            times: self.times.iter().map(|t| t / k).collect(),
        }
    }

    /// x, dx/ds, d2x/ds2 at fraction v of knot interval k.
    #[inline]
    fn x(&self, k: usize, v: f64) -> (f64, f64, f64) {
        let c = &self.c[k..k + 4];
        let w = 1.0 - v;
        let v2 = v * v;
        let x = (c[0] * w * w * w
            + c[1] * (3.0 * v2 * v - 6.0 * v2 + 4.0)
            + c[2] * (-3.0 * v2 * v + 3.0 * v2 + 3.0 * v + 1.0)
            + c[3] * v2 * v)
            / 6.0;
        let dx = (-c[0] * w * w + c[1] * (3.0 * v2 - 4.0 * v) + c[2] * (-3.0 * v2 + 2.0 * v + 1.0) + c[3] * v2)
            / (2.0 * self.knot);
        let ddx = (c[0] * w + c[1] * (3.0 * v - 2.0) + c[2] * (1.0 - 3.0 * v) + c[3] * v) / (self.knot * self.knot);
        (x, dx, ddx)
    }

    /// Time to go from the start of knot interval k to fraction v of it: composite
    /// Gauss-Legendre, accurate to about 1e-9 even where the speed changes eightfold within
    /// an interval, so that the sampled s(t) has the derivatives the checks assumed.
    #[inline]
    fn elapsed(&self, k: usize, v: f64) -> f64 {
        let h = v / QUADRATURE as f64;
        let sum: f64 = (0..QUADRATURE)
            .map(|i| GAUSS.iter().map(|&(g, w)| w / self.x(k, h * (i as f64 + g)).0.sqrt()).sum::<f64>())
            .sum();
        self.knot * h * sum
    }

    /// State at fraction v of knot interval k.
    #[inline]
    fn state(&self, k: usize, v: f64) -> State {
        let (x, dx, ddx) = self.x(k, v);
        let sd = x.max(0.0).sqrt();
        State { s: (k as f64 + v) * self.knot, sd, sdd: 0.5 * dx, sddd: 0.5 * sd * ddx }
    }

    /// State at parameter s (relative), for the checks.
    pub fn at_s(&self, s: f64) -> State {
        let n = self.intervals();
        let u = (s / self.knot).clamp(0.0, n as f64);
        let k = (u.floor() as usize).min(n - 1);
        self.state(k, u - k as f64)
    }

    /// Check points: `per_frame` per frame and at least 4 per knot interval, both ends included.
    pub fn grid(&self, per_frame: f64) -> impl Iterator<Item = f64> + '_ {
        let m = ((self.knot * per_frame).ceil() as usize).max(4);
        let total = m * self.intervals();
        (0..=total).map(move |i| i as f64 / m as f64 * self.knot)
    }

    /// State at time t after the stretch start: Newton on the interval's elapsed time.
    #[inline]
    pub fn at(&self, t: f64) -> State {
        let n = self.intervals();
        let k = self.times.partition_point(|&tk| tk <= t).saturating_sub(1).min(n - 1);
        let span = self.times[k + 1] - self.times[k];
        let tau = (t - self.times[k]).clamp(0.0, span);
        let mut v = tau / span;
        for _ in 0..8 {
            let step = (self.elapsed(k, v) - tau) * self.x(k, v).0.sqrt() / self.knot;
            v = (v - step).clamp(0.0, 1.0);
            if step.abs() < 1e-14 {
                break;
            }
        }
        self.state(k, v)
    }
}

/// Path derivatives on the fine grid of a stretch, computed once and reused across knot
/// spacings and scales.
pub(crate) struct Grid {
    step: f64,
    count: usize,
    d1: Vec<f64>,
    d2: Vec<f64>,
}

impl Grid {
    /// Nodes over [p0, p0 + length] at spacing near FINE (at least MIN_INTERVALS intervals).
    pub fn new(spline: &PathSpline, p0: f64, length: f64) -> Self {
        let n = ((length / FINE).ceil() as usize).max(MIN_INTERVALS);
        let step = length / n as f64;
        let dofs = spline.dofs();
        let mut ws = Derivatives::new(dofs);
        let (mut d1, mut d2) = (Vec::with_capacity((n + 1) * dofs), Vec::with_capacity((n + 1) * dofs));
        for i in 0..=n {
            spline.derivatives(p0 + i as f64 * step, &mut ws);
            d1.extend_from_slice(&ws.d1);
            d2.extend_from_slice(&ws.d2);
        }
        Self { step, count: n + 1, d1, d2 }
    }
}

/// Bounds on the path acceleration u at one knot, as lines in x: lower u >= a + b x, upper
/// u <= a + b x.
struct Lines {
    lower: Vec<(f64, f64)>,
    upper: Vec<(f64, f64)>,
}

impl Lines {
    /// The joint acceleration limits |q'' x + q' u| <= accel at knot i; returns the extra cap
    /// on x from joints with q' = 0.
    fn joints(&mut self, grid: &Grid, i: usize, accel: &[f64]) -> f64 {
        let dofs = accel.len();
        self.lower.clear();
        self.upper.clear();
        let mut xmax = f64::INFINITY;
        for (j, &a) in accel.iter().enumerate() {
            let (d1, d2) = (grid.d1[i * dofs + j], grid.d2[i * dofs + j]);
            if d1 != 0.0 {
                let slope = -d2 / d1;
                self.lower.push((-a / d1.abs(), slope));
                self.upper.push((a / d1.abs(), slope));
            } else if d2 != 0.0 {
                xmax = xmax.min(a / d2.abs());
            }
        }
        xmax
    }

    /// The x for which some u satisfies every line: every lower below every upper.
    fn feasible(&self, mut lo: f64, mut hi: f64) -> Option<(f64, f64)> {
        for &(a0, b0) in &self.lower {
            for &(a1, b1) in &self.upper {
                let (coef, rhs) = (b0 - b1, a1 - a0);
                if coef > 0.0 {
                    hi = hi.min(rhs / coef);
                } else if coef < 0.0 {
                    lo = lo.max(rhs / coef);
                } else if rhs < 0.0 {
                    return None;
                }
            }
        }
        (lo <= hi).then_some((lo, hi))
    }
}

/// The time-optimal sdot^2 on the grid under the velocity limits, the cap on sdot^2 and the
/// acceleration limits, the limits scaled by `kappa` (full at pinned nodes, which cruise), as
/// a speed curve with knots near `spacing` apart. `start` / `end`: the pinned sdot^2 at the
/// ends (held over the first / last knot interval), or free. None if the stretch cannot be
/// traversed so, or would have to stop.
#[allow(clippy::too_many_arguments)]
pub(crate) fn optimal(
    grid: &Grid,
    inv_v: &[f64],
    inv_a: &[f64],
    cap: f64,
    kappa: f64,
    start: Option<f64>,
    end: Option<f64>,
    spacing: f64,
) -> Option<SpeedCurve> {
    let dofs = inv_v.len();
    let n = grid.count - 1;
    let h = grid.step;
    let length = n as f64 * h;
    let m = ((length / spacing).round() as usize).max(MIN_INTERVALS);
    let knot = length / m as f64;
    let held = knot * (1.0 + 1e-9);
    let pinned = |i: usize| match (start, end) {
        (Some(x), _) if i as f64 * h <= held => Some(x),
        (_, Some(x)) if (n - i) as f64 * h <= held => Some(x),
        _ => None,
    };
    let full: Vec<f64> = inv_a.iter().map(|i| 1.0 / i).collect();
    let scaled: Vec<f64> = full.iter().map(|a| a * kappa).collect();
    let xmax = |i: usize| {
        let k = if pinned(i).is_some() { 1.0 } else { kappa };
        (0..dofs).fold(cap, |m, j| {
            let d1 = grid.d1[i * dofs + j].abs();
            if d1 > 0.0 { m.min((k / (d1 * inv_v[j])).powi(2)) } else { m }
        })
    };
    let mut lines = Lines { lower: Vec::with_capacity(dofs + 1), upper: Vec::with_capacity(dofs + 1) };
    // Reachable sets, backward from the end.
    let mut sets = vec![(0.0, 0.0); n + 1];
    for i in (0..=n).rev() {
        let accel = if pinned(i).is_some() { &full } else { &scaled };
        let top = xmax(i).min(lines.joints(grid, i, accel));
        if i < n {
            let (lo, hi) = sets[i + 1];
            lines.lower.push((lo / (2.0 * h), -1.0 / (2.0 * h)));
            lines.upper.push((hi / (2.0 * h), -1.0 / (2.0 * h)));
        }
        let (mut lo, mut hi) = lines.feasible(0.0, top)?;
        if let Some(x) = pinned(i) {
            let tol = 1e-9 * x;
            if x < lo - tol || x > hi + tol {
                return None;
            }
            (lo, hi) = (x, x);
        }
        sets[i] = (lo, hi);
    }
    // Forward: the largest path acceleration that stays reachable.
    let mut x = vec![start.unwrap_or(sets[0].1)];
    for i in 0..n {
        let accel = if pinned(i).is_some() { &full } else { &scaled };
        lines.joints(grid, i, accel);
        let xi = x[i];
        let (lo, hi) = sets[i + 1];
        let u = lines.upper.iter().map(|&(a, b)| a + b * xi).fold((hi - xi) / (2.0 * h), f64::min);
        x.push((xi + 2.0 * h * u).clamp(lo, hi));
    }
    // The optimum (piecewise linear on the grid) at the knots as control values, ends held:
    // the B-spline stays within a knot's reach of it.
    let at = |s: f64| {
        let u = (s / h).clamp(0.0, n as f64);
        let i = (u.floor() as usize).min(n - 1);
        x[i] + (u - i as f64) * (x[i + 1] - x[i])
    };
    let mut c: Vec<f64> = (-1..=m as isize + 1).map(|k| at(k as f64 * knot)).collect();
    if let Some(x0) = start {
        c[..PINNED].fill(x0);
    }
    if let Some(x1) = end {
        let len = c.len();
        c[len - PINNED..].fill(x1);
    }
    let peak = c.iter().fold(0.0f64, |m, &v| m.max(v));
    if !c.iter().all(|&v| v > 1e-6 * peak) {
        return None;
    }
    Some(SpeedCurve::new(knot, c))
}
