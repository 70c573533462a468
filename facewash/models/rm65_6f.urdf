<?xml version="1.0" encoding="utf-8"?>
<!--
  Realman RM65-6F for facewash (Drake). Written for this project, not the vendor export.
  Kinematics: joint origins/axes of rm_models RM65-6F.urdf (shared/reference/rm65/RM65-6F.urdf),
  with the exporter's rounded 1.5708 written as full-precision pi/2, so that this model equals the
  vendor MDH table (facewash.robot.rm65.MDH) to ~1e-16. URDF joint position = controller angle (rad).
  Limits: position and velocity from facewash/robot/rm65.py ([WEB-PARAM] spec table: +-178/130/135/
  178/128/360 deg, 180/180/225/225/225/225 deg/s). Effort: vendor URDF placeholders (no spec).
  Inertials: realman_rm65.md 1.5 ([DOC-PARAM] table, converted to COM-frame inertia with
  I_c = L - m (p'p I - p p')); base_link from the vendor URDF.
  Geometry: no vendor meshes. Each link is enclosed by simple convex shapes (cylinders, capsules)
  sized from the link lengths and the phi 107 mm base, chosen to be larger than the real shells
  (conservative for clearance). Collision and visual geometry are the same shapes.
-->
<robot name="rm65_6f" xmlns:drake="http://drake.mit.edu">
  <link name="base_link">
    <!-- inertial: [URDF-6F] base_link inertial, unchanged -->
    <inertial>
      <origin xyz="-0.00049987 -5.2709e-05 0.060019" rpy="0 0 0"/>
      <mass value="1.862"/>
      <inertia ixx="0.0017232" ixy="-3.1058e-06" ixz="3.7924e-05" iyy="0.0017051" iyz="-1.3691e-06" izz="0.00090158"/>
    </inertial>
    <!-- base_column: base column: phi 107 mm body from the mounting face up to below the shoulder -->
    <visual name="base_column">
      <origin xyz="0 0 0.0925" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0535" length="0.185"/></geometry>
      <material name="base_link_grey"><color rgba="0.85 0.85 0.85 1"/></material>
    </visual>
    <collision name="base_column">
      <origin xyz="0 0 0.0925" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0535" length="0.185"/></geometry>
    </collision>
  </link>
  <link name="link_1">
    <!-- inertial: [DOC-PARAM] row 1, COM corrected (vendor URDF has 0.000941 .. -0.10744), inertia moved to the COM -->
    <inertial>
      <origin xyz="0.000491 0.007803 -0.010744" rpy="0 0 0"/>
      <mass value="1.51"/>
      <inertia ixx="0.00266222228" ixy="-2.68447778e-05" ixz="-1.3781709e-05" iyy="0.00233168133" iyz="-7.86665023e-05" izz="0.00166371389"/>
    </inertial>
    <!-- link_1_column: J1 rotating column under the shoulder, phi 107 mm -->
    <visual name="link_1_column">
      <origin xyz="0 0 -0.050" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0535" length="0.1"/></geometry>
      <material name="link_1_grey"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="link_1_column">
      <origin xyz="0 0 -0.050" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0535" length="0.1"/></geometry>
    </collision>
    <!-- link_1_shoulder: J2 actuator housing around the shoulder axis (link_1 y), phi 110 mm, 170 mm long incl. caps -->
    <visual name="link_1_shoulder">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><drake:capsule radius="0.055" length="0.06"/></geometry>
      <material name="link_1_grey"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="link_1_shoulder">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><drake:capsule radius="0.055" length="0.06"/></geometry>
    </collision>
  </link>
  <link name="link_2">
    <!-- inertial: [DOC-PARAM] row 2, inertia moved to the COM (parallel-axis rule) -->
    <inertial>
      <origin xyz="0.183722 0.000103 -0.001665" rpy="0 0 0"/>
      <mass value="1.653"/>
      <inertia ixx="0.00170695298" ixy="-6.990676e-06" ixz="0.00180926204" iyy="0.0147151523" iyz="6.22351876e-06" izz="0.0142411812"/>
    </inertial>
    <!-- link_2_shoulder: J2 output flange / shoulder boss on the J2 axis (link_2 z) -->
    <visual name="link_2_shoulder">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.12"/></geometry>
      <material name="link_2_grey"><color rgba="0.85 0.85 0.85 1"/></material>
    </visual>
    <collision name="link_2_shoulder">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.12"/></geometry>
    </collision>
    <!-- link_2_upper_arm: upper arm tube J2 -> J3 (256 mm along link_2 x), phi 100 mm, caps reach past both axes -->
    <visual name="link_2_upper_arm">
      <origin xyz="0.128 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><drake:capsule radius="0.05" length="0.256"/></geometry>
      <material name="link_2_grey"><color rgba="0.85 0.85 0.85 1"/></material>
    </visual>
    <collision name="link_2_upper_arm">
      <origin xyz="0.128 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><drake:capsule radius="0.05" length="0.256"/></geometry>
    </collision>
    <!-- link_2_elbow: J3 actuator housing on the elbow axis (link_2 z at x = 0.256) -->
    <visual name="link_2_elbow">
      <origin xyz="0.256 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.11"/></geometry>
      <material name="link_2_grey"><color rgba="0.85 0.85 0.85 1"/></material>
    </visual>
    <collision name="link_2_elbow">
      <origin xyz="0.256 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.11"/></geometry>
    </collision>
  </link>
  <link name="link_3">
    <!-- inertial: [DOC-PARAM] row 3, inertia moved to the COM -->
    <inertial>
      <origin xyz="0.000029 -0.090105 0.004039" rpy="0 0 0"/>
      <mass value="0.726"/>
      <inertia ixx="0.00135371098" ixy="1.09692933e-06" ixz="-2.28962894e-07" iyy="0.000360027773" iyz="-0.000219765153" izz="0.00133442799"/>
    </inertial>
    <!-- link_3_elbow: J3 output / elbow boss on the elbow axis (link_3 z) -->
    <visual name="link_3_elbow">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.11"/></geometry>
      <material name="link_3_grey"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="link_3_elbow">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.11"/></geometry>
    </collision>
    <!-- link_3_forearm: forearm tube elbow -> wrist centre (210 mm along link_3 -y) incl. the J4 actuator, phi 90 mm -->
    <visual name="link_3_forearm">
      <origin xyz="0 -0.105 0" rpy="1.5707963267948966 0 0"/>
      <geometry><drake:capsule radius="0.045" length="0.21"/></geometry>
      <material name="link_3_grey"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="link_3_forearm">
      <origin xyz="0 -0.105 0" rpy="1.5707963267948966 0 0"/>
      <geometry><drake:capsule radius="0.045" length="0.21"/></geometry>
    </collision>
  </link>
  <link name="link_4">
    <!-- inertial: [DOC-PARAM] row 4, inertia moved to the COM -->
    <inertial>
      <origin xyz="0.000007 -0.009486 -0.008041" rpy="0 0 0"/>
      <mass value="0.671"/>
      <inertia ixx="0.000690249301" ixy="-8.65555742e-07" ixz="-6.92768577e-07" iyy="0.000552849663" iyz="1.63968173e-05" izz="0.000425848572"/>
    </inertial>
    <!-- link_4_wrist: J4 output shell around the wrist centre, along the forearm axis (link_4 z) -->
    <visual name="link_4_wrist">
      <origin xyz="0 0 -0.030" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.045" length="0.06"/></geometry>
      <material name="link_4_grey"><color rgba="0.85 0.85 0.85 1"/></material>
    </visual>
    <collision name="link_4_wrist">
      <origin xyz="0 0 -0.030" rpy="0 0 0"/>
      <geometry><drake:capsule radius="0.045" length="0.06"/></geometry>
    </collision>
    <!-- link_4_j5: J5 actuator housing on the J5 axis (link_4 y) -->
    <visual name="link_4_j5">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
      <material name="link_4_grey"><color rgba="0.85 0.85 0.85 1"/></material>
    </visual>
    <collision name="link_4_j5">
      <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
    </collision>
  </link>
  <link name="link_5">
    <!-- inertial: [DOC-PARAM] row 5, inertia moved to the COM -->
    <inertial>
      <origin xyz="0.000032 -0.083769 0.002326" rpy="0 0 0"/>
      <mass value="0.647"/>
      <inertia ixx="0.000831945803" ixy="9.30646624e-07" ixz="-2.55842496e-07" iyy="0.000281763889" iyz="-0.000111830811" izz="0.000819610589"/>
    </inertial>
    <!-- link_5_j5: J5 output boss on the J5 axis (link_5 z) -->
    <visual name="link_5_j5">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
      <material name="link_5_grey"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="link_5_j5">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
    </collision>
    <!-- link_5_wrist_tube: wrist centre -> flange (172.5 mm along link_5 -y) incl. J6 and the 6-axis F/T sensor, phi 90 mm -->
    <visual name="link_5_wrist_tube">
      <origin xyz="0 -0.08625 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1725"/></geometry>
      <material name="link_5_grey"><color rgba="0.9 0.9 0.9 1"/></material>
    </visual>
    <collision name="link_5_wrist_tube">
      <origin xyz="0 -0.08625 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1725"/></geometry>
    </collision>
  </link>
  <link name="link_6">
    <!-- inertial: [DOC-PARAM] row 6 (6F: 0.248 kg incl. the F/T sensor; the vendor URDF's 0.144 kg is the B value), inertia moved to the COM -->
    <inertial>
      <origin xyz="-0.000426 0.000237 -0.027223" rpy="0 0 0"/>
      <mass value="0.248"/>
      <inertia ixx="0.000125039321" ixy="-3.80603858e-06" ixz="1.4080555e-06" iyy="0.000120780245" iyz="-7.12059048e-07" izz="0.000122561064"/>
    </inertial>
    <!-- link_6_flange: J6 rotor + F/T sensor output + tool flange: 50 mm behind the flange face, phi 90 mm -->
    <visual name="link_6_flange">
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.05"/></geometry>
      <material name="link_6_grey"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
    <collision name="link_6_flange">
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.05"/></geometry>
    </collision>
  </link>
  <joint name="joint_1" type="revolute">
    <origin xyz="0 0 0.2405" rpy="0 0 0"/>
    <parent link="base_link"/>
    <child link="link_1"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.106686068549906" upper="3.106686068549906" effort="60" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0 0 0" rpy="1.5707963267948966 -1.5707963267948966 0"/>
    <parent link="link_1"/>
    <child link="link_2"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.268928027592628" upper="2.268928027592628" effort="60" velocity="3.141592653589793"/>
  </joint>
  <joint name="joint_3" type="revolute">
    <origin xyz="0.256 0 0" rpy="0 0 1.5707963267948966"/>
    <parent link="link_2"/>
    <child link="link_3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.356194490192345" upper="2.356194490192345" effort="30" velocity="3.926990816987241"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin xyz="0 -0.21 0" rpy="1.5707963267948966 0 0"/>
    <parent link="link_3"/>
    <child link="link_4"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.106686068549906" upper="3.106686068549906" effort="10" velocity="3.926990816987241"/>
  </joint>
  <joint name="joint_5" type="revolute">
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="link_4"/>
    <child link="link_5"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.234021442552742" upper="2.234021442552742" effort="10" velocity="3.926990816987241"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <origin xyz="0 -0.1725 0" rpy="1.5707963267948966 0 0"/>
    <parent link="link_5"/>
    <child link="link_6"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10" velocity="3.926990816987241"/>
  </joint>
</robot>
