<?xml version="1.0"?>
<!-- arm4: seed-003 desktop arm, Dynamixel MX-28 servos. Generated geometry;
     units m, rad. Camera frame is optical (z forward, x right, y down). -->
<robot name="arm4">
  <link name="base_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.3"/>
      <inertia ixx="3.00e-05" iyy="3.00e-05" izz="3.00e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.0225"/><geometry><box size="0.08 0.08 0.045"/></geometry>
      <material name="base_link_mat"><color rgba="0.2 0.2 0.2 1"/></material></visual>
  </link>
  <link name="waist_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.08"/>
      <inertia ixx="8.00e-06" iyy="8.00e-06" izz="8.00e-06" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.04 0.05 0.06"/></geometry>
      <material name="waist_link_mat"><color rgba="0.2 0.2 0.2 1"/></material></visual>
  </link>
  <link name="upper_arm_link">
    <inertial><origin xyz="0 0 0.08"/><mass value="0.1"/>
      <inertia ixx="1.00e-05" iyy="1.00e-05" izz="1.00e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.08"/><geometry><box size="0.03 0.04 0.16"/></geometry>
      <material name="upper_arm_link_mat"><color rgba="0.2 0.2 0.2 1"/></material></visual>
  </link>
  <link name="forearm_link">
    <inertial><origin xyz="0.08 0 0"/><mass value="0.1"/>
      <inertia ixx="1.00e-05" iyy="1.00e-05" izz="1.00e-05" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.08 0 0"/><geometry><box size="0.16 0.03 0.03"/></geometry>
      <material name="forearm_link_mat"><color rgba="0.2 0.2 0.2 1"/></material></visual>
  </link>
  <link name="wrist_link">
    <inertial><origin xyz="0.03 0 0"/><mass value="0.09"/>
      <inertia ixx="9.00e-06" iyy="9.00e-06" izz="9.00e-06" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.035 0 0"/><geometry><box size="0.07 0.04 0.035"/></geometry>
      <material name="wrist_link_mat"><color rgba="0.2 0.2 0.2 1"/></material></visual>
  </link>
  <joint name="waist" type="revolute">
    <parent link="base_link"/><child link="waist_link"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="2.5" velocity="4.0"/>
  </joint>
  <joint name="shoulder" type="revolute">
    <parent link="waist_link"/><child link="upper_arm_link"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.8" upper="1.8" effort="2.5" velocity="4.0"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="upper_arm_link"/><child link="forearm_link"/>
    <origin xyz="0 0 0.16" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="2.4" effort="2.5" velocity="4.0"/>
  </joint>
  <joint name="wrist_pitch" type="revolute">
    <parent link="forearm_link"/><child link="wrist_link"/>
    <origin xyz="0.16 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="2.5" velocity="4.0"/>
  </joint>
  <link name="gripper_finger_link">
    <inertial><origin xyz="0 0 0"/><mass value="0.02"/>
      <inertia ixx="2.00e-06" iyy="2.00e-06" izz="2.00e-06" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0.08 0 0"/><geometry><box size="0.04 0.005 0.02"/></geometry>
      <material name="gripper_finger_link_mat"><color rgba="0.8 0.8 0.8 1"/></material></visual>
  </link>
  <joint name="gripper" type="prismatic">
    <parent link="wrist_link"/><child link="gripper_finger_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.05" effort="2.5" velocity="0.05"/>
  </joint>
  <link name="tool">
    <inertial><origin xyz="0 0 0"/><mass value="0.0"/>
      <inertia ixx="0.00e+00" iyy="0.00e+00" izz="0.00e+00" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="wrist_link"/><child link="tool"/>
    <origin xyz="0.1 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <link name="camera">
    <inertial><origin xyz="0 0 0"/><mass value="0.0"/>
      <inertia ixx="0.00e+00" iyy="0.00e+00" izz="0.00e+00" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="camera_joint" type="fixed">
    <parent link="wrist_link"/><child link="camera"/>
    <origin xyz="0.05 0 0.035" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
</robot>
