<?xml version="1.0"?>
<!--
  teleop: the keyboard control panel for human demonstrations. Each key press publishes one
  ViewAction (a camera twist in the optical frame) on /view_planner/action; Enter calls
  recorder/stop, Backspace or z recorder/discard. Run it next to sim.launch and ik.launch, in
  its own terminal (it reads the keyboard from this terminal's stdin):

    roslaunch harvest_view_planning teleop.launch
    (or: rosrun harvest_view_planning teleop)

  Watch the camera image with `/usr/lib/image_view/image_view image:=/camera/color/image_raw`, or in RViz.
-->
<launch>
  <arg name="config" default="$(find harvest_view_planning)/config/teleop.yaml" doc="teleop parameter file (step sizes, speed scale, recorder)"/>
  <arg name="linear_step" default="0.05" doc="translation speed of one key at speed scale 1, m/s"/>
  <arg name="angular_step" default="0.25" doc="rotation speed of one key at speed scale 1, rad/s"/>
  <arg name="recorder_ns" default="recorder" doc="namespace of the recorder's stop and discard Trigger services"/>
  <arg name="action_topic" default="view_planner/action" doc="where the ViewActions go"/>

  <node name="teleop" pkg="harvest_view_planning" type="teleop" output="screen">
    <rosparam command="load" file="$(arg config)"/>
    <param name="linear_step_mps" value="$(arg linear_step)"/>
    <param name="angular_step_rad_s" value="$(arg angular_step)"/>
    <param name="recorder_ns" value="$(arg recorder_ns)"/>
    <remap from="view_planner/action" to="$(arg action_topic)"/>
  </node>
</launch>
