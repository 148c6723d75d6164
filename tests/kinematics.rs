//! Forward kinematics, Jacobians and URDF loading.

use std::path::Path;

use engrave::robot::{Chain, Kinematics, Reach, RobotError, load_chain};
use nalgebra::{Isometry3, Matrix3, Rotation3, SVector, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng, rngs::StdRng};

fn fr3() -> Chain {
    load_chain(Path::new("parts/robots/fr3.urdf"), None, "tool").expect("FR3 loads")
}

fn from_str(urdf: &str, tip: &str) -> Result<Chain, RobotError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("robot.urdf");
    std::fs::write(&path, urdf).unwrap();
    load_chain(&path, None, tip)
}

const PLANAR: &str = r#"<robot name="planar">
  <link name="base"/><link name="upper"/><link name="lower"/><link name="tip"/>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="upper"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="1"/>
  </joint>
  <joint name="elbow" type="continuous">
    <parent link="upper"/><child link="lower"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="hand" type="fixed">
    <parent link="lower"/><child link="tip"/>
    <origin xyz="0.3 0 0"/>
  </joint>
</robot>"#;

#[test]
fn planar_arm_matches_hand_computed_poses() {
    let chain = from_str(PLANAR, "tip").unwrap();
    assert_eq!(chain.joint_names(), ["shoulder", "elbow"]);
    assert!(chain.joints[1].limits.upper.is_infinite(), "continuous joints have no position limit");
    let kin = Kinematics::<2>::new(&chain).unwrap();
    for (q1, q2) in [(0.0, 0.0), (0.5, 0.0), (0.3, -1.2), (-2.0, 2.5)] {
        let pose = kin.tip_pose(&SVector::from([q1, q2]));
        let x = 0.5 * f64::cos(q1) + 0.3 * f64::cos(q1 + q2);
        let y = 0.5 * f64::sin(q1) + 0.3 * f64::sin(q1 + q2);
        assert!((pose.translation.vector - Vector3::new(x, y, 0.1)).norm() < 1e-12, "q = ({q1}, {q2})");
        let yaw = pose.rotation.euler_angles().2;
        assert!((yaw - (q1 + q2)).sin().abs() < 1e-12);
    }
}

#[test]
fn prismatic_joints_translate_along_their_axis() {
    let urdf = PLANAR.replace(
        r#"<joint name="elbow" type="continuous">
    <parent link="upper"/><child link="lower"/>
    <origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>"#,
        r#"<joint name="elbow" type="prismatic">
    <parent link="upper"/><child link="lower"/>
    <origin xyz="0.5 0 0"/><axis xyz="2 0 0"/>
    <limit lower="0" upper="0.4" velocity="0.5"/>"#,
    );
    let kin = Kinematics::<2>::new(&from_str(&urdf, "tip").unwrap()).unwrap();
    let (q1, d) = (0.4, 0.25);
    let state = kin.tool_state(&SVector::from([q1, d]));
    let reach = 0.5 + d + 0.3;
    assert!((state.position.coords - Vector3::new(reach * q1.cos(), reach * q1.sin(), 0.1)).norm() < 1e-12);
    assert!((state.jac_position.column(1) - Vector3::new(q1.cos(), q1.sin(), 0.0)).norm() < 1e-12);
    assert!(state.jac_axis.column(1).norm() < 1e-15, "sliding does not turn the tool");
}

#[test]
fn fr3_zero_pose_is_straight_up_with_the_tool_pointing_down() {
    let kin = Kinematics::<7>::new(&fr3()).unwrap();
    let state = kin.tool_state(&SVector::zeros());
    // Flange at (0.088, 0, 0.926) per Franka's DH table; tool 0.1 m further along -z.
    assert!((state.position.coords - Vector3::new(0.088, 0.0, 0.826)).norm() < 1e-12);
    assert!((state.axis - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    let mut q = SVector::<f64, 7>::zeros();
    q[0] = std::f64::consts::FRAC_PI_2;
    let turned = kin.tool_state(&q);
    assert!((turned.position.coords - Vector3::new(0.0, 0.088, 0.826)).norm() < 1e-12);
}

/// Franka's modified (Craig) DH table, as an oracle independent of the URDF.
fn fr3_dh(q: &SVector<f64, 7>) -> Isometry3<f64> {
    use std::f64::consts::FRAC_PI_2 as H;
    let table = [
        (0.0, 0.333, 0.0),
        (0.0, 0.0, -H),
        (0.0, 0.316, H),
        (0.0825, 0.0, H),
        (-0.0825, 0.384, -H),
        (0.0, 0.0, H),
        (0.088, 0.0, H),
    ];
    let rot_x = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a);
    let rot_z = |a: f64| UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
    let mut t = Isometry3::identity();
    for (i, &(a, d, alpha)) in table.iter().enumerate() {
        t *= Isometry3::from_parts(Translation3::identity(), rot_x(alpha))
            * Isometry3::from_parts(Translation3::new(a, 0.0, 0.0), UnitQuaternion::identity())
            * Isometry3::from_parts(Translation3::identity(), rot_z(q[i]))
            * Isometry3::from_parts(Translation3::new(0.0, 0.0, d), UnitQuaternion::identity());
    }
    t * Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.107 + 0.1), UnitQuaternion::identity())
}

fn random_q(rng: &mut StdRng, chain: &Chain) -> SVector<f64, 7> {
    SVector::from_fn(|i, _| {
        let l = chain.joints[i].limits;
        rng.random_range(l.lower..l.upper)
    })
}

#[test]
fn fr3_urdf_matches_franka_dh_table() {
    let chain = fr3();
    let kin = Kinematics::<7>::new(&chain).unwrap();
    let mut rng = StdRng::seed_from_u64(7);
    for _ in 0..200 {
        let q = random_q(&mut rng, &chain);
        let ours = kin.tip_pose(&q);
        let dh = fr3_dh(&q);
        assert!((ours.translation.vector - dh.translation.vector).norm() < 1e-12);
        assert!(ours.rotation.angle_to(&dh.rotation) < 1e-9);
    }
}

#[test]
fn jacobians_match_central_finite_differences() {
    let chain = fr3();
    let kin = Kinematics::<7>::new(&chain).unwrap();
    let mut rng = StdRng::seed_from_u64(42);
    let h = 1e-6;
    for _ in 0..50 {
        let q = random_q(&mut rng, &chain);
        let state = kin.tool_state(&q);
        // The cost's light pass gives the same pose, to the last bit.
        let (point, axis) = kin.tool_point_axis(&q);
        assert_eq!((point.coords, axis), (state.position.coords, state.axis));
        let geometric = kin.geometric_jacobian(&q);
        for j in 0..7 {
            let mut qp = q;
            let mut qm = q;
            qp[j] += h;
            qm[j] -= h;
            let (sp, sm) = (kin.tool_state(&qp), kin.tool_state(&qm));
            let dp = (sp.position - sm.position) / (2.0 * h);
            let da = (sp.axis - sm.axis) / (2.0 * h);
            assert!((state.jac_position.column(j) - dp).norm() < 1e-8, "position column {j}");
            assert!((state.jac_axis.column(j) - da).norm() < 1e-8, "axis column {j}");
            // Angular rows: the rotation's rate, from R(q+h) R(q-h)^T.
            let delta =
                UnitQuaternion::from_rotation_matrix(&(sp.rotation * sm.rotation.inverse())).scaled_axis() / (2.0 * h);
            assert!((geometric.fixed_view::<3, 1>(3, j) - delta).norm() < 1e-8, "angular column {j}");
            assert!((geometric.fixed_view::<3, 1>(0, j) - dp).norm() < 1e-8, "linear column {j}");
        }
    }
}

#[test]
fn urdf_rpy_is_rz_ry_rx() {
    let urdf = r#"<robot name="r">
      <link name="a"/><link name="b"/><link name="c"/>
      <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1"/></joint>
      <joint name="f" type="fixed"><parent link="b"/><child link="c"/>
        <origin xyz="0 0 0" rpy="0.3 0.5 0.7"/></joint>
    </robot>"#;
    let chain = from_str(urdf, "c").unwrap();
    let kin = Kinematics::<1>::new(&chain).unwrap();
    let r = kin.tip_pose(&SVector::zeros()).rotation.to_rotation_matrix();
    let rx = Rotation3::from_axis_angle(&Vector3::x_axis(), 0.3);
    let ry = Rotation3::from_axis_angle(&Vector3::y_axis(), 0.5);
    let rz = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.7);
    let expected: Matrix3<f64> = (rz * ry * rx).into_inner();
    let wrong: Matrix3<f64> = (rx * ry * rz).into_inner();
    assert!((r.matrix() - expected).norm() < 1e-12);
    assert!((r.matrix() - wrong).norm() > 0.1, "the test must tell the two orders apart");
}

#[test]
fn fr3_limits_and_reach() {
    let chain = fr3();
    assert_eq!(chain.dofs(), 7);
    assert_eq!(chain.base, "fr3_link0");
    let l4 = chain.joints[3].limits;
    assert_eq!((l4.lower, l4.upper, l4.velocity, l4.acceleration, l4.jerk), (-3.0421, -0.1518, 2.62, 10.0, 5000.0));
    let reach = Reach::of(&chain);
    assert!((reach.shoulder.coords - Vector3::new(0.0, 0.0, 0.333)).norm() < 1e-12);
    let (offset, wrist_radius) = reach.wrist.expect("the tool offset runs along the tool axis");
    assert!((offset - 0.207).abs() < 1e-12);
    assert!(wrist_radius < reach.tip_radius);
    let down = Vector3::new(0.0, 0.0, -1.0);
    assert!(reach.violation(&nalgebra::Point3::new(0.45, 0.0, 0.25), &down).is_none());
    assert!(reach.violation(&nalgebra::Point3::new(1.5, 0.0, 0.25), &down).is_some());
    // Every configuration's tool point satisfies the bound.
    let kin = Kinematics::<7>::new(&chain).unwrap();
    let mut rng = StdRng::seed_from_u64(3);
    for _ in 0..500 {
        let s = kin.tool_state(&random_q(&mut rng, &chain));
        assert!(reach.violation(&s.position, &s.axis).is_none());
    }
}

#[test]
fn malformed_urdfs_are_named_errors() {
    let err = from_str("<robot name='x'><link name='a'>", "a").unwrap_err();
    assert!(matches!(err, RobotError::Parse { .. }), "{err}");

    let err = from_str(PLANAR, "gripper").unwrap_err();
    assert!(matches!(err, RobotError::MissingLink { ref link, .. } if link == "gripper"), "{err}");
    assert!(err.to_string().contains("upper"), "lists available links: {err}");

    let looped = PLANAR.replace(
        "</robot>",
        r#"<joint name="back" type="fixed"><parent link="tip"/><child link="upper"/></joint></robot>"#,
    );
    let err = from_str(&looped, "tip").unwrap_err();
    assert!(matches!(err, RobotError::Loop { .. }), "{err}");
    assert!(err.to_string().contains("back"), "{err}");

    let floating = PLANAR.replace(r#"name="elbow" type="continuous""#, r#"name="elbow" type="floating""#);
    let err = from_str(&floating, "tip").unwrap_err();
    assert!(matches!(err, RobotError::UnsupportedJoint { ref joint, .. } if joint == "elbow"), "{err}");

    let inverted = PLANAR.replace(r#"lower="-3" upper="3""#, r#"lower="3" upper="-3""#);
    let err = from_str(&inverted, "tip").unwrap_err();
    assert!(err.to_string().contains("shoulder"), "{err}");

    let err = Kinematics::<7>::new(&from_str(PLANAR, "tip").unwrap()).unwrap_err();
    assert!(matches!(err, RobotError::DofMismatch { found: 2, expected: 7, .. }), "{err}");

    let err = load_chain(Path::new("no/such/robot.urdf"), None, "tool").unwrap_err();
    assert!(matches!(err, RobotError::Io { .. }) && err.to_string().contains("no/such/robot.urdf"), "{err}");

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.urdf");
    std::fs::write(&path, PLANAR).unwrap();
    let err = load_chain(&path, Some("tip"), "upper").unwrap_err();
    assert!(matches!(err, RobotError::NoPath { .. }), "{err}");
}

/// URDF's acceleration and jerk limit attributes are read also from files
/// that do not declare version 1.2 (most exported URDFs do not).
#[test]
fn acceleration_and_jerk_limits_are_read_without_version_1_2() {
    let text = std::fs::read_to_string("parts/robots/fr3.urdf").unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (name, robot) in [
        ("none.urdf", text.replace(" version=\"1.2\"", "")),
        ("older.urdf", text.replace(" version=\"1.2\"", " version=\"1.0\"")),
        ("declared.urdf", text.clone()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, robot).unwrap();
        let chain = load_chain(&path, None, "tool").unwrap();
        for joint in &chain.joints {
            assert!(joint.limits.acceleration.is_finite() && joint.limits.jerk.is_finite(), "{name}: {}", joint.name);
        }
        assert_eq!((chain.joints[0].limits.acceleration, chain.joints[0].limits.jerk), (10.0, 5000.0), "{name}");
    }
}
