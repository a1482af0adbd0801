"""ros2 launch fblin_ros fblin.launch.py params:=two_link_computed_torque

For colcon users with a full ROS 2 install (the launch package is not on PyPI, so ``fblin run``
is the venv equivalent). Starts one node per section of the params file — the same rule as
``fblin run`` (fblin_ros.ros.bringup.node_sections) — each with the file as its params file.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from fblin_ros.ros.bringup import node_sections, resolve_params_file


def _nodes(context):
    params = resolve_params_file(LaunchConfiguration("params").perform(context))
    return [Node(package="fblin_ros", executable=name, name=name, parameters=[str(params)],
                 output="screen", emulate_tty=True) for name in node_sections(params)]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("params", default_value="two_link_computed_torque",
                              description="params file path or shipped config name"),
        OpaqueFunction(function=_nodes),
    ])
