//! Forward kinematics and the analytic geometric Jacobian, allocation-free,
//! with the number of joints `N` fixed at compile time.

use nalgebra::{Isometry3, Point3, SMatrix, SVector, Translation3, Unit, UnitQuaternion, Vector3};

use super::{Chain, ChainJoint, JointKind, RobotError};

/// Tool position and axis (the tip frame's z axis) with their Jacobians.
#[derive(Debug, Clone, Copy)]
pub struct ToolState<const N: usize> {
    pub pose: Isometry3<f64>,
    pub position: Point3<f64>,
    pub axis: Vector3<f64>,
    /// d position / d q (3 x N).
    pub jac_position: SMatrix<f64, 3, N>,
    /// d axis / d q (3 x N): omega_j x axis for revolute joints, 0 for prismatic.
    pub jac_axis: SMatrix<f64, 3, N>,
}

/// A chain of exactly `N` moving joints, in a stack-only form for hot loops.
#[derive(Debug, Clone)]
pub struct Kinematics<const N: usize> {
    joints: [JointStep; N],
    tip_offset: Isometry3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct JointStep {
    kind: JointKind,
    origin: Isometry3<f64>,
    axis: Unit<Vector3<f64>>,
}

impl<const N: usize> Kinematics<N> {
    pub fn new(chain: &Chain) -> Result<Self, RobotError> {
        chain.expect_dofs(N)?;
        let step = |j: &ChainJoint| JointStep { kind: j.kind, origin: j.origin, axis: j.axis };
        Ok(Self { joints: std::array::from_fn(|i| step(&chain.joints[i])), tip_offset: chain.tip_offset })
    }

    /// Pose of the tip frame in the base frame.
    pub fn tip_pose(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let mut pose = Isometry3::identity();
        for (joint, &qj) in self.joints.iter().zip(q.iter()) {
            pose *= joint.origin * joint.motion(qj);
        }
        pose * self.tip_offset
    }

    /// Tip pose, tool position/axis and their Jacobians in one pass.
    pub fn tool_state(&self, q: &SVector<f64, N>) -> ToolState<N> {
        let (pose, axes, origins) = self.joint_frames(q);
        let position = Point3::from(pose.translation.vector);
        let axis = pose.rotation * Vector3::z();
        let mut jac_position = SMatrix::<f64, 3, N>::zeros();
        let mut jac_axis = SMatrix::<f64, 3, N>::zeros();
        for i in 0..N {
            let omega = axes[i];
            match self.joints[i].kind {
                JointKind::Revolute => {
                    jac_position.set_column(i, &omega.cross(&(position - origins[i])));
                    jac_axis.set_column(i, &omega.cross(&axis));
                }
                JointKind::Prismatic => jac_position.set_column(i, &omega),
            }
        }
        ToolState { pose, position, axis, jac_position, jac_axis }
    }

    /// The full 6 x N geometric Jacobian of the tip (linear rows, then angular rows).
    pub fn geometric_jacobian(&self, q: &SVector<f64, N>) -> SMatrix<f64, 6, N> {
        let (pose, axes, origins) = self.joint_frames(q);
        let tip = Point3::from(pose.translation.vector);
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        for i in 0..N {
            let omega = axes[i];
            let (linear, angular) = match self.joints[i].kind {
                JointKind::Revolute => (omega.cross(&(tip - origins[i])), omega),
                JointKind::Prismatic => (omega, Vector3::zeros()),
            };
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&angular);
        }
        jac
    }

    /// Tip pose plus each joint's world axis and origin.
    fn joint_frames(&self, q: &SVector<f64, N>) -> (Isometry3<f64>, [Vector3<f64>; N], [Point3<f64>; N]) {
        let mut pose = Isometry3::identity();
        let mut axes = [Vector3::zeros(); N];
        let mut origins = [Point3::origin(); N];
        for (i, (joint, &qj)) in self.joints.iter().zip(q.iter()).enumerate() {
            pose *= joint.origin;
            axes[i] = pose.rotation * joint.axis.into_inner();
            origins[i] = Point3::from(pose.translation.vector);
            pose *= joint.motion(qj);
        }
        (pose * self.tip_offset, axes, origins)
    }
}

impl JointStep {
    fn motion(&self, q: f64) -> Isometry3<f64> {
        match self.kind {
            JointKind::Revolute => {
                Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&self.axis, q))
            }
            JointKind::Prismatic => {
                Isometry3::from_parts(Translation3::from(self.axis.into_inner() * q), UnitQuaternion::identity())
            }
        }
    }
}
