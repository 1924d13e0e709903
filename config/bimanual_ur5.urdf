<?xml version="1.0"?>
<!-- Two UR5-class 6-DoF arms on a table (the example robot of config/robot.toml). Joint frames
     follow the UR5 kinematics of ur_description; masses and inertias are nominal, no meshes. -->
<robot name="bimanual_ur5">
  <link name="world"/>
  <link name="left_base_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_base_mount" type="fixed">
    <parent link="world"/><child link="left_base_link"/>
    <origin xyz="0.0 0.35 0" rpy="0 0 0"/>
  </joint>
  <link name="left_shoulder_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_shoulder_pan" type="revolute">
    <parent link="left_base_link"/><child link="left_shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.15" effort="150"/>
  </joint>
  <link name="left_upper_arm_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_shoulder_lift" type="revolute">
    <parent link="left_shoulder_link"/><child link="left_upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.570796327 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.15" effort="150"/>
  </joint>
  <link name="left_forearm_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_elbow" type="revolute">
    <parent link="left_upper_arm_link"/><child link="left_forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.15" effort="150"/>
  </joint>
  <link name="left_wrist_1_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_wrist_1" type="revolute">
    <parent link="left_forearm_link"/><child link="left_wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.570796327 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <link name="left_wrist_2_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_wrist_2" type="revolute">
    <parent link="left_wrist_1_link"/><child link="left_wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <link name="left_wrist_3_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="left_wrist_3" type="revolute">
    <parent link="left_wrist_2_link"/><child link="left_wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <link name="left_tool0">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.04" length="0.12"/></geometry></visual>
  </link>
  <joint name="left_tool_mount" type="fixed">
    <parent link="left_wrist_3_link"/><child link="left_tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.570796327 0 0"/>
  </joint>
  <link name="right_base_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_base_mount" type="fixed">
    <parent link="world"/><child link="right_base_link"/>
    <origin xyz="0.0 -0.35 0" rpy="0 0 0"/>
  </joint>
  <link name="right_shoulder_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_shoulder_pan" type="revolute">
    <parent link="right_base_link"/><child link="right_shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.15" effort="150"/>
  </joint>
  <link name="right_upper_arm_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_shoulder_lift" type="revolute">
    <parent link="right_shoulder_link"/><child link="right_upper_arm_link"/>
    <origin xyz="0 0.13585 0" rpy="0 1.570796327 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.15" effort="150"/>
  </joint>
  <link name="right_forearm_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_elbow" type="revolute">
    <parent link="right_upper_arm_link"/><child link="right_forearm_link"/>
    <origin xyz="0 -0.1197 0.425" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3.1416" upper="3.1416" velocity="3.15" effort="150"/>
  </joint>
  <link name="right_wrist_1_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_wrist_1" type="revolute">
    <parent link="right_forearm_link"/><child link="right_wrist_1_link"/>
    <origin xyz="0 0 0.39225" rpy="0 1.570796327 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <link name="right_wrist_2_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_wrist_2" type="revolute">
    <parent link="right_wrist_1_link"/><child link="right_wrist_2_link"/>
    <origin xyz="0 0.093 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <link name="right_wrist_3_link">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry></visual>
  </link>
  <joint name="right_wrist_3" type="revolute">
    <parent link="right_wrist_2_link"/><child link="right_wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-6.2832" upper="6.2832" velocity="3.2" effort="28"/>
  </joint>
  <link name="right_tool0">
    <inertial><mass value="1.0"/><origin xyz="0 0 0"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>
    <visual><geometry><cylinder radius="0.04" length="0.12"/></geometry></visual>
  </link>
  <joint name="right_tool_mount" type="fixed">
    <parent link="right_wrist_3_link"/><child link="right_tool0"/>
    <origin xyz="0 0.0823 0" rpy="-1.570796327 0 0"/>
  </joint>
</robot>
