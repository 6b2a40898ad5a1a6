<?xml version="1.0"?>
<package format="3">
  <name>harvest_view_planning</name>
  <version>0.1.0</version>
  <description>
    Viewpoint planning for robotic harvesting under occlusion: a PyBullet harvest world standing in
    for Gazebo, a KDL inverse-kinematics node standing in for MoveIt, expert demonstrations recorded
    with rosbag, and an ACT (Action Chunking with Transformers) policy that moves an arm-mounted
    RGB-D camera at 10 Hz until the target fruit is fully in view.
  </description>
  <maintainer email="maintainers@harvest-view-planning.org">harvest_view_planning maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>catkin</buildtool_depend>
  <buildtool_depend condition="$ROS_PYTHON_VERSION == 3">python3-setuptools</buildtool_depend>

  <build_depend>message_generation</build_depend>
  <exec_depend>message_runtime</exec_depend>

  <depend>std_msgs</depend>
  <depend>std_srvs</depend>
  <depend>geometry_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>trajectory_msgs</depend>
  <depend>visualization_msgs</depend>

  <exec_depend>rospy</exec_depend>
  <exec_depend>rosbag</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>roslaunch</exec_depend>
  <exec_depend>cv_bridge</exec_depend>
  <exec_depend>message_filters</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>python3-pykdl</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-h5py</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- optional: rviz (launch/rviz.launch; the demo runs without it), image_view to watch the camera -->

  <test_depend>rostest</test_depend>
  <test_depend>rosgraph</test_depend>
  <test_depend>python3-pytest</test_depend>
</package>
