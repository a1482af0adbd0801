"""The only package that imports rclpy: conversions, parameters, nodes, recorder, bringup."""
