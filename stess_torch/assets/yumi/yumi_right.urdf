<?xml version="1.0"?>
<!-- ABB YuMi (IRB 14000), right arm with servo gripper, written for stess_torch from
     the YuMi fact sheet in docs/protocol.md (joint origins, limits, speeds). Geometry is primitive:
     collision = spheres only (the same spheres feed the avoidance tasks and PyBullet),
     visual = cylinders/boxes/spheres. Inertials are plausible placeholders.
     Frames: world = yumi_base_link; yumi_body sits 0.1 m above it.
     gripper_r_tcp is the fingertip TCP, 114.2 mm from the flange along its z axis
     (gripper_r_base is 7 mm out and only yawed by pi, so the TCP is 0.1072 m along its z).
     Collision spheres: 0.055-0.06 m at the shoulder, 0.05-0.045 on the upper arm/forearm,
     0.04-0.035 at the wrist (the last wrist sphere sits on joint 6's axis and also covers the
     flange, so yumi_link_7_r has none), two 0.044 m spheres over the ~0.05x0.06x0.08 m gripper
     body, two 0.01 m spheres per finger (pad at the finger frame's x = 0, body towards -x).
     Base and torso carry no collision geometry: they are static and rest on the table, so a
     table plane would read as a permanent contact; keep obstacles out of the torso.
     Spheres on consecutive links overlap; PyBullet does not self-collide links by default. -->
<robot name="yumi_right">
  <material name="white"><color rgba="0.92 0.92 0.92 1"/></material>
  <material name="grey"><color rgba="0.55 0.57 0.6 1"/></material>
  <material name="dark"><color rgba="0.18 0.18 0.2 1"/></material>
  <material name="black"><color rgba="0.05 0.05 0.05 1"/></material>

  <link name="yumi_base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual>
      <origin xyz="-0.05 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.4 0.5 0.1"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="yumi_base_joint" type="fixed">
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <parent link="yumi_base_link"/>
    <child link="yumi_body"/>
  </joint>
  <link name="yumi_body">
    <inertial>
      <origin xyz="-0.05 0 0.2" rpy="0 0 0"/>
      <mass value="15.0"/>
      <inertia ixx="0.5" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="-0.07 0 0.18" rpy="0 0 0"/>
      <geometry><box size="0.26 0.34 0.36"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="-0.02 0 0.4" rpy="0 0 0"/>
      <geometry><box size="0.16 0.16 0.08"/></geometry>
      <material name="white"/>
    </visual>
  </link>
  <joint name="yumi_joint_1_r" type="revolute">
    <origin xyz="0.05355 -0.0725 0.41492" rpy="-0.9795 -0.5682 -2.3155"/>
    <parent link="yumi_body"/>
    <child link="yumi_link_1_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.94087979" upper="2.94087979" effort="36" velocity="3.141592654"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_1_r">
    <inertial>
      <origin xyz="0.015 0 0.05" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0.015 0 0.05" rpy="0 0.291457 0.000000"/>
      <geometry><cylinder radius="0.05" length="0.10440"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0525"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.015 0 0.07" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.03 0 0.1" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="yumi_joint_2_r" type="revolute">
    <origin xyz="0.03 0 0.1" rpy="1.5707963267948966 0 0"/>
    <parent link="yumi_link_1_r"/>
    <child link="yumi_link_2_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.504547477" upper="0.7592182246" effort="36" velocity="3.141592654"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_2_r">
    <inertial>
      <origin xyz="-0.015 0.086415 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="-0.015 0.086415 0" rpy="0 1.570796 1.742665"/>
      <geometry><cylinder radius="0.048" length="0.17541"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0504"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="-0.01 0.05761 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.02 0.11522 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.03 0.17283 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="yumi_joint_7_r" type="revolute">
    <origin xyz="-0.03 0.17283 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="yumi_link_2_r"/>
    <child link="yumi_link_3_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.94087979" upper="2.94087979" effort="36" velocity="3.141592654"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_3_r">
    <inertial>
      <origin xyz="-0.02094 0 0.039365" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="-0.02094 0 0.039365" rpy="0 0.488876 3.141593"/>
      <geometry><cylinder radius="0.045" length="0.08918"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0473"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.02094 0 0.03936" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.04188 0 0.07873" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="yumi_joint_3_r" type="revolute">
    <origin xyz="-0.04188 0 0.07873" rpy="1.5707963267948966 -1.5707963267948966 0"/>
    <parent link="yumi_link_3_r"/>
    <child link="yumi_link_4_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.155481626" upper="1.396263402" effort="36" velocity="3.141592654"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_4_r">
    <inertial>
      <origin xyz="0.02025 0.082305 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0.02025 0.082305 0" rpy="0 1.570796 1.329552"/>
      <geometry><cylinder radius="0.04" length="0.16952"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.042"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.0135 0.05487 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.027 0.10974 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.0405 0.16461 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
  </link>
  <joint name="yumi_joint_4_r" type="revolute">
    <origin xyz="0.0405 0.16461 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="yumi_link_4_r"/>
    <child link="yumi_link_5_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-5.061454831" upper="5.061454831" effort="36" velocity="6.981317008"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_5_r">
    <inertial>
      <origin xyz="-0.0135 0 0.050195" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="-0.0135 0 0.050195" rpy="0 0.262734 3.141593"/>
      <geometry><cylinder radius="0.036" length="0.10396"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0378"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.0135 0 0.0502" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.027 0 0.10039" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
  </link>
  <joint name="yumi_joint_5_r" type="revolute">
    <origin xyz="-0.027 0 0.10039" rpy="1.5707963267948966 0 0"/>
    <parent link="yumi_link_5_r"/>
    <child link="yumi_link_6_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.535889742" upper="2.408554368" effort="36" velocity="6.981317008"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_6_r">
    <inertial>
      <origin xyz="0.0135 0.0145 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0.0135 0.0145 0" rpy="0 1.570796 0.821097"/>
      <geometry><cylinder radius="0.033" length="0.03962"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0347"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.0135 0.0145 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.027 0.029 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.038"/></geometry>
    </collision>
  </link>
  <joint name="yumi_joint_6_r" type="revolute">
    <origin xyz="0.027 0.029 0" rpy="-1.5707963267948966 0 0"/>
    <parent link="yumi_link_6_r"/>
    <child link="yumi_link_7_r"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.996803987" upper="3.996803987" effort="36" velocity="6.981317008"/>
    <dynamics damping="0.5"/>
  </joint>
  <link name="yumi_link_7_r">
    <inertial>
      <origin xyz="0 0 0.0035" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0015" rpy="0 0.000000 0.000000"/>
      <geometry><cylinder radius="0.032" length="0.01700"/></geometry>
      <material name="grey"/>
    </visual>
  </link>
  <joint name="gripper_r_joint_base" type="fixed">
    <origin xyz="0 0 0.007" rpy="0 0 3.1415926535897931"/>
    <parent link="yumi_link_7_r"/>
    <child link="gripper_r_base"/>
  </joint>
  <link name="gripper_r_base">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.23"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0005"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.08"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><sphere radius="0.044"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><sphere radius="0.044"/></geometry>
    </collision>
  </link>
  <joint name="gripper_r_joint" type="prismatic">
    <origin xyz="0 -0.0065 0.0837" rpy="0 0 0"/>
    <parent link="gripper_r_base"/>
    <child link="gripper_r_finger_r"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.025" effort="20" velocity="2"/>
  </joint>
  <link name="gripper_r_finger_r">
    <inertial>
      <origin xyz="-0.005 0 0.012" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1e-05" ixy="0" ixz="0" iyy="1e-05" iyz="0" izz="1e-05"/>
    </inertial>
    <visual>
      <origin xyz="-0.005 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.025"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="-0.005 0 0.007" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.005 0 0.018" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
  <joint name="gripper_r_joint_m" type="prismatic">
    <origin xyz="0 0.0065 0.0837" rpy="0 0 3.1415926535897931"/>
    <parent link="gripper_r_base"/>
    <child link="gripper_r_finger_l"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.025" effort="20" velocity="2"/>
  </joint>
  <link name="gripper_r_finger_l">
    <inertial>
      <origin xyz="-0.005 0 0.012" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1e-05" ixy="0" ixz="0" iyy="1e-05" iyz="0" izz="1e-05"/>
    </inertial>
    <visual>
      <origin xyz="-0.005 0 0.0125" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.025"/></geometry>
      <material name="black"/>
    </visual>
    <collision>
      <origin xyz="-0.005 0 0.007" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
    <collision>
      <origin xyz="-0.005 0 0.018" rpy="0 0 0"/>
      <geometry><sphere radius="0.01"/></geometry>
    </collision>
  </link>
  <joint name="gripper_r_tcp_joint" type="fixed">
    <origin xyz="0 0 0.1072" rpy="0 0 0"/>
    <parent link="gripper_r_base"/>
    <child link="gripper_r_tcp"/>
  </joint>
  <link name="gripper_r_tcp">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/>
    </inertial>
  </link>
</robot>
