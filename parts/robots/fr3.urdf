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

  - Collision capsules (<capsule length radius>: length between the two
    sphere centres, along the collision frame's z): franka_description,
    robots/common/franka_arm.xacro, the links' self_collision_geometries
    (collision_capsule xyz, direction, radius, length), with link 7's
    geometry turned pi/4 about z as its link_with_sc rpy says. They are the
    coarse volumes Franka's controller checks for self-collision.
  - The engraving head (link "tool"): a capsule of radius 0.02 m from the
    flange to 0.05 m short of the tip, so that it clears the surface the tip works on.

  acceleration and jerk use the URDF 1.2 <limit> attributes.
-->
<robot name="fr3" version="1.2">
  <link name="fr3_link0">
    <collision name="fr3_link0_capsule0">
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><capsule radius="0.06" length="0.03"/></geometry>
    </collision>
  </link>
  <link name="fr3_link1">
    <collision name="fr3_link1_capsule0">
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.283"/></geometry>
    </collision>
  </link>
  <joint name="fr3_joint1" type="revolute">
    <parent link="fr3_link0"/>
    <child link="fr3_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.7437" upper="2.7437" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link2">
    <collision name="fr3_link2_capsule0">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="fr3_joint2" type="revolute">
    <parent link="fr3_link1"/>
    <child link="fr3_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7837" upper="1.7837" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link3">
    <collision name="fr3_link3_capsule0">
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <joint name="fr3_joint3" type="revolute">
    <parent link="fr3_link2"/>
    <child link="fr3_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9007" upper="2.9007" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link4">
    <collision name="fr3_link4_capsule0">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="fr3_joint4" type="revolute">
    <parent link="fr3_link3"/>
    <child link="fr3_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0421" upper="-0.1518" velocity="2.62" effort="87" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link5">
    <collision name="fr3_link5_capsule0">
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><capsule radius="0.06" length="0.1"/></geometry>
    </collision>
    <collision name="fr3_link5_capsule1">
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><capsule radius="0.025" length="0.14"/></geometry>
    </collision>
  </link>
  <joint name="fr3_joint5" type="revolute">
    <parent link="fr3_link4"/>
    <child link="fr3_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8065" upper="2.8065" velocity="5.26" effort="12" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link6">
    <collision name="fr3_link6_capsule0">
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><capsule radius="0.05" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="fr3_joint6" type="revolute">
    <parent link="fr3_link5"/>
    <child link="fr3_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.5445" upper="4.5169" velocity="4.18" effort="12" acceleration="10.0" jerk="5000.0"/>
  </joint>
  <link name="fr3_link7">
    <collision name="fr3_link7_capsule0">
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><capsule radius="0.04" length="0.14"/></geometry>
    </collision>
    <collision name="fr3_link7_capsule1">
      <origin xyz="0.0424264 0.0424264 0.082" rpy="0 1.5707963267948966 0.7853981633974483"/>
      <geometry><capsule radius="0.03" length="0.01"/></geometry>
    </collision>
  </link>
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
  <link name="tool">
    <collision name="tool_capsule0">
      <origin xyz="0 0 -0.075" rpy="0 0 0"/>
      <geometry><capsule radius="0.02" length="0.05"/></geometry>
    </collision>
  </link>
  <joint name="fr3_tool" type="fixed">
    <parent link="fr3_link8"/>
    <child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
  </joint>
</robot>
