//! Speed over a stretch as a function of the path parameter, for stretches that neither start
//! nor end at rest: sdot^2 = x(s), a uniform cubic B-spline in s.
//!
//! x comes from a time-optimal parameterisation (reachability analysis: backward pass for the
//! sets of reachable x, forward pass taking the largest path acceleration) under the velocity
//! and scaled acceleration limits. The B-spline over it is C2, so sddot = x'/2 and the path
//! jerk sdddot = sdot x''/2 are continuous; its control values are the optimum eroded over the
//! basis support, so x(s) never exceeds the optimum and thus its speed caps. With
//! x'(s) = x''(s) = 0 where a stretch meets the image cruise, the joins are jerk-continuous.
//! Jerk is left to the caller's check, which lowers the acceleration scale until it passes.

use super::profile::State;
use super::spline::{Derivatives, PathSpline};

/// Gauss-Legendre nodes and weights on [0, 1].
const GAUSS: [(f64, f64); 5] = [
    (0.046_910_077_030_668_0, 0.118_463_442_528_094_5),
    (0.230_765_344_947_158_5, 0.239_314_335_249_683_2),
    (0.5, 0.284_444_444_444_444_4),
    (0.769_234_655_052_841_5, 0.239_314_335_249_683_2),
    (0.953_089_922_969_332_0, 0.118_463_442_528_094_5),
];
/// Fewest knot intervals per stretch.
const MIN_INTERVALS: usize = 8;
/// Knots held at the pinned speed at each pinned end (value and two derivatives of the
/// B-spline there then match the cruise).
const PINNED: usize = 3;

/// sdot^2 over s in [0, length] (relative to the stretch start): knot spacing `knot`,
/// control values c[0..n + 3] for the n knot intervals, and the time at each knot.
#[derive(Clone, Debug, PartialEq)]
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
        let x = (c[0] * w * w * w + c[1] * (3.0 * v2 * v - 6.0 * v2 + 4.0) + c[2] * (-3.0 * v2 * v + 3.0 * v2 + 3.0 * v + 1.0)
            + c[3] * v2 * v)
            / 6.0;
        let dx = (-c[0] * w * w + c[1] * (3.0 * v2 - 4.0 * v) + c[2] * (-3.0 * v2 + 2.0 * v + 1.0) + c[3] * v2)
            / (2.0 * self.knot);
        let ddx = (c[0] * w + c[1] * (3.0 * v - 2.0) + c[2] * (1.0 - 3.0 * v) + c[3] * v) / (self.knot * self.knot);
        (x, dx, ddx)
    }

    /// Time to go from the start of knot interval k to fraction v of it.
    #[inline]
    fn elapsed(&self, k: usize, v: f64) -> f64 {
        self.knot * v * GAUSS.iter().map(|&(g, w)| w / self.x(k, v * g).0.sqrt()).sum::<f64>()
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

/// Path derivatives at the knots of a stretch, computed once and reused across scales.
pub(crate) struct Knots {
    knot: f64,
    d1: Vec<f64>,
    d2: Vec<f64>,
    /// Speed-squared cap at each knot.
    cap: Vec<f64>,
}

impl Knots {
    /// Knots over [p0, p0 + length] at spacing near `target` (at least MIN_INTERVALS
    /// intervals); `cap(s)` bounds sdot^2 at s.
    pub fn new(spline: &PathSpline, p0: f64, length: f64, target: f64, cap: impl Fn(f64) -> f64) -> Self {
        let n = ((length / target).round() as usize).max(MIN_INTERVALS);
        let knot = length / n as f64;
        let dofs = spline.dofs();
        let mut ws = Derivatives::new(dofs);
        let (mut d1, mut d2, mut caps) = (Vec::with_capacity((n + 1) * dofs), Vec::new(), Vec::new());
        for i in 0..=n {
            let s = p0 + i as f64 * knot;
            spline.derivatives(s, &mut ws);
            d1.extend_from_slice(&ws.d1);
            d2.extend_from_slice(&ws.d2);
            caps.push(cap(s));
        }
        Self { knot, d1, d2, cap: caps }
    }

    fn count(&self) -> usize {
        self.cap.len()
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
    fn joints(&mut self, knots: &Knots, i: usize, accel: &[f64]) -> f64 {
        let dofs = accel.len();
        self.lower.clear();
        self.upper.clear();
        let mut xmax = f64::INFINITY;
        for (j, &a) in accel.iter().enumerate() {
            let (d1, d2) = (knots.d1[i * dofs + j], knots.d2[i * dofs + j]);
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

/// The time-optimal sdot^2 at the knots under the velocity limits (and caps) and the
/// acceleration limits scaled by `kappa` (full limits at pinned knots, which cruise), as a
/// speed curve. `start` / `end`: the pinned sdot^2 at the ends, or free. None if the stretch
/// cannot be traversed so, or would have to stop.
pub(crate) fn optimal(
    knots: &Knots,
    inv_v: &[f64],
    inv_a: &[f64],
    kappa: f64,
    start: Option<f64>,
    end: Option<f64>,
) -> Option<SpeedCurve> {
    let dofs = inv_v.len();
    let count = knots.count();
    let n = count - 1;
    let h = knots.knot;
    let pinned = |i: usize| match (start, end) {
        (Some(x), _) if i < PINNED => Some(x),
        (_, Some(x)) if i + PINNED > n => Some(x),
        _ => None,
    };
    let full: Vec<f64> = inv_a.iter().map(|i| 1.0 / i).collect();
    let scaled: Vec<f64> = full.iter().map(|a| a * kappa).collect();
    let xmax = |i: usize| {
        (0..dofs).fold(knots.cap[i], |m, j| {
            let d1 = knots.d1[i * dofs + j].abs();
            if d1 > 0.0 { m.min((1.0 / (d1 * inv_v[j])).powi(2)) } else { m }
        })
    };
    let mut lines = Lines { lower: Vec::with_capacity(dofs + 1), upper: Vec::with_capacity(dofs + 1) };
    // Reachable sets, backward from the end.
    let mut sets = vec![(0.0, 0.0); count];
    for i in (0..count).rev() {
        let accel = if pinned(i).is_some() { &full } else { &scaled };
        let cap = xmax(i).min(lines.joints(knots, i, accel));
        if i < n {
            let (lo, hi) = sets[i + 1];
            lines.lower.push((lo / (2.0 * h), -1.0 / (2.0 * h)));
            lines.upper.push((hi / (2.0 * h), -1.0 / (2.0 * h)));
        }
        let (mut lo, mut hi) = lines.feasible(0.0, cap)?;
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
        lines.joints(knots, i, accel);
        let xi = x[i];
        let (lo, hi) = sets[i + 1];
        let u = lines.upper.iter().map(|&(a, b)| a + b * xi).fold((hi - xi) / (2.0 * h), f64::min);
        x.push((xi + 2.0 * h * u).clamp(lo, hi));
    }
    // Erode over the basis support (the knots within two of each control value, ends held), so
    // the B-spline on each interval stays below the optimum at both of its knots.
    let at = |i: isize| x[i.clamp(0, n as isize) as usize];
    let mut c: Vec<f64> =
        (-1..=n as isize + 1).map(|k| (k - 2..=k + 2).map(at).fold(f64::INFINITY, f64::min)).collect();
    if let Some(x0) = start {
        c[..PINNED].fill(x0);
    }
    if let Some(x1) = end {
        let len = c.len();
        c[len - PINNED..].fill(x1);
    }
    let peak = c.iter().fold(0.0f64, |m, &v| m.max(v));
    if !(c.iter().all(|&v| v > 1e-6 * peak)) {
        return None;
    }
    Some(SpeedCurve::new(h, c))
}
