//! Where the path speed may vary (stretches) and how it varies there (a searched profile).
//!
//! Between stretches the speed is the image speed sigma. A stretch covers an overscan run (a
//! turnaround, or the lead-in / lead-out from / to rest) and, with dynamic power, the image
//! spans that cannot hold sigma. Its profile is searched in a two-parameter family: the plateau
//! speed vm = sigma (1 - d) and the ramp fraction r of the stretch's time.

use rayon::prelude::*;

use super::profile::Profile;
use super::spline::{Derivatives, PathSpline};

/// Fraction of each limit that planning uses: the margin covers the sampling of the checks.
pub(crate) const SAFETY: f64 = 0.98;

/// Ramp fractions tried (each ramp's share of the stretch's time).
const RAMPS: [f64; 5] = [0.5, 0.35, 0.25, 0.15, 0.08];
/// Plateau depths d (vm = sigma (1 - d)) tried in order, fastest first: speed-ups (d < 0) are
/// only tried in stretches clear of the image, where the feed does not matter.
const SPEEDUPS: [f64; 10] = [-7.0, -5.0, -3.5, -2.5, -1.75, -1.25, -0.85, -0.5, -0.25, -0.1];
const DEPTHS: [f64; 12] = [0.0, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.85, 0.92, 0.96, 0.99];
/// Bisection steps between the last failing and the first passing depth.
const REFINE: usize = 7;
/// Check points per frame covered, and at least this many per ramp and per plateau.
const PER_FRAME: f64 = 6.0;
const PER_RAMP: usize = 24;
const PER_PLATEAU: usize = 8;
/// Initial margin of a dynamic-power slow-down around an infeasible image segment, and the
/// first growth of a stretch whose profile search fails (frames; doubled on each failure).
const DIP_MARGIN: f64 = 2.0;
const FIRST_GROWTH: f64 = 4.0;

/// Reciprocals of SAFETY times each joint limit.
pub(crate) struct Limits {
    pub inv_v: Vec<f64>,
    pub inv_a: Vec<f64>,
    pub inv_j: Vec<f64>,
}

impl Limits {
    pub fn new(v: &[f64], a: &[f64], j: &[f64]) -> Self {
        let inv = |l: &[f64]| l.iter().map(|x| 1.0 / (SAFETY * x)).collect();
        Self { inv_v: inv(v), inv_a: inv(a), inv_j: inv(j) }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Velocity,
    Acceleration,
    Jerk,
}

impl Kind {
    pub fn name(self) -> &'static str {
        match self {
            Kind::Velocity => "velocity",
            Kind::Acceleration => "acceleration",
            Kind::Jerk => "jerk",
        }
    }
}

/// The largest sigma something allows, and which joint limit at which s sets it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Binding {
    pub sigma: f64,
    pub joint: usize,
    pub kind: Kind,
    pub s: f64,
}

/// Worst limit ratios at unit speed scale; sigma enters as sigma, sigma^2, sigma^3.
struct Worst {
    ratio: [f64; 3],
    joint: [usize; 3],
    s: [f64; 3],
}

impl Worst {
    fn new() -> Self {
        Self { ratio: [0.0; 3], joint: [0; 3], s: [0.0; 3] }
    }

    #[inline]
    fn update(&mut self, k: usize, ratio: f64, joint: usize, s: f64) {
        if ratio > self.ratio[k] {
            self.ratio[k] = ratio;
            self.joint[k] = joint;
            self.s[k] = s;
        }
    }

    fn binding(&self) -> Binding {
        let caps = [1.0 / self.ratio[0], 1.0 / self.ratio[1].sqrt(), 1.0 / self.ratio[2].cbrt()];
        let k = (0..3).min_by(|&a, &b| caps[a].total_cmp(&caps[b])).unwrap_or(0);
        let kind = [Kind::Velocity, Kind::Acceleration, Kind::Jerk][k];
        Binding { sigma: caps[k], joint: self.joint[k], kind, s: self.s[k] }
    }
}

/// The path and everything planning needs to know about it.
pub(crate) struct Path<'a> {
    pub spline: &'a PathSpline,
    pub limits: &'a Limits,
    pub in_image: &'a [bool],
}

impl Path<'_> {
    /// Largest constant speed that segment `i` allows (no path acceleration or jerk there).
    pub fn segment_binding(&self, i: usize) -> Binding {
        let mut worst = Worst::new();
        for j in 0..self.spline.dofs() {
            let [d1, d2, d3] = self.spline.segment_peaks(i, j);
            worst.update(0, d1 * self.limits.inv_v[j], j, i as f64);
            worst.update(1, d2 * self.limits.inv_a[j], j, i as f64);
            worst.update(2, d3 * self.limits.inv_j[j], j, i as f64);
        }
        worst.binding()
    }

    /// Largest sigma at which `shape` (a profile for sigma = 1) starting at `p0` meets the
    /// limits, checked on a grid in time fine against both the ramps and the spline segments.
    fn shape_binding(&self, p0: f64, shape: &Profile, ws: &mut Derivatives) -> Binding {
        let lim = self.limits;
        let mut worst = Worst::new();
        let pieces = [
            (0.0, shape.ta, 0.5 * (shape.v0 + shape.vm), PER_RAMP),
            (shape.ta, shape.tp, shape.vm, PER_PLATEAU),
            (shape.ta + shape.tp, shape.tb, 0.5 * (shape.vm + shape.v1), PER_RAMP),
        ];
        for (t0, d, mean, least) in pieces {
            if d <= 0.0 {
                continue;
            }
            let n = ((d * mean * PER_FRAME).ceil() as usize).max(least);
            for k in 0..=n {
                let st = shape.at(t0 + d * k as f64 / n as f64);
                let s = p0 + st.s;
                self.spline.derivatives(s, ws);
                let (sd, sdd, sddd) = (st.sd, st.sdd, st.sddd);
                let (sd2, c) = (sd * sd, 3.0 * sd * sdd);
                for j in 0..self.spline.dofs() {
                    let (d1, d2, d3) = (ws.d1[j], ws.d2[j], ws.d3[j]);
                    worst.update(0, (d1 * sd).abs() * lim.inv_v[j], j, s);
                    worst.update(1, (d2 * sd2 + d1 * sdd).abs() * lim.inv_a[j], j, s);
                    worst.update(2, (d3 * sd2 * sd + d2 * c + d1 * sddd).abs() * lim.inv_j[j], j, s);
                }
            }
        }
        worst.binding()
    }

    /// Speed condition at a stretch end at parameter p.
    fn end_at(&self, p: f64) -> End {
        let last = self.in_image.len() - 1;
        let frame = if p <= 0.0 {
            0
        } else if p >= last as f64 {
            last
        } else {
            return End::Cruise;
        };
        if self.in_image[frame] { End::Open } else { End::Rest }
    }

    /// Whether any frame whose cell [f - 1/2, f + 1/2) overlaps (p0, p1) is an image frame.
    fn touches_image(&self, p0: f64, p1: f64) -> bool {
        let last = self.in_image.len() - 1;
        let lo = ((p0 + 0.5).floor().max(0.0) as usize).min(last);
        let hi = ((p1 - 0.5).ceil().max(0.0) as usize).min(last);
        self.in_image[lo..=hi].iter().any(|&b| b)
    }
}

/// Speed at a stretch end: at rest (program start or end), the image speed sigma, or free
/// (a path end inside the image, which starts or ends at the plateau speed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum End {
    Rest,
    Cruise,
    Open,
}

/// A span [p0, p1] of the path parameter where the speed follows a searched profile.
#[derive(Clone, Debug)]
pub(crate) struct Stretch {
    pub p0: f64,
    pub p1: f64,
    start: End,
    end: End,
    /// No image frame inside: the feed does not matter, the speed may exceed sigma.
    pub overscan_only: bool,
    /// How far to widen this stretch if its search fails (dynamic power).
    growth: f64,
    /// The profile found for sigma = 1, or the best sigma any tried shape allows.
    outcome: Option<Result<Profile, Binding>>,
}

impl Stretch {
    fn new(path: &Path, p0: f64, p1: f64, growth: f64) -> Self {
        let (p0, p1) = (p0.max(0.0), p1.min(path.spline.end()));
        Self {
            p0,
            p1,
            start: path.end_at(p0),
            end: path.end_at(p1),
            overscan_only: !path.touches_image(p0, p1),
            growth,
            outcome: None,
        }
    }

    /// The profile of depth d and ramp fraction r for sigma = 1; None where it never moves.
    fn shape(&self, d: f64, r: f64) -> Option<Profile> {
        let vm = 1.0 - d;
        let speed = |e: End| match e {
            End::Rest => 0.0,
            End::Cruise => 1.0,
            End::Open => vm,
        };
        let (v0, v1) = (speed(self.start), speed(self.end));
        let ra = if v0 != vm { r } else { 0.0 };
        let rb = if v1 != vm { r } else { 0.0 };
        let mean = 0.5 * ra * (v0 + vm) + (1.0 - ra - rb) * vm + 0.5 * rb * (vm + v1);
        if mean <= 0.0 {
            return None;
        }
        let tau = (self.p1 - self.p0) / mean;
        Some(Profile { v0, vm, v1, ta: ra * tau, tp: (1.0 - ra - rb) * tau, tb: rb * tau })
    }

    /// The fastest shape of the family that meets the limits at `sigma`, or the best sigma
    /// that any tried shape allows. The scan per ramp fraction goes from fast to slow and stops
    /// at the first passing depth, then bisects towards the last failing one; shapes slower
    /// than the best found so far are not tried.
    fn search(&self, path: &Path, sigma: f64) -> Result<Profile, Binding> {
        let mut ws = Derivatives::new(path.spline.dofs());
        let depths: Vec<f64> =
            if self.overscan_only { SPEEDUPS.iter().chain(&DEPTHS).copied().collect() } else { DEPTHS.to_vec() };
        let mut best: Option<Profile> = None;
        let mut fallback: Option<Binding> = None;
        let mut evaluate = |shape: &Profile| {
            let b = path.shape_binding(self.p0, shape, &mut ws);
            if fallback.is_none_or(|f| b.sigma > f.sigma) {
                fallback = Some(b);
            }
            b.sigma >= sigma
        };
        // A shape without ramps does not depend on r: evaluate it once.
        let mut flat: Option<bool> = None;
        for r in RAMPS {
            let mut failed: Option<f64> = None;
            for &d in &depths {
                let Some(shape) = self.shape(d, r) else { continue };
                if best.is_some_and(|b| shape.duration() >= b.duration()) {
                    break;
                }
                let passes = if shape.ta == 0.0 && shape.tb == 0.0 {
                    *flat.get_or_insert_with(|| evaluate(&shape))
                } else {
                    evaluate(&shape)
                };
                if !passes {
                    failed = Some(d);
                    continue;
                }
                let mut found = shape;
                if let Some(mut lo) = failed {
                    let mut hi = d;
                    for _ in 0..REFINE {
                        let mid = 0.5 * (lo + hi);
                        match self.shape(mid, r) {
                            Some(s) if evaluate(&s) => (hi, found) = (mid, s),
                            _ => lo = mid,
                        }
                    }
                }
                if best.is_none_or(|b| found.duration() < b.duration()) {
                    best = Some(found);
                }
                break;
            }
        }
        best.ok_or_else(|| fallback.expect("every stretch has a shape that moves"))
    }
}

/// A stretch whose every tried shape breaks a limit at the given sigma.
pub(crate) struct Short {
    pub binding: Binding,
    pub p0: f64,
    pub p1: f64,
}

/// Stretches (sorted, disjoint) with their profiles for sigma = 1, or the stretch that needs a
/// lower sigma. `caps` is the largest constant speed of each segment (infinite off the image).
pub(crate) fn plan(
    path: &Path,
    overscan: &[(f64, f64)],
    caps: &[f64],
    sigma: f64,
    dynamic: bool,
) -> Result<Vec<(Stretch, Profile)>, Short> {
    let mut stretches: Vec<Stretch> =
        overscan.iter().map(|&(p0, p1)| Stretch::new(path, p0, p1, FIRST_GROWTH)).collect();
    if dynamic {
        for (i, &cap) in caps.iter().enumerate() {
            if cap < sigma {
                let s = i as f64;
                stretches.push(Stretch::new(path, s - DIP_MARGIN, s + 1.0 + DIP_MARGIN, FIRST_GROWTH));
            }
        }
    }
    let mut stretches = merge(path, stretches);
    loop {
        stretches.par_iter_mut().filter(|st| st.outcome.is_none()).for_each(|st| {
            st.outcome = Some(st.search(path, sigma));
        });
        let short = |st: &Stretch| match st.outcome {
            Some(Err(b)) => Some(Short { binding: b, p0: st.p0, p1: st.p1 }),
            _ => None,
        };
        if !stretches.iter().any(|st| short(st).is_some()) {
            return Ok(stretches
                .into_iter()
                .map(|mut st| {
                    let Some(Ok(profile)) = st.outcome.take() else { unreachable!("every stretch is solved") };
                    (st, profile)
                })
                .collect());
        }
        if !dynamic {
            // Constant feed: the turnaround that allows the least sets sigma for the whole job.
            return Err(stretches
                .iter()
                .filter_map(short)
                .min_by(|a, b| a.binding.sigma.total_cmp(&b.binding.sigma))
                .expect("a short stretch exists"));
        }
        // Dynamic power: widen what failed, slowing the image next to it; only a stretch
        // already covering the whole path makes the whole job slower.
        for st in &mut stretches {
            if let Some(s) = short(st) {
                if st.p0 <= 0.0 && st.p1 >= path.spline.end() {
                    return Err(s);
                }
                *st = Stretch::new(path, st.p0 - st.growth, st.p1 + st.growth, 2.0 * st.growth);
            }
        }
        stretches = merge(path, stretches);
    }
}

/// Sorts stretches and joins overlapping ones; a joined stretch is searched afresh.
fn merge(path: &Path, mut stretches: Vec<Stretch>) -> Vec<Stretch> {
    stretches.sort_by(|a, b| a.p0.total_cmp(&b.p0));
    let mut out: Vec<Stretch> = Vec::with_capacity(stretches.len());
    for st in stretches {
        match out.last_mut() {
            Some(prev) if st.p0 < prev.p1 => {
                *prev = Stretch::new(path, prev.p0, prev.p1.max(st.p1), prev.growth.max(st.growth));
            }
            _ => out.push(st),
        }
    }
    out
}
