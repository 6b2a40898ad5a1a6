<?xml version="1.0"?>
<!--
  The simulated harvest cell: sim_node (PyBullet world standing in for Gazebo) and Debian's
  robot_state_publisher for tf. Everything runs on simulated time from sim_node's /clock.

    roslaunch harvest_view_planning sim.launch crop:=tomato seed:=1000003

  Restarts: sim_node is required (a restarted simulator would lose the scene and send /clock
  backwards, so the launch ends with it); robot_state_publisher holds no state and respawns.
-->
<launch>
  <arg name="crop" default="pepper" doc="pepper, tomato, apple, orange, lemon, banana, strawberry, peach or eggplant"/>
  <arg name="seed" default="1000000" doc="scene seed; seeds >= 1000000 are the test split"/>
  <arg name="occlusion" default="medium" doc="light, medium or heavy"/>
  <arg name="viewpoint" default="0" doc="index of the occluded initial viewpoint; -1 = home pose"/>
  <arg name="disturbance" default="none" doc="plants that move in every scene: none, sway (leaves oscillate 1.5-3 cm), offset (the fruit drifts 3 cm after the first frame) or sway+offset; seeded per scene"/>
  <arg name="disturbance_m" default="0.03" doc="with a disturbance: how far the plants move (m), the fruit's drift and the leaves' amplitude; at most 0.2"/>
  <arg name="offset_start_s" default="0.1" doc="with offset: when the fruit starts to drift, in simulated seconds after each reset (later: when the arm is on its way); LO:HI: each scene draws its start in that range from its seed"/>
  <arg name="width" default="640" doc="published image width (px)"/>
  <arg name="height" default="480" doc="published image height (px)"/>
  <arg name="camera_rate" default="10.0" doc="camera frames per simulated second"/>
  <arg name="real_time_factor" default="1.0" doc="pace simulated time to this multiple of the wall clock; 0 = as fast as possible"/>
  <arg name="config" default="$(find harvest_view_planning)/config/sim.yaml" doc="sim_node parameter file"/>
  <arg name="max_density" default="200" doc="largest viewpoint density sim/reset accepts: a reset stops the simulation and /clock about 13 ms per lattice point (72: 0.9 s, 200: 2.8 s, 2000: 24 s on 2 cores); above it a reset is refused"/>

  <param name="/use_sim_time" value="true"/>
  <param name="robot_description" textfile="$(find harvest_view_planning)/urdf/ur5e_camera.urdf"/>

  <node name="sim_node" pkg="harvest_view_planning" type="sim_node" output="screen" required="true">
    <rosparam command="load" file="$(arg config)"/>
    <param name="crop" value="$(arg crop)"/>
    <param name="seed" value="$(arg seed)"/>
    <param name="occlusion" value="$(arg occlusion)"/>
    <param name="viewpoint" value="$(arg viewpoint)"/>
    <param name="disturbance" value="$(arg disturbance)"/>
    <param name="disturbance_m" value="$(arg disturbance_m)"/>
    <param name="offset_start_s" value="$(arg offset_start_s)"/>
    <param name="camera/width" value="$(arg width)"/>
    <param name="camera/height" value="$(arg height)"/>
    <param name="camera_rate_hz" value="$(arg camera_rate)"/>
    <param name="real_time_factor" value="$(arg real_time_factor)"/>
    <param name="max_density" value="$(arg max_density)"/>
  </node>

  <node name="robot_state_publisher" pkg="robot_state_publisher" type="robot_state_publisher" respawn="true">
    <param name="publish_frequency" value="50.0"/>
  </node>
</launch>
