//! Where the path speed may vary (stretches) and how it varies there.
//!
//! Between stretches the speed is the image speed sigma. A stretch covers an overscan run (a
//! turnaround, or the lead-in / lead-out from / to rest) and, with dynamic power, the image
//! spans that cannot hold sigma. A stretch that moves at both ends gets a speed curve in s
//! (`curve`): the time-optimal one under velocity and acceleration limits, smoothed, with the
//! acceleration scale searched until the full check (jerk included) passes. A stretch that
//! starts or ends at rest gets time-domain ramps (`profile`), searched over plateau speed,
//! ramp length and ramp shape. Every candidate is checked on a fine grid against all limits.

use rayon::prelude::*;

use super::curve::{self, Grid, SpeedCurve};
use super::profile::{Profile, State};
use super::spline::{Derivatives, PathSpline};

/// Fraction of each limit that planning uses: the margin covers the sampling of the checks.
pub(crate) const SAFETY: f64 = 0.98;

/// Fastest path speed in overscan, in multiples of sigma (a sanity cap where joints barely move).
const SPEEDUP: f64 = 8.0;
/// Knot spacings (frames) tried for speed curves: wider is smoother, so gentler in jerk.
const KNOTS: [f64; 5] = [0.25, 0.5, 1.0, 2.0, 4.0];
/// Bisection steps on the acceleration scale of a speed curve.
const KAPPA_STEPS: usize = 6;
/// Ramp fractions tried (each ramp's share of the stretch's time).
const RAMPS: [f64; 5] = [0.5, 0.35, 0.25, 0.15, 0.08];
/// Rise fractions tried (share of a ramp over which its acceleration rises, and falls).
const RISES: [f64; 3] = [0.5, 0.2, 0.08];
/// Plateau depths d (vm = sigma (1 - d)) tried in order, fastest first: speed-ups (d < 0) are
/// only tried in stretches clear of the image, where the feed does not matter.
const SPEEDUPS: [f64; 10] = [1.0 - SPEEDUP, -5.0, -3.5, -2.5, -1.75, -1.25, -0.85, -0.5, -0.25, -0.1];
const DEPTHS: [f64; 12] = [0.0, 0.05, 0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.85, 0.92, 0.96, 0.99];
/// Bisection steps between the last failing and the first passing depth.
const REFINE: usize = 7;
/// The coarse family evaluated in full when nothing passes, for a valid motion at some sigma.
const COARSE_DEPTHS: [f64; 5] = [0.0, 0.3, 0.6, 0.85, 0.96];
const COARSE_RAMPS: [f64; 3] = [0.5, 0.25, 0.1];
const COARSE_RISES: [f64; 2] = [0.5, 0.2];
/// Bisection steps on sigma for a stretch that cannot take the sigma asked.
const SIGMA_STEPS: usize = 8;
/// Check points per frame covered, and at least this many per rise or fall of a ramp's
/// acceleration and per stretch of constant acceleration.
const PER_FRAME: f64 = 6.0;
const PER_CORNER: usize = 12;
const PER_FLAT: usize = 8;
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

/// How the path speed varies over a stretch, for sigma = 1.
#[derive(Clone, Debug)]
pub(crate) enum Motion {
    Ramps(Profile),
    Curve(SpeedCurve),
}

impl Motion {
    pub fn duration(&self) -> f64 {
        match self {
            Motion::Ramps(p) => p.duration(),
            Motion::Curve(c) => c.duration(),
        }
    }

    #[inline]
    pub fn at(&self, t: f64) -> State {
        match self {
            Motion::Ramps(p) => p.at(t),
            Motion::Curve(c) => c.at(t),
        }
    }

    pub fn scaled(&self, k: f64) -> Self {
        match self {
            Motion::Ramps(p) => Motion::Ramps(p.scaled(k)),
            Motion::Curve(c) => Motion::Curve(c.scaled(k)),
        }
    }

    /// Check points, both ends included, each with how far along it is (the fraction that
    /// `near` takes): a grid in time fine against the ramps' corners and the spline segments,
    /// or a grid in s for a curve.
    fn grid(&self) -> Box<dyn Iterator<Item = (f64, State)> + '_> {
        match self {
            Motion::Curve(c) => {
                let length = c.length();
                Box::new(c.grid(PER_FRAME).map(move |s| (s / length, c.at_s(s))))
            }
            Motion::Ramps(p) => {
                // Rise, hold and fall of each ramp, and the plateau: (start, duration, top speed, least points).
                let ramp = |t0: f64, d: f64, top: f64| {
                    let (t1, t2) = (p.rise * d, (1.0 - p.rise) * d);
                    [(t0, t1, top, PER_CORNER), (t0 + t1, t2 - t1, top, PER_FLAT), (t0 + t2, d - t2, top, PER_CORNER)]
                };
                let a = ramp(0.0, p.ta, p.v0.max(p.vm));
                let b = ramp(p.ta + p.tp, p.tb, p.vm.max(p.v1));
                let pieces: Vec<_> = a.into_iter().chain([(p.ta, p.tp, p.vm, PER_FLAT)]).chain(b).collect();
                let duration = p.duration();
                Box::new(pieces.into_iter().filter(|piece| piece.1 > 0.0).flat_map(move |(t0, d, top, least)| {
                    let n = ((d * top * PER_FRAME).ceil() as usize).max(least);
                    (0..=n).map(move |k| {
                        let t = t0 + d * k as f64 / n as f64;
                        (t / duration, p.at(t))
                    })
                }))
            }
        }
    }

    /// The state a fraction `f` of the way along: of the time for ramps, of s for a curve.
    fn near(&self, f: f64) -> State {
        match self {
            Motion::Ramps(p) => p.at(f * p.duration()),
            Motion::Curve(c) => c.at_s(f * c.length()),
        }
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

    /// Joint velocity, acceleration and jerk over limit at path state `st` of a stretch at p0:
    /// qdot = q' sd, qddot = q'' sd^2 + q' sdd, qdddot = q''' sd^3 + 3 q'' sd sdd + q' sddd.
    #[inline]
    fn rates(&self, p0: f64, st: &State, ws: &mut Derivatives, worst: &mut Worst) {
        let lim = self.limits;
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

    /// Largest sigma at which `motion` (for sigma = 1) starting at `p0` meets the limits at
    /// every check point. With `target`, gives up (None) as soon as a point fails at that
    /// sigma, trying first the point `hint` of the way along, where the last candidate failed
    /// (candidates are tried in sequence and tend to fail at the same place).
    fn binding(
        &self,
        p0: f64,
        motion: &Motion,
        target: Option<f64>,
        hint: &mut f64,
        ws: &mut Derivatives,
    ) -> Option<Binding> {
        let stop = target.map_or([f64::INFINITY; 3], |s| [1.0 / s, 1.0 / (s * s), 1.0 / (s * s * s)]);
        let fails = |w: &Worst| (0..3).any(|k| w.ratio[k] > stop[k]);
        let mut worst = Worst::new();
        if target.is_some() {
            let mut probe = Worst::new();
            self.rates(p0, &motion.near(*hint), ws, &mut probe);
            if fails(&probe) {
                return None;
            }
        }
        for (along, st) in motion.grid() {
            self.rates(p0, &st, ws, &mut worst);
            if target.is_some() && fails(&worst) {
                *hint = along;
                return None;
            }
        }
        Some(worst.binding())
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
/// (a path end inside the image, which starts or ends at whatever speed the stretch has there).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum End {
    Rest,
    Cruise,
    Open,
}

/// What a stretch's search gave: a motion meeting the limits at the sigma asked, or a motion
/// meeting them at the lower sigma of its binding.
type Outcome = Result<Motion, (Motion, Binding)>;

/// A span [p0, p1] of the path parameter where the speed follows a searched motion.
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
    outcome: Option<Outcome>,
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

    fn length(&self) -> f64 {
        self.p1 - self.p0
    }

    /// The ramps of depth d, ramp fraction r and rise fraction `rise` for sigma = 1; None
    /// where they never move.
    fn shape(&self, d: f64, r: f64, rise: f64) -> Option<Profile> {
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
        let tau = self.length() / mean;
        Some(Profile { v0, vm, v1, ta: ra * tau, tp: (1.0 - ra - rb) * tau, tb: rb * tau, rise })
    }

    /// The fastest motion found that meets the limits at `sigma`, for sigma = 1.
    fn find(&self, path: &Path, sigma: f64) -> Option<Motion> {
        if self.start == End::Rest || self.end == End::Rest {
            self.find_ramps(path, sigma).map(Motion::Ramps)
        } else {
            self.find_curve(path, sigma).map(Motion::Curve)
        }
    }

    /// Ramps: the scan per ramp and rise fraction goes from fast to slow and stops at the
    /// first passing depth, then bisects towards the last failing one; shapes no faster than
    /// the best found so far are not tried.
    fn find_ramps(&self, path: &Path, sigma: f64) -> Option<Profile> {
        let mut ws = Derivatives::new(path.spline.dofs());
        let mut hint = 0.5;
        let depths: Vec<f64> =
            if self.overscan_only { SPEEDUPS.iter().chain(&DEPTHS).copied().collect() } else { DEPTHS.to_vec() };
        let mut passes =
            |p: &Profile| path.binding(self.p0, &Motion::Ramps(*p), Some(sigma), &mut hint, &mut ws).is_some();
        let mut best: Option<Profile> = None;
        for (r, rise) in RAMPS.into_iter().flat_map(|r| RISES.map(|rise| (r, rise))) {
            let mut failed: Option<f64> = None;
            for &d in &depths {
                let Some(shape) = self.shape(d, r, rise) else { continue };
                if best.is_some_and(|b| shape.duration() >= b.duration()) {
                    break;
                }
                if !passes(&shape) {
                    failed = Some(d);
                    continue;
                }
                let mut found = shape;
                if let Some(mut lo) = failed {
                    let mut hi = d;
                    for _ in 0..REFINE {
                        let mid = 0.5 * (lo + hi);
                        match self.shape(mid, r, rise) {
                            Some(s) if passes(&s) => (hi, found) = (mid, s),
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
        best
    }

    /// Speed curve: per knot spacing, finest first, the time-optimal curve at full limits if it
    /// passes, else the limit scale bisected between too small (no curve) and failing; the
    /// quickest passing curve wins.
    fn find_curve(&self, path: &Path, sigma: f64) -> Option<SpeedCurve> {
        let mut ws = Derivatives::new(path.spline.dofs());
        let mut hint = 0.5;
        let pin = |e: End| (e == End::Cruise).then_some(sigma * sigma);
        let (start, end) = (pin(self.start), pin(self.end));
        // Speed may exceed sigma only in a stretch clear of the image.
        let cap = if self.overscan_only { (SPEEDUP * sigma).powi(2) } else { sigma * sigma };
        let grid = Grid::new(path.spline, self.p0, self.length());
        let lim = path.limits;
        let mut best: Option<SpeedCurve> = None;
        for spacing in KNOTS {
            // None: no curve at this scale; Some(None): a curve that fails the check.
            let mut attempt = |kappa: f64| {
                let c = curve::optimal(&grid, &lim.inv_v, &lim.inv_a, cap, kappa, start, end, spacing)?;
                let unit = Motion::Curve(c.scaled(1.0 / sigma));
                let ok = path.binding(self.p0, &unit, Some(sigma), &mut hint, &mut ws).is_some();
                let Motion::Curve(unit) = unit else { unreachable!("built as a curve") };
                Some(ok.then_some(unit))
            };
            let Some(mut found) = attempt(1.0) else { continue };
            // The optimum itself passes: wider knots would only hold sigma longer at the ends.
            let optimum = found.is_some();
            if !optimum {
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..KAPPA_STEPS {
                    let mid = 0.5 * (lo + hi);
                    match attempt(mid) {
                        Some(None) => hi = mid,
                        Some(Some(c)) => {
                            found = Some(c);
                            lo = mid;
                        }
                        None => lo = mid,
                    }
                }
            }
            if let Some(c) = found.filter(|c| best.as_ref().is_none_or(|b| c.duration() < b.duration())) {
                best = Some(c);
            }
            if optimum {
                break;
            }
        }
        best
    }

    /// A motion for `sigma`, or else one for the highest sigma found below it: from the best
    /// of the coarse ramp family (which always moves), bisecting sigma with the full search.
    fn search(&self, path: &Path, sigma: f64) -> Outcome {
        if let Some(m) = self.find(path, sigma) {
            return Ok(m);
        }
        let mut ws = Derivatives::new(path.spline.dofs());
        let mut hint = 0.5;
        let mut best: Option<(Motion, Binding)> = None;
        for r in COARSE_RAMPS {
            for rise in COARSE_RISES {
                for d in COARSE_DEPTHS {
                    let Some(m) = self.shape(d, r, rise).map(Motion::Ramps) else { continue };
                    let Some(b) = path.binding(self.p0, &m, None, &mut hint, &mut ws) else { continue };
                    if best.as_ref().is_none_or(|(_, f)| b.sigma > f.sigma) {
                        best = Some((m, b));
                    }
                }
            }
        }
        let (mut motion, b) = best.expect("the coarse family has motions that move");
        let (mut lo, mut hi) = (b.sigma.min(sigma), sigma);
        for _ in 0..SIGMA_STEPS {
            let mid = 0.5 * (lo + hi);
            match self.find(path, mid) {
                Some(m) => (lo, motion) = (mid, m),
                None => hi = mid,
            }
        }
        let b = path.binding(self.p0, &motion, None, &mut hint, &mut ws).expect("a full check always binds");
        // A motion found at a lower sigma can, rarely, also pass at the sigma asked.
        if b.sigma >= sigma { Ok(motion) } else { Err((motion, b)) }
    }
}

/// A stretch that could not take the sigma asked: the best sigma it allows, and where.
pub(crate) struct Short {
    pub binding: Binding,
    pub p0: f64,
    pub p1: f64,
}

pub(crate) struct Planned {
    /// The image speed, lowered from the one asked if `short` says so.
    pub sigma: f64,
    /// Sorted, disjoint, each with its motion for sigma = 1.
    pub stretches: Vec<(Stretch, Motion)>,
    pub short: Option<Short>,
}

/// Plans the stretches at image speed `sigma`. `caps` is the largest constant speed of each
/// segment (infinite off the image). With constant feed, the stretch that allows the least
/// lowers sigma for the whole job; with dynamic power, failing stretches widen into the image
/// (slowing it there) and only a stretch covering the whole path lowers sigma.
pub(crate) fn plan(path: &Path, overscan: &[(f64, f64)], caps: &[f64], sigma: f64, dynamic: bool) -> Planned {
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
    let short = |st: &Stretch| match &st.outcome {
        Some(Err((_, b))) => Some(Short { binding: *b, p0: st.p0, p1: st.p1 }),
        _ => None,
    };
    loop {
        stretches.par_iter_mut().filter(|st| st.outcome.is_none()).for_each(|st| {
            st.outcome = Some(st.search(path, sigma));
        });
        if stretches.iter().all(|st| short(st).is_none()) {
            return Planned { sigma, stretches: motions(stretches), short: None };
        }
        if !dynamic {
            break;
        }
        let mut grown = Vec::with_capacity(stretches.len());
        for st in stretches {
            match short(&st) {
                Some(s) if st.p0 <= 0.0 && st.p1 >= path.spline.end() => {
                    return Planned { sigma: s.binding.sigma, stretches: motions(vec![st]), short: Some(s) };
                }
                Some(_) => grown.push(Stretch::new(path, st.p0 - st.growth, st.p1 + st.growth, 2.0 * st.growth)),
                None => grown.push(st),
            }
        }
        stretches = merge(path, grown);
    }
    // Constant feed: every stretch keeps a motion valid at the new sigma, found afresh or the
    // one it has (valid at any lower sigma: its rates scale by sigma, sigma^2, sigma^3).
    let s = stretches
        .iter()
        .filter_map(short)
        .min_by(|a, b| a.binding.sigma.total_cmp(&b.binding.sigma))
        .expect("a short stretch exists");
    let sigma = s.binding.sigma;
    stretches.par_iter_mut().for_each(|st| {
        if let Some(m) = st.find(path, sigma) {
            st.outcome = Some(Ok(m));
        }
    });
    Planned { sigma, stretches: motions(stretches), short: Some(s) }
}

/// Each stretch with its motion (that of its outcome, passing or not).
fn motions(stretches: Vec<Stretch>) -> Vec<(Stretch, Motion)> {
    stretches
        .into_iter()
        .map(|mut st| {
            let m = match st.outcome.take() {
                Some(Ok(m)) | Some(Err((m, _))) => m,
                None => unreachable!("every stretch is searched"),
            };
            (st, m)
        })
        .collect()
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
