use nalgebra::{Isometry3, Unit, Vector3};

use super::RobotError;

/// How a moving joint moves its child frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointKind {
    /// Rotation about `axis` (revolute and continuous joints).
    Revolute,
    /// Translation along `axis`.
    Prismatic,
}

/// Per-joint limits, in rad (or m) and their time derivatives.
/// Absent limits are infinite (a continuous joint has no position limit).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimits {
    pub lower: f64,
    pub upper: f64,
    pub velocity: f64,
    pub acceleration: f64,
    pub jerk: f64,
}

/// One moving joint of a serial chain.
#[derive(Debug, Clone)]
pub struct ChainJoint {
    pub name: String,
    pub kind: JointKind,
    /// Fixed transform from the previous moving joint's frame (or the base
    /// link) to this joint's frame, with any fixed joints in between folded in.
    pub origin: Isometry3<f64>,
    /// Unit motion axis in this joint's frame.
    pub axis: Unit<Vector3<f64>>,
    pub limits: JointLimits,
}

/// A serial kinematic chain from `base` to `tip`.
#[derive(Debug, Clone)]
pub struct Chain {
    pub base: String,
    pub tip: String,
    pub joints: Vec<ChainJoint>,
    /// Fixed transform from the last moving joint's frame to the tip frame.
    pub tip_offset: Isometry3<f64>,
}

impl Chain {
    pub fn dofs(&self) -> usize {
        self.joints.len()
    }

    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Checks that the chain has exactly `expected` moving joints.
    pub fn expect_dofs(&self, expected: usize) -> Result<(), RobotError> {
        if self.dofs() == expected {
            Ok(())
        } else {
            Err(RobotError::DofMismatch {
                base: self.base.clone(),
                tip: self.tip.clone(),
                expected,
                found: self.dofs(),
            })
        }
    }

    /// Middle of each joint's position range (0 for unlimited joints).
    pub fn mid_configuration(&self) -> Vec<f64> {
        self.joints
            .iter()
            .map(|j| {
                let l = j.limits;
                if l.lower.is_finite() && l.upper.is_finite() { 0.5 * (l.lower + l.upper) } else { 0.0 }
            })
            .collect()
    }
}
