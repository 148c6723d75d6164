<?xml version="1.0"?>
<!--
  Franka Research 3 (FR3) kinematic model for engrave, written by hand.

  Sources:
  - Link frames: Franka's Denavit-Hartenberg table (Craig convention) in the
    FCI documentation, "Robot and interface specifications" (frankaemika/docs,
    source/control_parameters.rst): a = 0, 0, 0, 0.0825, -0.0825, 0, 0.088 m;
    d = 0.333, 0, 0.316, 0, 0.384, 0, 0 m; alpha = 0, -pi/2, pi/2, pi/2,
    -pi/2, pi/2, pi/2; flange d = 0.107 m. Each DH row becomes a URDF origin
    xyz = (a, -d sin(alpha), d cos(alpha)), rpy = (alpha, 0, 0).
  - Position and velocity limits: franka_description, robots/fr3/joint_limits.yaml.
  - Acceleration (10 rad/s^2) and jerk (5000 rad/s^3) limits, all joints:
    libfranka (FR3 releases), include/franka/rate_limiting.h,
    kMaxJointAcceleration and kMaxJointJerk.
  - Tool: an axisymmetric engraving head whose tip is 0.10 m beyond the
    flange along the flange z axis (link "tool").

  acceleration and jerk use the URDF 1.2 <limit> attributes.
-->
<robot name="fr3" version="1.2">
  <link name="fr3_link0"/>
  <link name="fr3_link1"/>
  <joint name="fr3_joint1" type="revolute">
    <parent link="fr3_link0"/>
    <child link="fr3_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7437" upper="2.7437" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link2"/>
  <joint name="fr3_joint2" type="revolute">
    <parent link="fr3_link1"/>
    <child link="fr3_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7837" upper="1.7837" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link3"/>
  <joint name="fr3_joint3" type="revolute">
    <parent link="fr3_link2"/>
    <child link="fr3_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9007" upper="2.9007" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link4"/>
  <joint name="fr3_joint4" type="revolute">
    <parent link="fr3_link3"/>
    <child link="fr3_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0421" upper="-0.1518" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link5"/>
  <joint name="fr3_joint5" type="revolute">
    <parent link="fr3_link4"/>
    <child link="fr3_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8065" upper="2.8065" velocity="5.26" effort="12" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link6"/>
  <joint name="fr3_joint6" type="revolute">
    <parent link="fr3_link5"/>
    <child link="fr3_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.5445" upper="4.5169" velocity="4.18" effort="12" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link7"/>
  <joint name="fr3_joint7" type="revolute">
    <parent link="fr3_link6"/>
    <child link="fr3_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0159" upper="3.0159" velocity="5.26" effort="12" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link8"/>
  <joint name="fr3_joint8" type="fixed">
    <parent link="fr3_link7"/>
    <child link="fr3_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
  <joint name="fr3_tool" type="fixed">
    <parent link="fr3_link8"/>
    <child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
