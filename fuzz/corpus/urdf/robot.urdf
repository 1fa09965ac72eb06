<?xml version="1.0"?>
<!-- Hand-made: a torso on a pelvis, one arm and a camera, every geometry kind. -->
<robot name="fuzz_bot">
  <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material>
  <link name="pelvis">
    <inertial><origin xyz="0 0 0.05"/><mass value="3.5"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><box size="0.2 0.3 0.1"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.1" length="0.2"/></geometry></collision>
  </link>
  <link name="torso">
    <inertial><mass value="7.2"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
    <visual><origin xyz="0 0 0.2" rpy="0.1 0 1.57"/><geometry><mesh filename="package://fuzz_bot/meshes/torso.STL" scale="1 1 1"/></geometry></visual>
    <collision><geometry><capsule radius="0.12" length="0.3"/></geometry></collision>
  </link>
  <link name="arm"><visual><geometry><sphere radius="0.05"/></geometry></visual></link>
  <link name="hand"/>
  <link name="camera"/>
  <joint name="waist_yaw_joint" type="revolute">
    <origin xyz="0 0 0.1" rpy="0 0 0"/><parent link="pelvis"/><child link="torso"/>
    <axis xyz="0 0 1"/><limit lower="-2.6" upper="2.6" effort="88" velocity="32"/>
  </joint>
  <joint name="shoulder_joint" type="continuous">
    <origin xyz="0 0.2 0.3"/><parent link="torso"/><child link="arm"/><axis xyz="0 1 0"/>
  </joint>
  <joint name="wrist_joint" type="prismatic">
    <parent link="arm"/><child link="hand"/><axis xyz="1 0 0"/><limit lower="0" upper="0.1" effort="5" velocity="1"/>
  </joint>
  <joint name="camera_joint" type="fixed">
    <origin xyz="0.1 0 0.4" rpy="0 0.3 0"/><parent link="torso"/><child link="camera"/>
  </joint>
  <mujoco><compiler meshdir="meshes"/></mujoco>
</robot>
