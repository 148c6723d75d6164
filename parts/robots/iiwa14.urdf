<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 14 R820 kinematic model for engrave, written by hand.

  Sources:
  - Link lengths: KUKA, "LBR iiwa 7 R800, LBR iiwa 14 R820 Specification"
    (Spez LBR iiwa V5), dimensions of the LBR iiwa 14 R820: mounting face
    to axis A2 0.360 m, A2 to A4 0.420 m, A4 to A6 0.400 m, A6 to the
    media flange 0.126 m; consecutive axes at right angles and
    intersecting (a = 0 everywhere). In standard Denavit-Hartenberg form:
    d = 0.360, 0, 0.420, 0, 0.400, 0, 0.126 m; alpha = -pi/2, pi/2, pi/2,
    -pi/2, -pi/2, pi/2, 0. Standard DH row i is Rz(theta_i) Tz(d_i) Rx(alpha_i),
    so joint i + 1 sits at origin xyz = (0, 0, d_i), rpy = (alpha_i, 0, 0)
    in joint i's frame. Zero configuration: the arm stretched upright.
  - Position and velocity limits, same specification, "axis data":
    A1 +-170 deg 85 deg/s, A2 +-120 deg 85 deg/s, A3 +-170 deg 100 deg/s,
    A4 +-120 deg 75 deg/s, A5 +-170 deg 130 deg/s, A6 +-120 deg 135 deg/s,
    A7 +-175 deg 135 deg/s.
  - KUKA publish no acceleration or jerk limits: a job must give them
    (limits.acceleration, limits.jerk).
-->
<robot name="iiwa14">
  <link name="iiwa_link_0"/>
  <link name="iiwa_link_1"/>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.4835298641951802" effort="320"/>
  </joint>
  <link name="iiwa_link_2"/>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.36" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.4835298641951802" effort="320"/>
  </joint>
  <link name="iiwa_link_3"/>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="176"/>
  </joint>
  <link name="iiwa_link_4"/>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.42" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.3089969389957472" effort="176"/>
  </joint>
  <link name="iiwa_link_5"/>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.2689280275926285" effort="110"/>
  </joint>
  <link name="iiwa_link_6"/>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0 0.4" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.356194490192345" effort="40"/>
  </joint>
  <link name="iiwa_link_7"/>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" velocity="2.356194490192345" effort="40"/>
  </joint>
  <link name="iiwa_link_ee"/>
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.126" rpy="0 0 0"/>
  </joint>
</robot>
