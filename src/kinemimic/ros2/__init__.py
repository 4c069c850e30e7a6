"""ROS 2 and Foxglove: motions as rosbag2 (MCAP) bags and back, the robot's frames, and a live Foxglove
WebSocket sink. Needs the ``ros`` extra (``rosbags``, ``foxglove-sdk``); no ROS installation."""

from kinemimic.ros2.bag import is_bag_path, read_motion, write_bag

__all__ = ["is_bag_path", "read_motion", "write_bag"]
