<?xml version="1.0"?>
<!--
  UR5e with a wrist-mounted RGB-D camera, as a plain URDF (Debian has no xacro).
  Kinematics are the published UR5e DH parameters, laid out as ur_description does:
    a     = (0, -0.425, -0.3922, 0, 0, 0) m
    d     = (0.1625, 0, 0, 0.1333, 0.0997, 0.0996) m
    alpha = (pi/2, 0, 0, pi/2, -pi/2, 0)
  `base` is the DH base frame (base_link rotated by pi about z, as on the real controller), so the
  DH formula gives base -> tool0. Joint limits +-2 pi (elbow +-pi), velocity limits 3.14 rad/s.
  The arm stands on a 0.70 m pedestal in `world` so the plant in front of it is within reach.
  camera_link follows realsense2_camera (x forward, y left, z up) and looks along tool0's z;
  camera_color_frame (the colour sensor, 15 mm along camera_link's y) is oriented as camera_link,
  and camera_color_optical_frame below it is z forward, x right, y down (REP 103), as the driver's.
  Geometry is simple primitives: enough for RViz and for PyBullet, nothing to download.
-->
<robot name="ur5e_camera">
  <material name="ur_grey"><color rgba="0.72 0.74 0.76 1"/></material>
  <material name="ur_blue"><color rgba="0.20 0.45 0.70 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="pedestal"><color rgba="0.35 0.35 0.38 1"/></material>

  <link name="world"/>

  <joint name="world_to_pedestal" type="fixed">
    <parent link="world"/>
    <child link="pedestal"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="pedestal">
    <visual>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><box size="0.30 0.30 0.70"/></geometry>
      <material name="pedestal"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><box size="0.30 0.30 0.70"/></geometry>
    </collision>
    <inertial><mass value="50.0"/><origin xyz="0 0 0.35"/><inertia ixx="2.4" ixy="0" ixz="0" iyy="2.4" iyz="0" izz="0.75"/></inertial>
  </link>

  <joint name="pedestal_to_base_link" type="fixed">
    <parent link="pedestal"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.70" rpy="0 0 0"/>
  </joint>
  <link name="base_link"/>

  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="base_link_inertia">
    <visual>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.09"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.09"/></geometry>
    </collision>
    <inertial><mass value="4.0"/><inertia ixx="0.00443" ixy="0" ixz="0" iyy="0.00443" iyz="0" izz="0.0072"/></inertial>
  </link>

  <!-- DH base frame; base -> tool0 is the textbook DH product. -->
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>
  <link name="base"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1625" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.14"/>
  </joint>
  <link name="shoulder_link">
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.13"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.13"/></geometry>
    </collision>
    <inertial><mass value="3.761"/><inertia ixx="0.0103" ixy="0" ixz="0" iyy="0.0103" iyz="0" izz="0.00666"/></inertial>
  </link>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.14"/>
  </joint>
  <link name="upper_arm_link">
    <visual>
      <origin xyz="0 0 0.138" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <visual>
      <origin xyz="-0.2125 0 0.138" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.045" length="0.425"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.2125 0 0.138" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.045" length="0.425"/></geometry>
    </collision>
    <inertial><mass value="8.058"/><origin xyz="-0.2125 0 0.138"/><inertia ixx="0.0151" ixy="0" ixz="0" iyy="0.133" iyz="0" izz="0.133"/></inertial>
  </link>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.14"/>
  </joint>
  <link name="forearm_link">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.11"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <visual>
      <origin xyz="-0.1961 0 0.015" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.038" length="0.3922"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.1961 0 0.015" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.038" length="0.3922"/></geometry>
    </collision>
    <inertial><mass value="2.846"/><origin xyz="-0.2 0 0.015"/><inertia ixx="0.004" ixy="0" ixz="0" iyy="0.037" iyz="0" izz="0.037"/></inertial>
  </link>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.3922 0 0.1333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.14"/>
  </joint>
  <link name="wrist_1_link">
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.1"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.1"/></geometry>
    </collision>
    <inertial><mass value="1.37"/><inertia ixx="0.0016" ixy="0" ixz="0" iyy="0.0016" iyz="0" izz="0.001"/></inertial>
  </link>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.0997 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.14"/>
  </joint>
  <link name="wrist_2_link">
    <visual>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.09"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.09"/></geometry>
    </collision>
    <inertial><mass value="1.3"/><inertia ixx="0.0016" ixy="0" ixz="0" iyy="0.0016" iyz="0" izz="0.001"/></inertial>
  </link>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0996 0" rpy="-1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.14"/>
  </joint>
  <link name="wrist_3_link">
    <visual>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.03"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.038" length="0.03"/></geometry>
    </collision>
    <inertial><mass value="0.365"/><inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0003"/></inertial>
  </link>

  <!-- ur_description's flange (x out of the wrist) and tool0 (z out of the wrist, at the flange). -->
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.570796326794897 -1.570796326794897"/>
  </joint>
  <link name="flange"/>
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.570796326794897 0 1.570796326794897"/>
  </joint>
  <link name="tool0"/>

  <!-- D435-sized camera on a short bracket, looking along tool0 z. -->
  <joint name="tool0-camera_link" type="fixed">
    <parent link="tool0"/>
    <child link="camera_link"/>
    <origin xyz="0 0 0.035" rpy="0 -1.570796326794897 0"/>
  </joint>
  <link name="camera_link">
    <visual>
      <origin xyz="-0.0125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.025 0.090 0.025"/></geometry>
      <material name="dark"/>
    </visual>
    <collision>
      <origin xyz="-0.0125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.025 0.090 0.025"/></geometry>
    </collision>
    <inertial><mass value="0.072"/><inertia ixx="0.00005" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.00005"/></inertial>
  </link>
  <!-- realsense2_camera's tree below camera_link: camera_color_frame (the colour sensor, oriented
       as camera_link) -> camera_color_optical_frame. ik_node and planner_node need the chain down
       to the optical frame in robot_description, so with a real camera keep these two here and
       start the driver with publish_tf:=false (README, "On a real UR5e and RealSense D435"). -->
  <joint name="camera_color_joint" type="fixed">
    <parent link="camera_link"/>
    <child link="camera_color_frame"/>
    <origin xyz="0 0.015 0" rpy="0 0 0"/>
  </joint>
  <link name="camera_color_frame"/>
  <joint name="camera_color_optical_joint" type="fixed">
    <parent link="camera_color_frame"/>
    <child link="camera_color_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.570796326794897 0 -1.570796326794897"/>
  </joint>
  <link name="camera_color_optical_frame"/>
</robot>
