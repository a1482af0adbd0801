"""Bags: rosbag2-compatible MCAP writing (:mod:`.writer`) and streaming reading (:mod:`.reader`),
analysis and plots. ROS-free: ROS message objects to bytes and back (rclpy) are
:mod:`fblin_ros.ros.bag_io`'s."""
from fblin_ros.bag.reader import BagMessage, BagReader, ReadReport, TopicInfo
from fblin_ros.bag.records import BagError
from fblin_ros.bag.writer import BagWriter, qos_profile

__all__ = ["BagError", "BagMessage", "BagReader", "BagWriter", "ReadReport", "TopicInfo",
           "qos_profile"]
# analysis (numpy, scipy) is imported on use: fblin_ros.bag.analysis.analyze_bag
