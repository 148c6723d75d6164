//! A necessary condition for reachability, checked on every target before
//! any solve: the tool cannot be farther from the shoulder than the sum of
//! the link lengths beyond it.

use nalgebra::{Point3, Vector3};

use super::{Chain, JointKind};

/// Reach sphere of a chain.
#[derive(Debug, Clone, Copy)]
pub struct Reach {
    /// The first joint origin that no joint motion moves (the shoulder).
    pub shoulder: Point3<f64>,
    /// Upper bound on |tip - shoulder|.
    pub tip_radius: f64,
    /// When the tip offset beyond the last joint runs along the tool axis,
    /// the last joint origin sits at `tip - wrist_offset * axis` for every
    /// spin, which bounds the reach more tightly: (offset, radius).
    pub wrist: Option<(f64, f64)>,
}

impl Reach {
    pub fn of(chain: &Chain) -> Self {
        let mut frame = chain.mount;
        let mut frames = Vec::with_capacity(chain.dofs());
        for joint in &chain.joints {
            frame *= joint.origin;
            frames.push((Point3::from(frame.translation.vector), frame.rotation * joint.axis.into_inner()));
        }
        // The shoulder advances while the next origin lies on every earlier
        // (revolute) axis: rotations about axes through a point leave it fixed.
        let on_axis = |p: &Point3<f64>, (o, w): &(Point3<f64>, Vector3<f64>)| (p - o).cross(w).norm() < 1e-9;
        let mut shoulder = 0;
        while shoulder + 1 < frames.len()
            && chain.joints[..=shoulder].iter().all(|j| j.kind == JointKind::Revolute)
            && frames[..=shoulder].iter().all(|f| on_axis(&frames[shoulder + 1].0, f))
        {
            shoulder += 1;
        }
        let last = chain.dofs() - 1;
        let links: f64 = chain.joints[shoulder + 1..].iter().map(|j| j.origin.translation.vector.norm()).sum();
        let travel: f64 = chain.joints[shoulder..]
            .iter()
            .filter(|j| j.kind == JointKind::Prismatic)
            .map(|j| j.limits.lower.abs().max(j.limits.upper.abs()))
            .sum();
        let beyond_shoulder = links + travel;
        let working = chain.working_offset();
        let offset = working.translation.vector;
        let tool_axis = working.rotation * Vector3::z();
        let last_is_revolute = chain.joints[last].kind == JointKind::Revolute;
        let wrist = (last_is_revolute && offset.cross(&tool_axis).norm() <= 1e-9 * offset.norm().max(1.0))
            .then(|| (offset.dot(&tool_axis), beyond_shoulder));
        Self { shoulder: frames[shoulder].0, tip_radius: beyond_shoulder + offset.norm(), wrist }
    }

    /// How far a target lies beyond reach: `Some((distance, limit))` if it
    /// certainly cannot be reached with the tool axis along `axis`.
    pub fn violation(&self, target: &Point3<f64>, axis: &Vector3<f64>) -> Option<(f64, f64)> {
        let tip_distance = (target - self.shoulder).norm();
        if tip_distance > self.tip_radius {
            return Some((tip_distance, self.tip_radius));
        }
        let (offset, radius) = self.wrist?;
        let wrist = target - axis * offset;
        let distance = (wrist - self.shoulder).norm();
        (distance > radius).then_some((distance, radius))
    }
}
