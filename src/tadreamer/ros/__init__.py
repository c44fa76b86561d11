"""On the robot: the mission loop behind a ROS 1 node (``tadreamer ros``, docs/ros.md).

Three ROS-free modules (:mod:`~tadreamer.ros.tf_buffer`, :mod:`~tadreamer.ros.convert`,
:mod:`~tadreamer.ros.live_world`) and one rospy layer (:mod:`~tadreamer.ros.node`, imported only
when the node runs), so a ROS 2 adapter is one more such layer.
"""
