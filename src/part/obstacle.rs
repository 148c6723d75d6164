//! Objects in the cell that the arm must keep clear of: planes (the floor),
//! boxes (clamps, fixtures) in closed form, and meshes (the part, mesh
//! fixtures) through a distance field. Each answers how close a segment
//! comes: the capsule's axis against the object, before its radius.

use std::sync::Arc;

use nalgebra::{Isometry3, Point3, Unit, Vector3};

use super::DistanceField;

/// Iterations of the golden-section search along a segment (the CUDA
/// kernels run the same count).
pub const GOLDEN_ITERATIONS: usize = 48;

/// An object's geometry, in the world frame.
#[derive(Debug, Clone)]
pub enum Shape {
    /// The half-space below `normal . p = offset` is solid.
    Plane { normal: Unit<Vector3<f64>>, offset: f64 },
    /// A box of half-sides `half` centred at `pose`'s origin, along its axes.
    Box { pose: Isometry3<f64>, half: Vector3<f64> },
    /// A mesh's distance field, built in the mesh's frame, placed at `pose`.
    Field { pose: Isometry3<f64>, field: Arc<DistanceField> },
}

/// What an object is to the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The workpiece, which the tool head works at.
    Part,
    /// A clamp, fixture or other object of the cell.
    Fixture,
    /// What the robot stands on: its base and first link touch it by design.
    Floor,
}

/// A named object of the cell.
#[derive(Debug, Clone)]
pub struct Obstacle {
    pub name: String,
    pub shape: Shape,
    pub role: Role,
}

/// The closest approach of a segment a-b to an object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Approach {
    /// Signed distance from the segment's closest point to the object (negative inside), metres.
    pub value: f64,
    /// Where on the segment: a + s (b - a).
    pub s: f64,
    pub point: Point3<f64>,
    /// d value / d point at that point (world frame; unit length except in a field).
    pub gradient: Vector3<f64>,
}

impl Obstacle {
    /// At most how much [`Self::approach_below`]'s value changes per metre
    /// the segment's ends move (a field: its steepest slope between samples
    /// read at the same places, see [`Self::same_samples`]).
    pub fn steepest(&self) -> f64 {
        match self.shape {
            Shape::Field { .. } => super::STEEPEST,
            Shape::Plane { .. } | Shape::Box { .. } => 1.0,
        }
    }

    /// Whether segments of these lengths are read at the same fractions of
    /// their length (a field samples a segment by its length).
    pub fn same_samples(&self, length: f64, other: f64) -> bool {
        match &self.shape {
            Shape::Field { field, .. } => field.samples(length) == field.samples(other),
            Shape::Plane { .. } | Shape::Box { .. } => true,
        }
    }

    /// The closest approach where it comes below `threshold` (metres from
    /// the segment), else `None`; far objects cost next to nothing.
    pub fn approach_below(&self, a: &Point3<f64>, b: &Point3<f64>, threshold: f64) -> Option<Approach> {
        self.approach_from(a, b, threshold, 1.0)
    }

    /// [`Self::approach_below`], a field reading the fraction `first` of the
    /// segment first (see [`DistanceField::segment_min_from`]).
    pub fn approach_from(&self, a: &Point3<f64>, b: &Point3<f64>, threshold: f64, first: f64) -> Option<Approach> {
        let approach = match &self.shape {
            Shape::Plane { normal, offset } => {
                let (va, vb) = (normal.dot(&a.coords) - offset, normal.dot(&b.coords) - offset);
                let (s, point, value) = if vb < va { (1.0, *b, vb) } else { (0.0, *a, va) };
                Approach { value, s, point, gradient: normal.into_inner() }
            }
            Shape::Box { pose, half } => {
                let (la, lb) = (pose.inverse_transform_point(a), pose.inverse_transform_point(b));
                // The box's distance changes by at most a metre per metre.
                let reach = 0.5 * (lb - la).norm();
                if box_distance(&nalgebra::center(&la, &lb), half).0 - reach >= threshold {
                    return None;
                }
                let at = |s: f64| la + (lb - la) * s;
                let s = golden_min(0.0, 1.0, |s| box_distance(&at(s), half).0);
                let (value, gradient) = box_distance(&at(s), half);
                Approach { value, s, point: a + (b - a) * s, gradient: pose.rotation * gradient }
            }
            Shape::Field { pose, field } => {
                let (la, lb) = (pose.inverse_transform_point(a), pose.inverse_transform_point(b));
                let c = field.segment_min_from(&la, &lb, threshold, first)?;
                Approach { value: c.value, s: c.s, point: a + (b - a) * c.s, gradient: pose.rotation * c.gradient }
            }
        };
        (approach.value < threshold).then_some(approach)
    }
}

/// Signed distance from `p` to the box |x_i| <= half_i and its gradient.
pub fn box_distance(p: &Point3<f64>, half: &Vector3<f64>) -> (f64, Vector3<f64>) {
    let excess = p.coords.abs() - half;
    let outside = excess.map(|e| e.max(0.0));
    let norm = outside.norm();
    if norm > 0.0 {
        let g = Vector3::from_fn(|i, _| outside[i] * p[i].signum() / norm);
        (norm, g)
    } else {
        let i = excess.imax();
        let mut g = Vector3::zeros();
        g[i] = if p[i] < 0.0 { -1.0 } else { 1.0 };
        (excess[i], g)
    }
}

/// The minimiser of a unimodal `f` on [lo, hi] by a fixed number of
/// golden-section steps, or an end if that is lower.
pub fn golden_min(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> f64 {
    const INV_PHI: f64 = 0.618_033_988_749_894_9;
    let (mut lo, mut hi) = (lo, hi);
    let (start, end) = (lo, hi);
    let mut x1 = hi - INV_PHI * (hi - lo);
    let mut x2 = lo + INV_PHI * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..GOLDEN_ITERATIONS {
        if f1 <= f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - INV_PHI * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + INV_PHI * (hi - lo);
            f2 = f(x2);
        }
    }
    let mid = 0.5 * (lo + hi);
    let mut best = (mid, f(mid));
    for s in [start, end] {
        let v = f(s);
        if v < best.1 {
            best = (s, v);
        }
    }
    best.0
}

/// Closest points of segments p1-q1 and p2-q2: parameters (s, t) in [0, 1]
/// (Ericson, Real-Time Collision Detection, 5.1.9).
pub fn segment_segment(p1: &Point3<f64>, q1: &Point3<f64>, p2: &Point3<f64>, q2: &Point3<f64>) -> (f64, f64) {
    const EPS: f64 = 1e-18;
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.norm_squared(), d2.norm_squared(), d2.dot(&r));
    if a <= EPS && e <= EPS {
        return (0.0, 0.0);
    }
    if a <= EPS {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(&r);
    if e <= EPS {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let mut s = if denom > EPS * a * e { ((b * f - c * e) / denom).clamp(0.0, 1.0) } else { 0.0 };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_segment_matches_dense_sampling() {
        let mut uniform = crate::testing::uniform(7);
        let mut next = || uniform() - 0.5;
        for _ in 0..200 {
            let p: Vec<Point3<f64>> = (0..4).map(|_| Point3::new(next(), next(), next())).collect();
            let (s, t) = segment_segment(&p[0], &p[1], &p[2], &p[3]);
            let at = |a: &Point3<f64>, b: &Point3<f64>, u: f64| a + (b - a) * u;
            let best = (at(&p[0], &p[1], s) - at(&p[2], &p[3], t)).norm();
            let mut brute = f64::INFINITY;
            for i in 0..=200 {
                for j in 0..=200 {
                    let d = (at(&p[0], &p[1], i as f64 / 200.0) - at(&p[2], &p[3], j as f64 / 200.0)).norm();
                    brute = brute.min(d);
                }
            }
            assert!(best <= brute + 1e-12 && brute - best < 5e-3, "{best} against {brute}");
        }
    }

    #[test]
    fn a_segment_through_a_box_is_inside_by_its_deepest_point() {
        let obstacle = Obstacle {
            name: "clamp".into(),
            shape: Shape::Box { pose: Isometry3::translation(1.0, 0.0, 0.0), half: Vector3::new(0.1, 0.2, 0.3) },
            role: Role::Fixture,
        };
        let a =
            obstacle.approach_below(&Point3::new(1.0, -1.0, 0.0), &Point3::new(1.0, 1.0, 0.0), f64::INFINITY).unwrap();
        assert!((a.value + 0.1).abs() < 1e-9 && (a.gradient.x.abs() - 1.0).abs() < 1e-12, "{a:?}");
        let b =
            obstacle.approach_below(&Point3::new(1.5, -1.0, 0.0), &Point3::new(1.5, 1.0, 0.0), f64::INFINITY).unwrap();
        assert!((b.value - 0.4).abs() < 1e-9, "{b:?}");
    }
}
