"""Identification of an arm's dynamic parameters from recorded data (``fblin identify``):
:mod:`.core` the least squares on the joint-torque regressor, base parameters and physical
consistency; :mod:`.bag` the samples of a bag; :mod:`.urdf` the corrected URDF. No rclpy."""
