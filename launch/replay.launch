<?xml version="1.0"?>
<!--
  A recorded run drives planner_node with no simulator and no arm: rosbag play publishes the
  bag's clock (use_sim_time true) and what the planner reads (colour, aligned depth, tf, and for
  rvp camera_info and joint_states), starting once planner_node subscribes to each, so the
  first frames are not played to a planner still loading its policy. Other topics of the bag
  (its recorded actions and states among them) are not played; the planner's ViewActions go
  out on /view_planner/action, stamped in the bag's time. Nothing moves: no ik_node, so
  ik_timeout is 0.

    roslaunch harvest_view_planning replay.launch bag:=$PWD/out/demo/bags/demo_2024-01-01-12-00-00.bag

  The launch ends when the bag has played (end_with_bag).
-->
<launch>
  <arg name="bag" doc="the bag to play (absolute path): demo.launch record:=true's, or an episode of recorder_node / hvp collect --bags"/>
  <arg name="planner" default="act" doc="act, rvp or random (as planner.launch)"/>
  <arg name="checkpoint" default="" doc="ACT checkpoint file; empty = the shipped models/act_pepper.pt (optional: roslaunch --ros-args lists every arg with an empty default as required)"/>
  <arg name="crop" default="pepper" doc="rvp: the crop whose fruit colour and size it looks for"/>
  <arg name="max_steps" default="1000" doc="step budget: the replay ends with the bag, not the planner"/>
  <arg name="use_stop_rule" default="false" doc="end the planner's episode when it considers the view reached (default: it acts until the bag ends)"/>
  <arg name="rate" default="1.0" doc="rosbag play's speed factor (its -r): 0.5 plays at half speed"/>
  <arg name="pause" default="false" doc="start rosbag play paused; rosservice call /play/pause_playback false starts it"/>
  <arg name="end_with_bag" default="true" doc="end the whole launch when rosbag play has played the bag (false: the graph stays up, e.g. for a rostest)"/>

  <include file="$(find harvest_view_planning)/launch/planner.launch">
    <arg name="use_sim_time" value="true"/>
    <arg name="planner" value="$(arg planner)"/>
    <arg name="checkpoint" value="$(arg checkpoint)"/>
    <arg name="crop" value="$(arg crop)"/>
    <arg name="max_steps" value="$(arg max_steps)"/>
    <arg name="use_stop_rule" value="$(arg use_stop_rule)"/>
    <arg name="autostart" value="true"/>
    <arg name="ik_timeout" value="0"/>
  </include>

  <!-- The topics option takes every word after it, so it comes last. A bag's own /clock is not
       played: rosbag play makes one from the bag's stamps. -->
  <arg name="pause_option" value="$(eval '--pause' if arg('pause') else '')" doc="(not to set) rosbag play's option for pause"/>
  <arg name="topics" value="$(eval '/camera/color/image_raw /camera/aligned_depth_to_color/image_raw /tf /tf_static' + (' /camera/color/camera_info /joint_states' if arg('planner') == 'rvp' else ''))"
       doc="(not to set) what the planner reads: rvp also camera_info and joint_states"/>
  <node name="play" pkg="rosbag" type="play" output="screen" required="$(arg end_with_bag)"
        args="--clock --wait-for-subscribers -r $(arg rate) $(arg pause_option) --bags=$(arg bag) --topics $(arg topics)"/>
</launch>
