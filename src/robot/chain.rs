use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3};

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

/// Moving joints a chain may have: the solver's kernels are built for 1 to 8.
pub const MAX_JOINTS: usize = 8;

/// The tool on the tip link: where its centre point (TCP) is, which way it
/// points and how far it stands off the surface.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tool {
    /// The TCP in the tip link's frame.
    pub offset: Isometry3<f64>,
    /// The tool axis in the TCP frame, pointing at the work.
    pub axis: Unit<Vector3<f64>>,
    /// Metres from the TCP to the surface along the axis (a laser's focal distance).
    pub standoff: f64,
}

impl Default for Tool {
    /// The tip link's frame, its +z axis, touching the surface.
    fn default() -> Self {
        Self { offset: Isometry3::identity(), axis: Vector3::z_axis(), standoff: 0.0 }
    }
}

impl Tool {
    /// TCP frame -> working frame: `standoff` along the axis, z turned onto
    /// the axis. The objectives put this frame's origin on the surface point
    /// and its z axis along the inward normal, so the TCP sits `standoff` above.
    pub fn working_frame(&self) -> Isometry3<f64> {
        let axis = self.axis.into_inner();
        // Any turn taking z to the axis will do: only the axis is constrained.
        let turn = UnitQuaternion::rotation_between(&Vector3::z(), &axis)
            .unwrap_or_else(|| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI));
        Isometry3::from_parts(Translation3::from(axis * self.standoff), turn)
    }
}

/// A serial kinematic chain from `base` to `tip`, mounted in the cell, with its tool.
#[derive(Debug, Clone)]
pub struct Chain {
    pub base: String,
    pub tip: String,
    pub joints: Vec<ChainJoint>,
    /// Fixed transform from the last moving joint's frame to the tip frame.
    pub tip_offset: Isometry3<f64>,
    pub tool: Tool,
    /// The base link's pose in the world (cell) frame, where the part is placed.
    pub mount: Isometry3<f64>,
    /// Every link moving rigidly with the chain and where its frame is.
    pub links: Vec<ChainLink>,
    /// Collision capsules from the URDF's `<collision>` primitives.
    pub capsules: Vec<LinkCapsule>,
    /// `<collision>` meshes on those links, which give no capsule.
    pub mesh_collisions: usize,
}

/// A link fixed to one of the chain's moving frames (see [`super::BodyFrames`]).
#[derive(Debug, Clone)]
pub struct ChainLink {
    pub name: String,
    /// 0: the base link; i + 1: the child of moving joint i.
    pub frame: usize,
    /// The link's frame in that moving frame.
    pub offset: Isometry3<f64>,
}

/// A capsule (segment a-b swept by `radius`) in a link's own frame, metres.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkCapsule {
    pub link: String,
    pub a: Point3<f64>,
    pub b: Point3<f64>,
    pub radius: f64,
}

impl Chain {
    /// Last moving joint's frame -> the working frame (see [`Tool::working_frame`]).
    pub fn working_offset(&self) -> Isometry3<f64> {
        self.tip_offset * self.tool.offset * self.tool.working_frame()
    }

    /// The first joint's frame in the world: the mount, then its URDF origin.
    pub fn first_origin(&self) -> Isometry3<f64> {
        self.mount * self.joints[0].origin
    }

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
