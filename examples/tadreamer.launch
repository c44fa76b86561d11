<?xml version="1.0"?>
<!-- tadreamer on the robot: the mission loop as a ROS 1 node on the Odin1 topics (docs/ros.md).

     export ROS_PACKAGE_PATH=$PWD/examples/ros:$ROS_PACKAGE_PATH   # the tadreamer_ros package beside this file
     roslaunch examples/tadreamer.launch config:=$PWD/run.toml
     rostopic pub -1 /tadreamer/instruction std_msgs/String "data: 'Go to the spot just behind the red box.'"
     rostopic pub -1 /tadreamer/cancel std_msgs/Empty "{}"   # stop it at its next decision point

     With a recorded bag instead of the robot: sim_time:=true, and play the bag with its clock
     (rosbag play, option clock). -->
<launch>
  <arg name="config" doc="run config (TOML) with a [mission] table, as `tadreamer mission` reads it"/>
  <arg name="sim_time" default="false" doc="true when the clock comes from a bag played with its clock"/>
  <arg name="map_frame" default="map" doc="the frame plans are published in (tf must connect it to the odometry's)"/>
  <arg name="camera_frame" default="" doc="the camera's frame, the body of the loop (empty: the images' frame_id)"/>
  <!-- the Odin1 topics (the defaults of `tadreamer extract`) -->
  <arg name="cloud" default="/odin1/cloud_raw"/>
  <arg name="image" default="/odin1/image_undistort"/>
  <arg name="odometry" default="/odin1/odometry"/>
  <arg name="camera_info" default="/odin1/camera_info"/>
  <!-- the node's own inputs -->
  <arg name="instruction" default="/tadreamer/instruction" doc="std_msgs/String: starts a mission"/>
  <arg name="cancel" default="/tadreamer/cancel" doc="std_msgs/Empty: stops it at its next decision point"/>

  <param name="/use_sim_time" value="$(arg sim_time)"/>
  <node name="tadreamer" pkg="tadreamer_ros" type="tadreamer_node" args="--config $(arg config)"
        output="screen" required="false">
    <param name="map_frame" value="$(arg map_frame)"/>
    <param name="camera_frame" value="$(arg camera_frame)"/>
    <param name="execute_timeout_s" value="10.0"/>  <!-- wall s an execution step waits for odometry -->
    <param name="observe_timeout_s" value="60.0"/> <!-- wall s an observation waits for a usable cloud -->
    <param name="tf_tolerance_s" value="0.1"/>      <!-- how far a transform may lag a stamp -->
    <param name="queue" value="100"/>               <!-- clouds kept between two observations -->
    <remap from="/odin1/cloud_raw" to="$(arg cloud)"/>
    <remap from="/odin1/image_undistort" to="$(arg image)"/>
    <remap from="/odin1/odometry" to="$(arg odometry)"/>
    <remap from="/odin1/camera_info" to="$(arg camera_info)"/>
    <remap from="/tadreamer/instruction" to="$(arg instruction)"/>
    <remap from="/tadreamer/cancel" to="$(arg cancel)"/>
  </node>
</launch>
