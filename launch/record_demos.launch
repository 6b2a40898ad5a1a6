<?xml version="1.0"?>
<!--
  Record demonstrations: the simulated cell (sim.launch), ik_node, a demonstrator (the scripted
  expert or you at the teleop keyboard) and recorder_node writing one bag per episode.

  By hand (teleop): the recorder drives the scenes, Enter ends an episode, Backspace discards it:
    ./env.sh roslaunch harvest_view_planning record_demos.launch demonstrator:=teleop bag_dir:=$PWD/demos/bags
  (watch the camera with `/usr/lib/image_view/image_view image:=/camera/color/image_raw` or RViz; if the keyboard does not
  reach the teleop node, start it in its own terminal with `./env.sh teleop`), then convert the
  bags with `hvp dataset convert demos/bags` and its out option (see the README).
  Scripted: `hvp collect` with its ros option launches this file with demonstrator:=expert auto:=false.
-->
<launch>
  <arg name="demonstrator" default="expert" doc="expert (scripted, privileged) or teleop (keyboard in this terminal)"/>
  <arg name="bag_dir" default="$(env PWD)/demos/bags" doc="folder for the episode bags (absolute path)"/>
  <arg name="auto" default="$(eval arg('demonstrator') == 'teleop')" doc="the recorder resets scenes and opens episodes itself (true for teleop)"/>
  <arg name="seed" default="0" doc="scene seed (train split: below 1000000)"/>
  <arg name="crop" default="pepper" doc="crop of the scene"/>
  <arg name="occlusion" default="medium" doc="light, medium or heavy"/>
  <arg name="viewpoint" default="0" doc="first initial viewpoint (auto mode moves on by one per episode)"/>
  <arg name="width" default="640" doc="published image width"/>
  <arg name="height" default="480" doc="published image height"/>

  <include file="$(find harvest_view_planning)/launch/sim.launch">
    <arg name="seed" value="$(arg seed)"/>
    <arg name="crop" value="$(arg crop)"/>
    <arg name="occlusion" value="$(arg occlusion)"/>
    <arg name="viewpoint" value="$(arg viewpoint)"/>
    <arg name="width" value="$(arg width)"/>
    <arg name="height" value="$(arg height)"/>
  </include>
  <include file="$(find harvest_view_planning)/launch/ik.launch"/>

  <node if="$(eval demonstrator == 'expert')" name="expert_node" pkg="harvest_view_planning" type="expert_node" output="screen"/>
  <include if="$(eval demonstrator == 'teleop')" file="$(find harvest_view_planning)/launch/teleop.launch"/>

  <node name="recorder_node" pkg="harvest_view_planning" type="recorder_node" output="screen" required="true">
    <param name="bag_dir" value="$(arg bag_dir)"/>
    <param name="auto" value="$(arg auto)"/>
    <param name="demonstrator" value="$(arg demonstrator)"/>
    <param name="seed" value="$(arg seed)"/>
    <param name="crop" value="$(arg crop)"/>
    <param name="occlusion" value="$(arg occlusion)"/>
    <param name="viewpoint" value="$(arg viewpoint)"/>
  </node>
</launch>
