<?xml version="1.0"?>
<!--
  ik_node: turns ViewAction commands on /view_planner/action into joint trajectories on
  /arm_controller/command (KDL, standing in for MoveIt). Include it next to sim.launch or a real
  arm's driver; remap arm_controller/command to the driver's trajectory topic (a
  joint_trajectory_controller: trajectories are stamped and list every queued waypoint ahead).
  Actions run back to back in time, so the camera never exceeds the speed limits below whatever
  the command rate; config/ik.yaml's queue section says how many may wait and which are dropped.
  Its kinematics come from robot_description (the one robot_state_publisher turns into tf: a
  calibrated camera mount is the one IK solves for), the packaged URDF when there is none.

  ik_node respawns: it keeps no state an episode needs (a fresh one reads joint_states;
  the controller finishes the last trajectory it was sent, within the limits, and holds). An
  episode it dies in is not resumed: planner_node and demo_node notice the missing IkStatus
  within ik_timeout (1 s) and end it as a fault; the next episode starts once it is back. While
  nothing subscribes to command_topic it refuses every action ("no controller subscribes to
  ..."): a trajectory then would be lost. A controller that subscribes and moves nothing (stopped:
  ur_robot_driver without External Control, a protective stop) is told from joint_states: 1 s
  after a trajectory asked the arm to move (follow/timeout_s in config/ik.yaml) it still stands,
  and every action is refused ("the arm does not follow the trajectories on ...") for a second
  (follow/retry_s), then sent again to see whether it follows. So is every action once no usable
  joint_states has arrived for 0.5 s (follow/joint_states_timeout_s: "no joint_states arrive on
  ..."): a motion planned from the last ones would start where the arm was then; and while two
  nodes publish joint_states that disagree (follow/joint_states_agree_rad: "two nodes publish
  ..."; a joint_state_publisher left running). planner_node and demo_node end such an episode as
  a fault too (their ik_timeout parameter).
-->
<launch>
  <arg name="config" default="$(find harvest_view_planning)/config/ik.yaml" doc="ik_node parameter file (limits, IK solver)"/>
  <arg name="max_linear_speed" default="0.10" doc="camera speed limit, m/s"/>
  <arg name="max_angular_speed" default="0.5" doc="camera angular speed limit, rad/s"/>
  <arg name="command_topic" default="arm_controller/command" doc="where joint trajectories go"/>
  <arg name="joint_states_topic" default="joint_states" doc="where the arm's joint states come from (ur_robot_driver and sim_node: joint_states); none usable for follow/joint_states_timeout_s (0.5 s) and every action is refused"/>
  <arg name="use_sim_time" default="keep" doc="true: every node follows /clock (a simulator, or a bag played with rosbag play --clock: replay.launch sets it); false: wall time (a real arm); keep: leave /use_sim_time as it is (sim.launch sets it true, so demo.launch keeps it)"/>

  <param if="$(eval arg('use_sim_time') != 'keep')" name="/use_sim_time" type="bool" value="$(arg use_sim_time)"/>

  <node name="ik_node" pkg="harvest_view_planning" type="ik_node" output="screen" respawn="true" respawn_delay="1">
    <rosparam command="load" file="$(arg config)"/>
    <param name="limits/max_linear_speed_mps" value="$(arg max_linear_speed)"/>
    <param name="limits/max_angular_speed_rad_s" value="$(arg max_angular_speed)"/>
    <remap from="arm_controller/command" to="$(arg command_topic)"/>
    <remap from="joint_states" to="$(arg joint_states_topic)"/>
  </node>
</launch>
