//! Collision clearance as per-frame residuals: every capsule of the arm
//! against every object of the cell and against the arm's other capsules,
//! through the C1 hinge w h(d; m). The witness points are held for the
//! Jacobian, so each row touches one frame and the band keeps its shape.

use nalgebra::{Point3, SMatrix};

use super::clearance_memo::{MEMO_RESERVE, Memo};
use super::clearance_track::{PairTrack, TRACK_RESERVE, TRACK_TOLERANCE};
use crate::part::{Obstacle, Role, segment_segment};
use crate::robot::{Body, BodyFrames, Capsule};

/// Capsules a body may have: the per-frame work is on the stack.
pub const MAX_CAPSULES: usize = 48;

/// How close each kind of pair may come before it costs, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margins {
    pub own: f64,
    pub world: f64,
    /// The tool head against the part.
    pub tool: f64,
}

/// What a capsule is checked against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Other {
    Capsule(usize),
    Obstacle(usize),
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    pub capsule: usize,
    pub other: Other,
    pub margin: f64,
}

/// One pair's clearance at one configuration, with its gradient in q.
#[derive(Debug, Clone, Copy)]
pub struct PairState<const N: usize> {
    pub pair: usize,
    /// Surface-to-surface distance, metres (negative: overlap).
    pub clearance: f64,
    pub gradient: SMatrix<f64, 1, N>,
}

/// Where a pair comes closest: on an object (point on the capsule's axis,
/// the object's distance gradient there) or between two capsules' axes.
enum Witness {
    /// The point, the gradient there, and where along the axis it is (a + s (b - a)).
    Object(Point3<f64>, nalgebra::Vector3<f64>, f64),
    Capsules(Point3<f64>, Point3<f64>, usize),
}

/// The clearance objective and the geometry it checks. What it learns of
/// frames (the memo) is for this geometry: a clone starts afresh, so change
/// the geometry only on a clone.
#[derive(Debug, Clone)]
pub struct Clearance {
    pub capsules: Vec<Capsule>,
    pub obstacles: Vec<Obstacle>,
    pub pairs: Vec<Pair>,
    pub weight: f64,
    memo: Memo,
}

/// The hinge h(d; m): 0 beyond the margin, quadratic inside it, linear
/// through contact; and its slope.
pub fn hinge(d: f64, m: f64) -> (f64, f64) {
    if d >= m {
        (0.0, 0.0)
    } else if d >= 0.0 {
        ((d - m) * (d - m) / (2.0 * m), (d - m) / m)
    } else {
        (0.5 * m - d, -1.0)
    }
}

/// Why a clearance objective cannot be built.
#[derive(Debug, thiserror::Error)]
#[error("the robot has {found} collision capsules; engrave checks at most {max} (merge small ones in [[collision.capsule]])", max = MAX_CAPSULES)]
pub struct TooManyCapsules {
    pub found: usize,
}

impl Clearance {
    /// Every capsule against every object (the floor from the second moving
    /// link on), and the body's self pairs not `disabled`.
    pub fn new(
        body: &Body,
        obstacles: Vec<Obstacle>,
        disabled: &[(String, String)],
        margins: Margins,
        weight: f64,
    ) -> Result<Self, TooManyCapsules> {
        if body.capsules.len() > MAX_CAPSULES {
            return Err(TooManyCapsules { found: body.capsules.len() });
        }
        let mut pairs = Vec::new();
        for (c, capsule) in body.capsules.iter().enumerate() {
            for (o, obstacle) in obstacles.iter().enumerate() {
                let margin = match obstacle.role {
                    Role::Floor if capsule.frame < 2 => continue,
                    Role::Part if capsule.tool => margins.tool,
                    _ => margins.world,
                };
                pairs.push(Pair { capsule: c, other: Other::Obstacle(o), margin });
            }
        }
        for (a, b) in body.self_pairs(disabled) {
            pairs.push(Pair { capsule: a, other: Other::Capsule(b), margin: margins.own });
        }
        Ok(Self { capsules: body.capsules.clone(), obstacles, pairs, weight, memo: Memo::new(body.levers.clone()) })
    }

    /// The same geometry at another weight.
    pub fn with_weight(&self, weight: f64) -> Self {
        Self { weight, ..self.clone() }
    }

    /// The same geometry checking only `keep` of its pairs.
    pub fn with_pairs(&self, weight: f64, keep: impl Fn(&Pair) -> bool) -> Self {
        let pairs = self.pairs.iter().copied().filter(|p| keep(p)).collect();
        Self { weight, pairs, ..self.clone() }
    }

    /// True where frame `index` surely costs nothing at `q` (all its hinges
    /// are zero), as learnt from earlier evaluations of the frame.
    pub fn surely_clear(&self, index: usize, q: &[f64]) -> bool {
        self.memo.clear(index, q)
    }

    /// Learns frame `index`'s slack at `q` (of `frames` in all), as
    /// [`Self::cost`] or [`Self::add_system`] returned it.
    pub fn note(&self, index: usize, frames: usize, q: &[f64], slack: f64) {
        self.memo.note(index, frames, q, slack);
    }

    /// "fr3_link6 vs fixture 'clamp'".
    pub fn pair_name(&self, pair: usize) -> String {
        let p = self.pairs[pair];
        let first = &self.capsules[p.capsule].link;
        match p.other {
            Other::Capsule(b) => format!("{first} vs {}", self.capsules[b].link),
            Other::Obstacle(o) => {
                let obstacle = &self.obstacles[o];
                match obstacle.role {
                    Role::Part => format!("{first} vs the part"),
                    Role::Floor => format!("{first} vs the floor"),
                    Role::Fixture => format!("{first} vs fixture '{}'", obstacle.name),
                }
            }
        }
    }

    /// Visits every pair whose clearance is below `cutoff(pair)`, with its
    /// exact clearance and, with `GRADIENT`, its gradient (else zero); pairs
    /// surely beyond are skipped at the cost of a bound.
    pub fn visit<const N: usize, const GRADIENT: bool>(
        &self,
        body: &BodyFrames<N>,
        cutoff: impl Fn(&Pair) -> f64,
        f: impl FnMut(PairState<N>),
    ) {
        self.visit_tracked::<N, GRADIENT>(body, cutoff, None, f);
    }

    /// [`Self::visit`] of the next configuration of a pass, skipping the
    /// pairs that `track` (what the last one left) bounds above their cutoff.
    pub fn visit_tracked<const N: usize, const GRADIENT: bool>(
        &self,
        body: &BodyFrames<N>,
        cutoff: impl Fn(&Pair) -> f64,
        mut track: Option<&mut PairTrack>,
        mut f: impl FnMut(PairState<N>),
    ) {
        let mut ends = [(Point3::origin(), Point3::origin()); MAX_CAPSULES];
        // Each capsule's bounding sphere: centre and radius.
        let mut spheres = [(Point3::origin(), 0.0); MAX_CAPSULES];
        for ((end, sphere), c) in ends.iter_mut().zip(spheres.iter_mut()).zip(&self.capsules) {
            *end = (body.point(c.frame, &c.a), body.point(c.frame, &c.b));
            *sphere = (nalgebra::center(&end.0, &end.1), 0.5 * (end.1 - end.0).norm() + c.radius);
        }
        for (index, pair) in self.pairs.iter().enumerate() {
            let capsule = &self.capsules[pair.capsule];
            let (a, b) = ends[pair.capsule];
            let limit = cutoff(pair);
            if let Some(t) = track.as_deref_mut().filter(|t| t.started) {
                let moved = t.moved(pair.capsule, &ends[pair.capsule]);
                let change = match pair.other {
                    Other::Capsule(j) => Some(moved + t.moved(j, &ends[j])),
                    Other::Obstacle(o) => {
                        let obstacle = &self.obstacles[o];
                        let (now, before) = ((b - a).norm(), (t.ends[pair.capsule].1 - t.ends[pair.capsule].0).norm());
                        obstacle.same_samples(now, before).then(|| obstacle.steepest() * moved)
                    }
                };
                if let Some(bound) = change.map(|c| t.bound[index] - c - TRACK_TOLERANCE).filter(|&b| b >= limit) {
                    t.bound[index] = bound;
                    continue;
                }
            }
            // A pass resolves pairs a little beyond the limit, so that their bounds last.
            let query = if track.is_some() { limit + TRACK_RESERVE } else { limit };
            let found = match pair.other {
                Other::Obstacle(o) => self.obstacles[o]
                    .approach_from(&a, &b, query + capsule.radius, track.as_ref().map_or(1.0, |t| t.first[index]))
                    .map(|approach| {
                        (
                            approach.value - capsule.radius,
                            Witness::Object(approach.point, approach.gradient, approach.s),
                        )
                    }),
                Other::Capsule(j) => {
                    let other = &self.capsules[j];
                    let (c, d) = ends[j];
                    let ((ca, ra), (cb, rb)) = (spheres[pair.capsule], spheres[j]);
                    let reach = ra + rb + query;
                    (reach <= 0.0 || (ca - cb).norm_squared() < reach * reach).then(|| {
                        let (s, t) = segment_segment(&a, &b, &c, &d);
                        let (p, q) = (a + (b - a) * s, c + (d - c) * t);
                        let distance = (p - q).norm();
                        (distance - capsule.radius - other.radius, Witness::Capsules(p, q, j))
                    })
                }
            };
            // Skipped or computed at or above the query: the query bounds it.
            let found = found.filter(|(clearance, _)| *clearance < query);
            if let Some(t) = track.as_deref_mut() {
                t.bound[index] = found.as_ref().map_or(query, |(clearance, _)| *clearance);
                if let Some((_, Witness::Object(_, _, s))) = found {
                    t.first[index] = s;
                }
            }
            let Some((clearance, witness)) = found.filter(|(clearance, _)| *clearance < limit) else {
                continue;
            };
            let gradient = if !GRADIENT {
                SMatrix::zeros()
            } else {
                match witness {
                    Witness::Object(point, gradient, _) => {
                        gradient.transpose() * body.point_jacobian(capsule.frame, &point)
                    }
                    Witness::Capsules(p, q, j) => {
                        let gap = p - q;
                        let distance = gap.norm();
                        // Coincident axes have no direction: any unit vector is a subgradient.
                        let n = if distance > 1e-12 { gap / distance } else { nalgebra::Vector3::z() };
                        let jac =
                            body.point_jacobian(capsule.frame, &p) - body.point_jacobian(self.capsules[j].frame, &q);
                        n.transpose() * jac
                    }
                }
            };
            f(PairState { pair: index, clearance, gradient });
        }
        if let Some(t) = track {
            t.ends[..self.capsules.len()].copy_from_slice(&ends[..self.capsules.len()]);
            t.started = true;
        }
    }

    /// Calls `f(value, slope, gradient)` of the hinge for every pair inside
    /// its margin; returns the slack, how far beyond its margin the closest
    /// other pair is (at most `MEMO_RESERVE`).
    fn inside<const N: usize, const GRADIENT: bool>(
        &self,
        body: &BodyFrames<N>,
        mut f: impl FnMut(f64, f64, SMatrix<f64, 1, N>),
    ) -> f64 {
        let mut slack = MEMO_RESERVE;
        self.visit::<N, GRADIENT>(
            body,
            |p| p.margin + MEMO_RESERVE,
            |s| {
                let margin = self.pairs[s.pair].margin;
                if s.clearance < margin {
                    let (value, slope) = hinge(s.clearance, margin);
                    f(value, slope, s.gradient);
                }
                slack = slack.min(s.clearance - margin);
            },
        );
        slack
    }

    /// Cost 1/2 sum (w h)^2 of one configuration, and its slack.
    pub fn cost<const N: usize>(&self, body: &BodyFrames<N>) -> (f64, f64) {
        let mut cost = 0.0;
        let w2 = self.weight * self.weight;
        let slack = self.inside::<N, false>(body, |h, _, _| cost += 0.5 * w2 * h * h);
        (cost, slack)
    }

    /// Adds the Gauss-Newton block and gradient of one configuration;
    /// returns its slack.
    pub fn add_system<const N: usize>(
        &self,
        body: &BodyFrames<N>,
        h: &mut SMatrix<f64, N, N>,
        grad: &mut SMatrix<f64, N, 1>,
    ) -> f64 {
        let w2 = self.weight * self.weight;
        self.inside::<N, true>(body, |value, slope, gradient| {
            let row = gradient * slope;
            *h += row.transpose() * row * w2;
            *grad += row.transpose() * (w2 * value);
        })
    }

    /// Every pair's residual w h(d; m) and its Jacobian row, in pair order
    /// (for diagnostics and finite-difference checks).
    pub fn residuals<const N: usize>(&self, body: &BodyFrames<N>) -> Vec<(f64, SMatrix<f64, 1, N>)> {
        let mut out = vec![(0.0, SMatrix::zeros()); self.pairs.len()];
        self.visit::<N, true>(
            body,
            |_| f64::INFINITY,
            |s| {
                let (value, slope) = hinge(s.clearance, self.pairs[s.pair].margin);
                out[s.pair] = (self.weight * value, s.gradient * (self.weight * slope));
            },
        );
        out
    }

    /// A tool capsule against the part: the pair that works at close range.
    pub fn works_at_part(&self, pair: &Pair) -> bool {
        matches!(pair.other, Other::Obstacle(o) if self.obstacles[o].role == Role::Part)
            && self.capsules[pair.capsule].tool
    }
}
