//! Forward kinematics and the analytic geometric Jacobian, allocation-free,
//! with the number of joints `N` fixed at compile time. Frames are chained
//! as rotation matrices: a joint about its local z axis (every FR3 joint)
//! turns two columns, no general matrix product.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, SMatrix, SVector, Translation3, Unit, UnitQuaternion, Vector3};

use super::{Chain, ChainJoint, JointKind, RobotError};

/// The working point and the tool axis (the working frame's z axis, see
/// [`super::Tool`]) in the world frame, with their Jacobians.
#[derive(Debug, Clone, Copy)]
pub struct ToolState<const N: usize> {
    pub rotation: Rotation3<f64>,
    pub position: Point3<f64>,
    pub axis: Vector3<f64>,
    /// d position / d q (3 x N).
    pub jac_position: SMatrix<f64, 3, N>,
    /// d axis / d q (3 x N): omega_j x axis for revolute joints, 0 for prismatic.
    pub jac_axis: SMatrix<f64, 3, N>,
}

/// One joint's fixed transform and motion, as [`Kinematics::describe`] gives it.
#[derive(Debug, Clone, Copy)]
pub struct JointDescription {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
    pub axis: Vector3<f64>,
    pub revolute: bool,
}

/// A chain of exactly `N` moving joints, in a stack-only form for hot loops.
#[derive(Debug, Clone)]
pub struct Kinematics<const N: usize> {
    joints: [JointStep; N],
    tip_rotation: Matrix3<f64>,
    tip_translation: Vector3<f64>,
    /// The base link's frame in the world (frame 0 of [`BodyFrames`]).
    mount_rotation: Matrix3<f64>,
    mount_translation: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
struct JointStep {
    kind: JointKind,
    rotation: Matrix3<f64>,
    translation: Vector3<f64>,
    axis: Unit<Vector3<f64>>,
    /// The axis is exactly local +z.
    along_z: bool,
}

/// The chained frames of one configuration.
struct Frames<const N: usize> {
    rotation: Matrix3<f64>,
    position: Vector3<f64>,
    axes: [Vector3<f64>; N],
    origins: [Vector3<f64>; N],
    /// Each moving joint's child frame (after its motion).
    links: [(Matrix3<f64>, Vector3<f64>); N],
}

/// Where every moving frame of the chain is, for points fixed on links
/// (collision capsules): frame 0 is the base link, frame i + 1 the child of
/// moving joint i.
#[derive(Debug, Clone, Copy)]
pub struct BodyFrames<const N: usize> {
    pub base: (Matrix3<f64>, Vector3<f64>),
    pub links: [(Matrix3<f64>, Vector3<f64>); N],
    axes: [Vector3<f64>; N],
    origins: [Vector3<f64>; N],
    revolute: [bool; N],
}

impl<const N: usize> BodyFrames<N> {
    /// World position of `local`, a point fixed in moving frame `frame`.
    pub fn point(&self, frame: usize, local: &Point3<f64>) -> Point3<f64> {
        let (r, p) = if frame == 0 { &self.base } else { &self.links[frame - 1] };
        Point3::from(r * local.coords + p)
    }

    /// d/dq of a world point `at` that moves with frame `frame` (3 x N):
    /// only the joints before that frame move it.
    pub fn point_jacobian(&self, frame: usize, at: &Point3<f64>) -> SMatrix<f64, 3, N> {
        let mut jac = SMatrix::<f64, 3, N>::zeros();
        for i in 0..frame.min(N) {
            let column =
                if self.revolute[i] { self.axes[i].cross(&(at.coords - self.origins[i])) } else { self.axes[i] };
            jac.set_column(i, &column);
        }
        jac
    }
}

impl<const N: usize> Kinematics<N> {
    pub fn new(chain: &Chain) -> Result<Self, RobotError> {
        chain.expect_dofs(N)?;
        let step = |j: &ChainJoint| JointStep {
            kind: j.kind,
            rotation: *j.origin.rotation.to_rotation_matrix().matrix(),
            translation: j.origin.translation.vector,
            axis: j.axis,
            along_z: j.axis.into_inner() == Vector3::z(),
        };
        let mut joints: [JointStep; N] = std::array::from_fn(|i| step(&chain.joints[i]));
        let first = chain.first_origin();
        joints[0].rotation = *first.rotation.to_rotation_matrix().matrix();
        joints[0].translation = first.translation.vector;
        let working = chain.working_offset();
        Ok(Self {
            joints,
            tip_rotation: *working.rotation.to_rotation_matrix().matrix(),
            tip_translation: working.translation.vector,
            mount_rotation: *chain.mount.rotation.to_rotation_matrix().matrix(),
            mount_translation: chain.mount.translation.vector,
        })
    }

    /// The chain as plain numbers, for a device-side copy of this FK: per
    /// joint (rotation, translation, axis, is-revolute), then the tip offset.
    pub fn describe(&self) -> ([JointDescription; N], Matrix3<f64>, Vector3<f64>) {
        let joints = self.joints.map(|j| JointDescription {
            rotation: j.rotation,
            translation: j.translation,
            axis: j.axis.into_inner(),
            revolute: j.kind == JointKind::Revolute,
        });
        (joints, self.tip_rotation, self.tip_translation)
    }

    /// The base link's frame in the world (frame 0 of [`BodyFrames`]).
    pub fn mount(&self) -> (Matrix3<f64>, Vector3<f64>) {
        (self.mount_rotation, self.mount_translation)
    }

    /// Pose of the working frame in the world frame.
    pub fn tip_pose(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let f = self.frames(q);
        let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(f.rotation));
        Isometry3::from_parts(Translation3::from(f.position), rotation)
    }

    /// Working point and tool axis only: the cheapest evaluation.
    pub fn tool_point_axis(&self, q: &SVector<f64, N>) -> (Point3<f64>, Vector3<f64>) {
        let (rotation, position) = self.walk(q, |_, _, _, _| {}, |_, _, _| {});
        (Point3::from(position), rotation.column(2).into_owned())
    }

    /// Tip rotation, tool position/axis and their Jacobians in one pass.
    pub fn tool_state(&self, q: &SVector<f64, N>) -> ToolState<N> {
        self.tool_state_of(&self.frames(q))
    }

    fn tool_state_of(&self, f: &Frames<N>) -> ToolState<N> {
        let axis: Vector3<f64> = f.rotation.column(2).into_owned();
        let mut jac_position = SMatrix::<f64, 3, N>::zeros();
        let mut jac_axis = SMatrix::<f64, 3, N>::zeros();
        for i in 0..N {
            let omega = f.axes[i];
            match self.joints[i].kind {
                JointKind::Revolute => {
                    jac_position.set_column(i, &omega.cross(&(f.position - f.origins[i])));
                    jac_axis.set_column(i, &omega.cross(&axis));
                }
                JointKind::Prismatic => jac_position.set_column(i, &omega),
            }
        }
        ToolState {
            rotation: Rotation3::from_matrix_unchecked(f.rotation),
            position: Point3::from(f.position),
            axis,
            jac_position,
            jac_axis,
        }
    }

    /// The full 6 x N geometric Jacobian of the working frame (linear rows, then angular rows).
    pub fn geometric_jacobian(&self, q: &SVector<f64, N>) -> SMatrix<f64, 6, N> {
        let f = self.frames(q);
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        for i in 0..N {
            let omega = f.axes[i];
            let (linear, angular) = match self.joints[i].kind {
                JointKind::Revolute => (omega.cross(&(f.position - f.origins[i])), omega),
                JointKind::Prismatic => (omega, Vector3::zeros()),
            };
            jac.fixed_view_mut::<3, 1>(0, i).copy_from(&linear);
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(&angular);
        }
        jac
    }

    /// Tool state and every link frame of one configuration, from one pass.
    pub fn body_state(&self, q: &SVector<f64, N>) -> (ToolState<N>, BodyFrames<N>) {
        let f = self.frames(q);
        (self.tool_state_of(&f), self.body_of(&f))
    }

    /// Working point, tool axis and every link frame, without Jacobians: what a cost needs.
    pub fn point_axis_body(&self, q: &SVector<f64, N>) -> (Point3<f64>, Vector3<f64>, BodyFrames<N>) {
        let f = self.frames(q);
        (Point3::from(f.position), f.rotation.column(2).into_owned(), self.body_of(&f))
    }

    fn body_of(&self, f: &Frames<N>) -> BodyFrames<N> {
        BodyFrames {
            base: (self.mount_rotation, self.mount_translation),
            links: f.links,
            axes: f.axes,
            origins: f.origins,
            revolute: self.joints.map(|j| j.kind == JointKind::Revolute),
        }
    }

    fn frames(&self, q: &SVector<f64, N>) -> Frames<N> {
        let mut axes = [Vector3::zeros(); N];
        let mut origins = [Vector3::zeros(); N];
        let mut links = [(Matrix3::identity(), Vector3::zeros()); N];
        let (rotation, position) = self.walk(
            q,
            |i, joint, r, p| {
                origins[i] = *p;
                axes[i] = if joint.along_z { r.column(2).into_owned() } else { r * joint.axis.into_inner() };
            },
            |i, r, p| links[i] = (*r, *p),
        );
        Frames { rotation, position, axes, origins, links }
    }

    /// The chain from the base to the working frame: `at_joint(i, joint, r,
    /// p)` sees joint i's frame before its motion (its axis and origin),
    /// `after(i, r, p)` the link frame after it. Returns the working frame.
    #[inline(always)]
    fn walk(
        &self,
        q: &SVector<f64, N>,
        mut at_joint: impl FnMut(usize, &JointStep, &Matrix3<f64>, &Vector3<f64>),
        mut after: impl FnMut(usize, &Matrix3<f64>, &Vector3<f64>),
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut r = Matrix3::identity();
        let mut p = Vector3::zeros();
        for (i, (joint, &qj)) in self.joints.iter().zip(q.iter()).enumerate() {
            p += r * joint.translation;
            r *= joint.rotation;
            at_joint(i, joint, &r, &p);
            match joint.kind {
                JointKind::Revolute if joint.along_z => {
                    let (s, c) = qj.sin_cos();
                    let (c0, c1) = (r.column(0).into_owned(), r.column(1).into_owned());
                    r.set_column(0, &(c0 * c + c1 * s));
                    r.set_column(1, &(c1 * c - c0 * s));
                }
                JointKind::Revolute => r *= Rotation3::from_axis_angle(&joint.axis, qj).matrix(),
                JointKind::Prismatic => p += r * (joint.axis.into_inner() * qj),
            }
            after(i, &r, &p);
        }
        p += r * self.tip_translation;
        r *= self.tip_rotation;
        (r, p)
    }
}
