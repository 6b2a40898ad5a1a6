<?xml version="1.0"?>
<!--
  The view-planning demo: the simulated cell (sim.launch: sim_node + robot_state_publisher),
  ik_node, planner_node with the shipped ACT checkpoint, and demo_node, which runs `episodes`
  test-split (or split:=val) episodes (the scenes, viewpoints and density of `hvp evaluate`), judges each by the
  simulator's ground truth (sim/target_visibility), and writes into out_dir: before/after
  pictures per episode, trajectories.png, episodes.csv and summary.json. The launch ends when
  demo_node is done (or at once when a node cannot start, e.g. a missing checkpoint).

    ./env.sh roslaunch harvest_view_planning demo.launch                  # headless, 3 pepper episodes
    ./env.sh roslaunch harvest_view_planning demo.launch rviz:=true record:=true episodes:=5
    ./env.sh roslaunch harvest_view_planning demo.launch seed:=0 first_episode:=3 episodes:=1 occlusion:=mixed

  `make demo` (hvp demo) runs this file and prints the summary.

  Restarts: ik_node and robot_state_publisher respawn (they hold no episode state); sim_node,
  planner_node and demo_node are required, so the launch ends with any of them. An episode in
  which ik_node dies is ended as a fault within ik_timeout and counted in summary.json's
  "faults", not judged as the planner's failure; the next episode waits for ik_node to be back.
  So is an episode in which ik_node loses its controller (nothing subscribes to command_topic
  any more: it refuses every action), at its first such refusal after an executed action, or
  after ik_timeout of them when none was executed.
-->
<launch>
  <arg name="episodes" default="3" doc="number of episodes"/>
  <arg name="split" default="test" doc="test (scenes from 1000000, the reported ones) or val (from 900000, the tuning split; hvp evaluate --ros --split val)"/>
  <arg name="seed" default="0" doc="first scene offset: episode i uses scene 1000000 (val: 900000) + seed + first_episode + i (as hvp evaluate's seed)"/>
  <arg name="first_episode" default="0" doc="start at this episode of the plan (episode k of hvp evaluate with the same seed = first_episode k)"/>
  <arg name="crop" default="pepper" doc="pepper, tomato, apple, orange, lemon, banana, strawberry, peach, eggplant, or all (the nine in turn)"/>
  <arg name="occlusion" default="mixed" doc="light, medium, heavy, or mixed (in turn, as hvp evaluate)"/>
  <arg name="density" default="0" doc="initial viewpoints on the cap; 0 = the test density (72); viewpoint i is wrapped modulo the scene's count"/>
  <arg name="max_steps" default="50" doc="step budget of one episode (10 Hz: 5 s); for rvp give about 1200 (hvp evaluate --ros does)"/>
  <arg name="planner" default="act" doc="act (the learned policy), rvp (the RVP-style next-best-view baseline) or random (a seeded random walk)"/>
  <arg name="max_views" default="50" doc="rvp: planning iterations per episode"/>
  <arg name="checkpoint" default="" doc="ACT checkpoint file (absolute path); empty = the shipped models/act_pepper.pt (optional: roslaunch --ros-args lists every arg with an empty default as required)"/>
  <arg name="out_dir" default="$(env PWD)/out/demo" doc="folder for the pictures, trajectories.png, episodes.csv and summary.json (absolute path)"/>
  <arg name="rviz" default="false" doc="open RViz with rviz/view_planning.rviz (needs rviz and a display; otherwise the demo runs headless and says so)"/>
  <arg name="record" default="false" doc="write a rosbag of the whole run (every topic) into bag_dir"/>
  <arg name="bag_dir" default="$(arg out_dir)/bags" doc="folder for record:=true's bag (absolute path; created if missing)"/>
  <arg name="width" default="640" doc="published camera image width (px; the policy resizes images of its 4:3 aspect)"/>
  <arg name="height" default="480" doc="published camera image height (px)"/>
  <arg name="real_time_factor" default="1.0" doc="pace simulated time to this multiple of the wall clock; 0 = as fast as possible"/>
  <arg name="episode_timeout" default="180" doc="wall-clock seconds after which an episode is ended as failed"/>
  <arg name="end_on_ideal" default="false" doc="end each episode at the first ideal view (judges only 'reached'); default: run on until the planner stops or max_steps, judging both 'reached' and 'stopped at ideal' (rvp always ends at the first ideal view)"/>
  <arg name="ik_timeout" default="1.0" doc="wall seconds a command may wait for ik_node's IkStatus before planner_node and demo_node end the episode as a fault; 0 = do not watch"/>
  <arg name="command_topic" default="arm_controller/command" doc="where ik_node sends its joint trajectories (sim_node's controller listens on arm_controller/command; another topic needs something that forwards them, else ik_node refuses every action and the episode ends as a fault)"/>
  <arg name="joint_states_topic" default="joint_states" doc="where ik_node reads the arm's joint states (sim_node publishes joint_states; another topic needs something that forwards them, else ik_node refuses every action and the episode ends as a fault)"/>
  <arg name="end_when_done" default="true" doc="end the whole launch when demo_node has written its results (false: the graph, demo_node included, stays up until Ctrl-C, e.g. for a rostest)"/>

  <include file="$(find harvest_view_planning)/launch/sim.launch">
    <arg name="seed" value="$(eval (900000 if arg('split') == 'val' else 1000000) + int(arg('seed')) + int(arg('first_episode')))"/>
    <arg name="crop" value="$(eval 'pepper' if arg('crop') == 'all' else arg('crop'))"/>
    <arg name="width" value="$(arg width)"/>
    <arg name="height" value="$(arg height)"/>
    <arg name="real_time_factor" value="$(arg real_time_factor)"/>
  </include>
  <include file="$(find harvest_view_planning)/launch/ik.launch">
    <arg name="command_topic" value="$(arg command_topic)"/>
    <arg name="joint_states_topic" value="$(arg joint_states_topic)"/>
  </include>
  <include file="$(find harvest_view_planning)/launch/planner.launch">
    <arg name="planner" value="$(arg planner)"/>
    <arg name="checkpoint" value="$(arg checkpoint)"/>
    <arg name="max_steps" value="$(arg max_steps)"/>
    <arg name="max_views" value="$(arg max_views)"/>
    <arg name="crop" value="$(eval 'pepper' if arg('crop') == 'all' else arg('crop'))"/>
    <arg name="autostart" value="false"/>
    <arg name="image_width" value="$(arg width)"/>
    <arg name="image_height" value="$(arg height)"/>
    <arg name="required" value="true"/>
    <arg name="ik_timeout" value="$(arg ik_timeout)"/>
  </include>

  <node name="demo_node" pkg="harvest_view_planning" type="demo_node" output="screen" required="$(arg end_when_done)">
    <param name="episodes" value="$(arg episodes)"/>
    <param name="split" value="$(arg split)"/>
    <param name="seed" value="$(arg seed)"/>
    <param name="first_episode" value="$(arg first_episode)"/>
    <param name="crop" value="$(arg crop)"/>
    <param name="occlusion" value="$(arg occlusion)"/>
    <param name="density" value="$(arg density)"/>
    <param name="max_steps" value="$(arg max_steps)"/>
    <param name="planner" value="$(arg planner)"/>
    <param name="checkpoint" value="$(arg checkpoint)"/>
    <param name="out_dir" value="$(arg out_dir)"/>
    <param name="episode_timeout_s" value="$(arg episode_timeout)"/>
    <param name="end_when_done" value="$(arg end_when_done)"/>
    <param name="end_on_ideal" value="$(arg end_on_ideal)"/>
    <param name="ik_timeout_s" value="$(arg ik_timeout)"/>
  </node>

  <node if="$(arg rviz)" name="rviz" pkg="harvest_view_planning" type="rviz_if_available" output="screen"
        args="-d $(find harvest_view_planning)/rviz/view_planning.rviz"/>

  <!-- bash creates bag_dir first: rosbag record does not. -->
  <node if="$(arg record)" name="demo_recorder" pkg="rosbag" type="record" output="screen"
        args="--all --lz4 --output-prefix=$(arg bag_dir)/demo"
        launch-prefix="bash -c 'mkdir -p &quot;$(arg bag_dir)&quot; &amp;&amp; exec &quot;$0&quot; &quot;$@&quot;'"/>
</launch>
