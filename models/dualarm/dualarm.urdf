<?xml version="1.0"?>
<robot name="dualarm">
  <material name="chassis"><color rgba="0.42 0.45 0.30 1"/></material>
  <material name="track"><color rgba="0.12 0.12 0.12 1"/></material>
  <material name="flipper"><color rgba="0.20 0.20 0.22 1"/></material>
  <material name="long"><color rgba="0.95 0.62 0.10 1"/></material>
  <material name="short"><color rgba="0.15 0.45 0.85 1"/></material>
  <material name="joint"><color rgba="0.30 0.30 0.32 1"/></material>
  <material name="finger"><color rgba="0.75 0.75 0.78 1"/></material>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0.19" rpy="0 0 0"/>
      <mass value="60"/>
      <inertia ixx="0.82" ixy="0" ixz="0" iyy="3.442" iyz="0" izz="3.778"/>
    </inertial>
    <visual><origin xyz="0 0 0.19" rpy="0 0 0"/><geometry><box size="0.8 0.34 0.22"/></geometry><material name="chassis"/></visual>
    <collision><origin xyz="0 0 0.19" rpy="0 0 0"/><geometry><box size="0.8 0.34 0.22"/></geometry></collision>
  </link>
  <link name="left_track_module">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="15"/>
      <inertia ixx="0.073" ixy="0" ixz="0" iyy="1.3105" iyz="0" izz="1.2625"/>
    </inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="1 0.1 0.22"/></geometry><material name="track"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="1 0.1 0.22"/></geometry></collision>
  </link>
  <joint name="left_track_mount" type="fixed">
    <parent link="base_link"/><child link="left_track_module"/>
    <origin xyz="0 0.22 0.11" rpy="0 0 0"/>
  </joint>
  <link name="left_sprocket_link">
    <inertial>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.00585267" ixy="0" ixz="0" iyy="0.00585267" iyz="0" izz="0.0081"/>
    </inertial>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.09" length="0.104"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.09" length="0.104"/></geometry></collision>
  </link>
  <joint name="left_track" type="continuous">
    <parent link="left_track_module"/><child link="left_sprocket_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="120" velocity="25"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="right_track_module">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="15"/>
      <inertia ixx="0.073" ixy="0" ixz="0" iyy="1.3105" iyz="0" izz="1.2625"/>
    </inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="1 0.1 0.22"/></geometry><material name="track"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><box size="1 0.1 0.22"/></geometry></collision>
  </link>
  <joint name="right_track_mount" type="fixed">
    <parent link="base_link"/><child link="right_track_module"/>
    <origin xyz="0 -0.22 0.11" rpy="0 0 0"/>
  </joint>
  <link name="right_sprocket_link">
    <inertial>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.00585267" ixy="0" ixz="0" iyy="0.00585267" iyz="0" izz="0.0081"/>
    </inertial>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.09" length="0.104"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.09" length="0.104"/></geometry></collision>
  </link>
  <joint name="right_track" type="continuous">
    <parent link="right_track_module"/><child link="right_sprocket_link"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="120" velocity="25"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="front_flippers_link">
    <inertial>
      <origin xyz="0.17 0.31 0" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.0068" ixy="0" ixz="0" iyy="0.0628" iyz="0" izz="0.0596"/>
    </inertial>
    <visual><origin xyz="0.17 0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry><material name="flipper"/></visual>
    <visual><origin xyz="0.17 -0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry><material name="flipper"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.055" length="0.68"/></geometry><material name="flipper"/></visual>
    <collision><origin xyz="0.17 0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry></collision>
    <collision><origin xyz="0.17 -0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.055" length="0.68"/></geometry></collision>
  </link>
  <joint name="front_flipper" type="revolute">
    <parent link="base_link"/><child link="front_flippers_link"/>
    <origin xyz="0.45 0 0.11" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.75" upper="1.75" effort="150" velocity="1"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="rear_flippers_link">
    <inertial>
      <origin xyz="0.17 0.31 0" rpy="0 0 0"/>
      <mass value="6"/>
      <inertia ixx="0.0068" ixy="0" ixz="0" iyy="0.0628" iyz="0" izz="0.0596"/>
    </inertial>
    <visual><origin xyz="0.17 0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry><material name="flipper"/></visual>
    <visual><origin xyz="0.17 -0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry><material name="flipper"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.055" length="0.68"/></geometry><material name="flipper"/></visual>
    <collision><origin xyz="0.17 0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry></collision>
    <collision><origin xyz="0.17 -0.31 0" rpy="0 0 0"/><geometry><box size="0.34 0.06 0.1"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.055" length="0.68"/></geometry></collision>
  </link>
  <joint name="rear_flipper" type="revolute">
    <parent link="base_link"/><child link="rear_flippers_link"/>
    <origin xyz="-0.45 0 0.11" rpy="0 0 3.14159"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.75" upper="1.75" effort="150" velocity="1"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_base">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>
  </link>
  <joint name="long_arm_mount" type="fixed">
    <parent link="base_link"/><child link="long_arm_base"/>
    <origin xyz="-0.15 0 0.3" rpy="0 0 0"/>
  </joint>
  <link name="long_arm_turret_link">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="8"/>
      <inertia ixx="0.0384" ixy="0" ixz="0" iyy="0.0384" iyz="0" izz="0.0576"/>
    </inertial>
    <visual><origin xyz="0 0 0.06" rpy="0 0 0"/><geometry><cylinder radius="0.12" length="0.12"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0.06" rpy="0 0 0"/><geometry><cylinder radius="0.12" length="0.12"/></geometry></collision>
  </link>
  <joint name="long_arm_turret" type="revolute">
    <parent link="long_arm_base"/><child link="long_arm_turret_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="150" velocity="1"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_upper_arm_link">
    <inertial>
      <origin xyz="0 0 0.375" rpy="0 0 0"/>
      <mass value="5"/>
      <inertia ixx="0.236906" ixy="0" ixz="0" iyy="0.236906" iyz="0" izz="0.0050625"/>
    </inertial>
    <visual><origin xyz="0 0 0.375" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.75"/></geometry><material name="long"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.05625" length="0.117"/></geometry><material name="long"/></visual>
    <collision><origin xyz="0 0 0.375" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.75"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.05625" length="0.117"/></geometry></collision>
  </link>
  <joint name="long_arm_shoulder" type="revolute">
    <parent link="long_arm_turret_link"/><child link="long_arm_upper_arm_link"/>
    <origin xyz="0 0 0.16" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="200" velocity="0.8"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_forearm_link">
    <inertial>
      <origin xyz="0 0 0.26" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.068683" ixy="0" ixz="0" iyy="0.068683" iyz="0" izz="0.002166"/>
    </inertial>
    <visual><origin xyz="0 0 0.26" rpy="0 0 0"/><geometry><cylinder radius="0.038" length="0.52"/></geometry><material name="long"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.0494" length="0.0988"/></geometry><material name="long"/></visual>
    <collision><origin xyz="0 0 0.26" rpy="0 0 0"/><geometry><cylinder radius="0.038" length="0.52"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.0494" length="0.0988"/></geometry></collision>
  </link>
  <joint name="long_arm_elbow" type="revolute">
    <parent link="long_arm_upper_arm_link"/><child link="long_arm_forearm_link"/>
    <origin xyz="0 0 0.75" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="120" velocity="1"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_wrist1_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.000900595" ixy="0" ixz="0" iyy="0.000900595" iyz="0" izz="0.000467856"/>
    </inertial>
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.0342" length="0.1"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><cylinder radius="0.0342" length="0.1"/></geometry></collision>
  </link>
  <joint name="long_arm_wrist1" type="revolute">
    <parent link="long_arm_forearm_link"/><child link="long_arm_wrist1_link"/>
    <origin xyz="0 0 0.52" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="30" velocity="2"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_wrist2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.000309487" ixy="0" ixz="0" iyy="0.000309487" iyz="0" izz="0.000309487"/>
    </inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.03591"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 0 0.05749" rpy="0 0 0"/><geometry><cylinder radius="0.01539" length="0.05342"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.03591"/></geometry></collision>
    <collision><origin xyz="0 0 0.05749" rpy="0 0 0"/><geometry><cylinder radius="0.01539" length="0.05342"/></geometry></collision>
  </link>
  <joint name="long_arm_wrist2" type="revolute">
    <parent link="long_arm_wrist1_link"/><child link="long_arm_wrist2_link"/>
    <origin xyz="0 0 0.14104" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="30" velocity="2"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_hand_link">
    <inertial>
      <origin xyz="0 0 0.1092" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00112667" ixy="0" ixz="0" iyy="0.000593333" iyz="0" izz="0.00138667"/>
    </inertial>
    <visual><origin xyz="0 0 0.1092" rpy="0 0 0"/><geometry><box size="0.08 0.12 0.05"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 -0.054 0.1842" rpy="0 0 0"/><geometry><box size="0.064 0.012 0.1"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0.1092" rpy="0 0 0"/><geometry><box size="0.08 0.12 0.05"/></geometry></collision>
    <collision><origin xyz="0 -0.054 0.1842" rpy="0 0 0"/><geometry><box size="0.064 0.012 0.1"/></geometry></collision>
  </link>
  <joint name="long_arm_wrist3" type="revolute">
    <parent link="long_arm_wrist2_link"/><child link="long_arm_hand_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="20" velocity="2.5"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_finger_link">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="8.45333e-05" ixy="0" ixz="0" iyy="0.000117467" iyz="0" izz="3.53333e-05"/>
    </inertial>
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><box size="0.064 0.012 0.1"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><box size="0.064 0.012 0.1"/></geometry></collision>
  </link>
  <joint name="long_arm_gripper" type="prismatic">
    <parent link="long_arm_hand_link"/><child link="long_arm_finger_link"/>
    <origin xyz="0 0.054 0.1342" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.08" effort="60" velocity="0.1"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="long_arm_tool">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>
  </link>
  <joint name="long_arm_tool_joint" type="fixed">
    <parent link="long_arm_hand_link"/><child link="long_arm_tool"/>
    <origin xyz="0 0 0.2092" rpy="0 0 0"/>
  </joint>
  <link name="short_arm_base">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>
  </link>
  <joint name="short_arm_mount" type="fixed">
    <parent link="base_link"/><child link="short_arm_base"/>
    <origin xyz="0.28 0 0.3" rpy="0 0 0"/>
  </joint>
  <link name="short_arm_yaw_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="3.2"/>
      <inertia ixx="0.00562667" ixy="0" ixz="0" iyy="0.00562667" iyz="0" izz="0.00784"/>
    </inertial>
    <visual><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.08"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.07" length="0.08"/></geometry></collision>
  </link>
  <joint name="short_arm_yaw" type="revolute">
    <parent link="short_arm_base"/><child link="short_arm_yaw_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="40" velocity="1.5"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_upper_arm_link">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0109287" ixy="0" ixz="0" iyy="0.0109287" iyz="0" izz="0.001024"/>
    </inertial>
    <visual><origin xyz="0 0 0.125" rpy="0 0 0"/><geometry><cylinder radius="0.032" length="0.25"/></geometry><material name="short"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.0832"/></geometry><material name="short"/></visual>
    <collision><origin xyz="0 0 0.125" rpy="0 0 0"/><geometry><cylinder radius="0.032" length="0.25"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.04" length="0.0832"/></geometry></collision>
  </link>
  <joint name="short_arm_shoulder" type="revolute">
    <parent link="short_arm_yaw_link"/><child link="short_arm_upper_arm_link"/>
    <origin xyz="0 0 0.12" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.2" upper="2.2" effort="60" velocity="1.5"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_forearm_link">
    <inertial>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.0038452" ixy="0" ixz="0" iyy="0.0038452" iyz="0" izz="0.0004704"/>
    </inertial>
    <visual><origin xyz="0 0 0.095" rpy="0 0 0"/><geometry><cylinder radius="0.028" length="0.19"/></geometry><material name="short"/></visual>
    <visual><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.0364" length="0.0728"/></geometry><material name="short"/></visual>
    <collision><origin xyz="0 0 0.095" rpy="0 0 0"/><geometry><cylinder radius="0.028" length="0.19"/></geometry></collision>
    <collision><origin xyz="0 0 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.0364" length="0.0728"/></geometry></collision>
  </link>
  <joint name="short_arm_elbow" type="revolute">
    <parent link="short_arm_upper_arm_link"/><child link="short_arm_forearm_link"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="40" velocity="1.8"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_wrist1_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.32"/>
      <inertia ixx="0.00022147" ixy="0" ixz="0" iyy="0.00022147" iyz="0" izz="0.000101606"/>
    </inertial>
    <visual><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.0252" length="0.08"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><cylinder radius="0.0252" length="0.08"/></geometry></collision>
  </link>
  <joint name="short_arm_wrist1" type="revolute">
    <parent link="short_arm_forearm_link"/><child link="short_arm_wrist1_link"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="10" velocity="2.5"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_wrist2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.24"/>
      <inertia ixx="6.72126e-05" ixy="0" ixz="0" iyy="6.72126e-05" iyz="0" izz="6.72126e-05"/>
    </inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.02646"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 0 0.04894" rpy="0 0 0"/><geometry><cylinder radius="0.01134" length="0.05252"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.02646"/></geometry></collision>
    <collision><origin xyz="0 0 0.04894" rpy="0 0 0"/><geometry><cylinder radius="0.01134" length="0.05252"/></geometry></collision>
  </link>
  <joint name="short_arm_wrist2" type="revolute">
    <parent link="short_arm_wrist1_link"/><child link="short_arm_wrist2_link"/>
    <origin xyz="0 0 0.11024" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="2.1" effort="10" velocity="2.5"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_hand_link">
    <inertial>
      <origin xyz="0 0 0.1052" rpy="0 0 0"/>
      <mass value="0.32"/>
      <inertia ixx="0.000312" ixy="0" ixz="0" iyy="0.000192" iyz="0" izz="0.000312"/>
    </inertial>
    <visual><origin xyz="0 0 0.1052" rpy="0 0 0"/><geometry><box size="0.06 0.09 0.06"/></geometry><material name="joint"/></visual>
    <visual><origin xyz="0 -0.039 0.1752" rpy="0 0 0"/><geometry><box size="0.048 0.012 0.08"/></geometry><material name="joint"/></visual>
    <collision><origin xyz="0 0 0.1052" rpy="0 0 0"/><geometry><box size="0.06 0.09 0.06"/></geometry></collision>
    <collision><origin xyz="0 -0.039 0.1752" rpy="0 0 0"/><geometry><box size="0.048 0.012 0.08"/></geometry></collision>
  </link>
  <joint name="short_arm_wrist3" type="revolute">
    <parent link="short_arm_wrist2_link"/><child link="short_arm_hand_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.14159" upper="3.14159" effort="8" velocity="3"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_finger_link">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.04"/>
      <inertia ixx="2.18133e-05" ixy="0" ixz="0" iyy="2.90133e-05" iyz="0" izz="8.16e-06"/>
    </inertial>
    <visual><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><box size="0.048 0.012 0.08"/></geometry><material name="finger"/></visual>
    <collision><origin xyz="0 0 0.04" rpy="0 0 0"/><geometry><box size="0.048 0.012 0.08"/></geometry></collision>
  </link>
  <joint name="short_arm_gripper" type="prismatic">
    <parent link="short_arm_hand_link"/><child link="short_arm_finger_link"/>
    <origin xyz="0 0.039 0.1352" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.06" effort="30" velocity="0.1"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <link name="short_arm_tool">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.001"/><inertia ixx="1e-07" ixy="0" ixz="0" iyy="1e-07" iyz="0" izz="1e-07"/></inertial>
  </link>
  <joint name="short_arm_tool_joint" type="fixed">
    <parent link="short_arm_hand_link"/><child link="short_arm_tool"/>
    <origin xyz="0 0 0.1952" rpy="0 0 0"/>
  </joint>
</robot>
