//! Collision clearance as per-frame residuals: every capsule of the arm
//! against every object of the cell and against the arm's other capsules,
//! through the C1 hinge w h(d; m). The witness points are held for the
//! Jacobian, so each row touches one frame and the band keeps its shape.

use nalgebra::{Point3, SMatrix};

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

/// The clearance objective and the geometry it checks.
#[derive(Debug, Clone)]
pub struct Clearance {
    pub capsules: Vec<Capsule>,
    pub obstacles: Vec<Obstacle>,
    pub pairs: Vec<Pair>,
    pub weight: f64,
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
        Ok(Self { capsules: body.capsules.clone(), obstacles, pairs, weight })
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

    /// Visits every pair whose clearance may be below `cutoff(pair)`, with
    /// its exact clearance and gradient; pairs surely beyond are skipped.
    pub fn visit<const N: usize>(
        &self,
        body: &BodyFrames<N>,
        cutoff: impl Fn(&Pair) -> f64,
        mut f: impl FnMut(PairState<N>),
    ) {
        let mut ends = [(Point3::origin(), Point3::origin()); MAX_CAPSULES];
        for (end, c) in ends.iter_mut().zip(&self.capsules) {
            *end = (body.point(c.frame, &c.a), body.point(c.frame, &c.b));
        }
        for (index, pair) in self.pairs.iter().enumerate() {
            let capsule = &self.capsules[pair.capsule];
            let (a, b) = ends[pair.capsule];
            let limit = cutoff(pair);
            let (mid, half) = (nalgebra::center(&a, &b), 0.5 * (b - a).norm());
            let state = match pair.other {
                Other::Obstacle(o) => {
                    let obstacle = &self.obstacles[o];
                    if obstacle.lower_bound(&mid, half) - capsule.radius >= limit {
                        continue;
                    }
                    let approach = obstacle.approach(&a, &b);
                    let jac = body.point_jacobian(capsule.frame, &approach.point);
                    PairState {
                        pair: index,
                        clearance: approach.value - capsule.radius,
                        gradient: approach.gradient.transpose() * jac,
                    }
                }
                Other::Capsule(j) => {
                    let other = &self.capsules[j];
                    let (c, d) = ends[j];
                    let reach = half + 0.5 * (d - c).norm() + capsule.radius + other.radius;
                    if (nalgebra::center(&c, &d) - mid).norm() - reach >= limit {
                        continue;
                    }
                    let (s, t) = segment_segment(&a, &b, &c, &d);
                    let (p, q) = (a + (b - a) * s, c + (d - c) * t);
                    let gap = p - q;
                    let distance = gap.norm();
                    // Coincident axes have no direction: any unit vector is a subgradient.
                    let n = if distance > 1e-12 { gap / distance } else { nalgebra::Vector3::z() };
                    let jac = body.point_jacobian(capsule.frame, &p) - body.point_jacobian(other.frame, &q);
                    PairState {
                        pair: index,
                        clearance: distance - capsule.radius - other.radius,
                        gradient: n.transpose() * jac,
                    }
                }
            };
            if state.clearance < limit {
                f(state);
            }
        }
    }

    /// Cost 1/2 sum (w h)^2 of one configuration.
    pub fn cost<const N: usize>(&self, body: &BodyFrames<N>) -> f64 {
        let mut cost = 0.0;
        self.visit(body, |p| p.margin, |s| {
            let h = hinge(s.clearance, self.pairs[s.pair].margin).0;
            cost += 0.5 * self.weight * self.weight * h * h;
        });
        cost
    }

    /// Adds the Gauss-Newton block and gradient of one configuration.
    pub fn add_system<const N: usize>(
        &self,
        body: &BodyFrames<N>,
        h: &mut SMatrix<f64, N, N>,
        grad: &mut SMatrix<f64, N, 1>,
    ) {
        let w2 = self.weight * self.weight;
        self.visit(body, |p| p.margin, |s| {
            let (value, slope) = hinge(s.clearance, self.pairs[s.pair].margin);
            let row = s.gradient * slope;
            *h += row.transpose() * row * w2;
            *grad += row.transpose() * (w2 * value);
        });
    }

    /// Every pair's residual w h(d; m) and its Jacobian row, in pair order
    /// (for diagnostics and finite-difference checks).
    pub fn residuals<const N: usize>(&self, body: &BodyFrames<N>) -> Vec<(f64, SMatrix<f64, 1, N>)> {
        let mut out = vec![(0.0, SMatrix::zeros()); self.pairs.len()];
        self.visit(body, |_| f64::INFINITY, |s| {
            let (value, slope) = hinge(s.clearance, self.pairs[s.pair].margin);
            out[s.pair] = (self.weight * value, s.gradient * (self.weight * slope));
        });
        out
    }

    /// The smallest clearance of one configuration and its pair, where it
    /// is below `cap` (else `cap` and no pair).
    pub fn closest<const N: usize>(&self, body: &BodyFrames<N>, cap: f64) -> (f64, Option<usize>) {
        let (best, pair) = (std::cell::Cell::new(cap), std::cell::Cell::new(None));
        self.visit(body, |_| best.get(), |s| {
            if s.clearance < best.get() {
                best.set(s.clearance);
                pair.set(Some(s.pair));
            }
        });
        (best.get(), pair.get())
    }
}
