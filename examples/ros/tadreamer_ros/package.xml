<?xml version="1.0"?>
<!-- A minimal ROS 1 package so roslaunch can start `tadreamer ros` (docs/ros.md):
     export ROS_PACKAGE_PATH=/path/to/tadreamer/examples/ros:$ROS_PACKAGE_PATH -->
<package format="2">
  <name>tadreamer_ros</name>
  <version>0.1.0</version>
  <description>Starts the tadreamer ROS 1 node (the mission loop on live Odin1 topics).</description>
  <maintainer email="tadreamer@example.invalid">tadreamer</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
</package>
