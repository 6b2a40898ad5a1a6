<?xml version="1.0"?>
<!--
  planner_node: closes the loop at 10 Hz from colour + aligned depth + tf to ViewActions.
  On a real arm with a RealSense, remap the image topics (the defaults already follow
  realsense2_camera) and include ik.launch with command_topic set to the arm's trajectory topic.

  planner_node does not respawn: a restarted one (with autostart) would begin a new episode from
  wherever the arm stopped. When ik_node stops answering (each action's IkStatus is due within
  ik_timeout seconds of wall time), or when it refuses actions because nothing subscribes to its
  command_topic (the controller's node gone, its subscription closed: at once after an executed
  action, after ik_timeout of them before one), or because the arm does not follow its
  trajectories (a controller subscribed and stopped: ik_node tells it from joint_states, see
  ik.launch), or because the arm's joint_states stopped or two nodes publish them and disagree,
  the episode ends in state "fault" and no further actions go out.
-->
<launch>
  <arg name="planner" default="act" doc="act (the learned policy), rvp (the RVP-style next-best-view baseline: also reads camera/color/camera_info, joint_states, view_planner/ik_status) or random (a seeded random walk)"/>
  <arg name="checkpoint" default="" doc="ACT checkpoint file; empty = the shipped models/act_pepper.pt (optional: roslaunch --ros-args lists every arg with an empty default as required)"/>
  <arg name="rate" default="10.0" doc="control rate, Hz (simulated time under use_sim_time)"/>
  <arg name="max_steps" default="50" doc="step budget of one episode (commands at the control rate)"/>
  <arg name="max_views" default="50" doc="rvp: planning iterations per episode, each followed by an open-loop move (give it max_steps of about 1200)"/>
  <arg name="crop" default="pepper" doc="rvp: the crop whose fruit colour and size it looks for (view_planner/episode/crop overrides it per episode)"/>
  <arg name="autostart" default="true" doc="start as soon as images and tf arrive (else call planner/start); once only: an episode that ends (done, aborted, or a fault such as no controller on ik_node's command_topic for ik_timeout) waits for planner/start (or planner/reset: back to idle, from which autostart starts the next)"/>
  <arg name="use_stop_rule" default="true" doc="end the episode when the planner's actions stay small"/>
  <arg name="color_topic" default="camera/color/image_raw" doc="colour image (rgb8 or bgr8)"/>
  <arg name="depth_topic" default="camera/aligned_depth_to_color/image_raw" doc="depth aligned to colour (32FC1 m or 16UC1 mm)"/>
  <arg name="info_topic" default="camera/color/camera_info" doc="rvp: the colour camera's camera_info (its intrinsics)"/>
  <arg name="image_width" default="0" doc="the camera's image width: checked against the policy at start-up (0 = at the first image)"/>
  <arg name="image_height" default="0" doc="the camera's image height (with image_width)"/>
  <arg name="ik_timeout" default="1.0" doc="wall seconds an action may wait for ik_node's IkStatus before the episode ends as a fault (wall time: under real_time_factor 0 simulated time outruns ik_node's answers); 0 = do not watch (no ik_node, e.g. a bag replay)"/>
  <arg name="required" default="false" doc="end the whole launch when planner_node exits (e.g. it cannot load its checkpoint)"/>
  <arg name="use_sim_time" default="keep" doc="true: every node follows /clock (a simulator, or a bag played with rosbag play --clock: replay.launch sets it); false: wall time (a real arm); keep: leave /use_sim_time as it is (sim.launch sets it true, so demo.launch keeps it)"/>

  <param if="$(eval arg('use_sim_time') != 'keep')" name="/use_sim_time" type="bool" value="$(arg use_sim_time)"/>

  <node name="planner_node" pkg="harvest_view_planning" type="planner_node" output="screen" required="$(arg required)">
    <param name="planner" value="$(arg planner)"/>
    <param name="checkpoint" value="$(arg checkpoint)"/>
    <param name="rate_hz" value="$(arg rate)"/>
    <param name="max_steps" value="$(arg max_steps)"/>
    <param name="max_views" value="$(arg max_views)"/>
    <param name="crop" value="$(arg crop)"/>
    <param name="autostart" value="$(arg autostart)"/>
    <param name="use_stop_rule" value="$(arg use_stop_rule)"/>
    <param name="image_width" value="$(arg image_width)"/>
    <param name="image_height" value="$(arg image_height)"/>
    <param name="ik_timeout_s" value="$(arg ik_timeout)"/>
    <remap from="camera/color/image_raw" to="$(arg color_topic)"/>
    <remap from="camera/aligned_depth_to_color/image_raw" to="$(arg depth_topic)"/>
    <remap from="camera/color/camera_info" to="$(arg info_topic)"/>
  </node>
</launch>
