"""fblin_ros: feedback linearization, from the lecture to ROS 2 nodes.

Layers (imports point down): ``laws``, ``plants``, ``references``, ``symbolic`` and ``sim`` are
ROS-free; ``ros`` is the only package that imports rclpy; ``bag`` reads and writes MCAP.
"""
__version__ = "0.1.0"
