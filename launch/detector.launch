<?xml version="1.0"?>
<!--
  detector_node: fruit detections (harvest_view_planning/Detection2DArray) on a camera's colour
  images, and an annotated image for RViz while someone subscribes to it.

    roslaunch harvest_view_planning sim.launch &
    roslaunch harvest_view_planning detector.launch
    rostopic echo /camera/color/detections

  On a real RealSense the default topic names already match; remap color_topic otherwise.
  Train another model with `hvp detect train` and pass it as model:=/path/to/detector.pt.
-->
<launch>
  <arg name="model" default="" doc="detector model file; empty = the shipped models/detector.pt (optional: roslaunch --ros-args lists every arg with an empty default as required)"/>
  <arg name="min_score" default="0.25" doc="report detections at least this confident (0-1)"/>
  <arg name="max_detections" default="20" doc="at most this many detections per image"/>
  <arg name="max_rate" default="10.0" doc="detect on at most this many images per second (ROS time); 0 = every image"/>
  <arg name="yolo" default="false" doc="true: model is an Ultralytics YOLO weights file of your own (the optional extra: make yolo; AGPL-3.0)"/>
  <arg name="yolo_imgsz" default="320" doc="yolo: the model's input size in pixels"/>
  <arg name="yolo_classes" default="" doc="yolo: the class names that are fruit, space-separated (optional; empty = every class)"/>
  <arg name="color_topic" default="camera/color/image_raw" doc="colour image in (rgb8, bgr8, rgba8 or bgra8)"/>
  <arg name="detections_topic" default="camera/color/detections" doc="Detection2DArray out"/>
  <arg name="image_topic" default="camera/color/detections_image" doc="annotated rgb8 image out (published while subscribed)"/>

  <node name="detector_node" pkg="harvest_view_planning" type="detector_node" output="screen">
    <param name="model" value="$(arg model)"/>
    <param name="min_score" value="$(arg min_score)"/>
    <param name="max_detections" value="$(arg max_detections)"/>
    <param name="max_rate_hz" value="$(arg max_rate)"/>
    <param name="yolo" value="$(arg yolo)"/>
    <param name="yolo_imgsz" value="$(arg yolo_imgsz)"/>
    <param name="yolo_classes" value="$(arg yolo_classes)" type="str"/>
    <remap from="camera/color/image_raw" to="$(arg color_topic)"/>
    <remap from="camera/color/detections" to="$(arg detections_topic)"/>
    <remap from="camera/color/detections_image" to="$(arg image_topic)"/>
  </node>
</launch>
