"""The one list of fblin_ros executables: console script name → ``module:function``.

setup.py reads this file (without importing the package) to declare the console scripts, and
``fblin run`` starts a params file's node sections through it (``python -m module``), so the
bringup works the same from a venv and from a colcon install.
"""
NODES = {
    "computed_torque": "fblin_ros.ros.computed_torque_node:main",
    "manipulator_sim": "fblin_ros.ros.manipulator_sim_node:main",
    "pfl_controller": "fblin_ros.ros.pfl_node:main",
    "swingup_controller": "fblin_ros.ros.swingup_node:main",
    "unicycle_controller": "fblin_ros.ros.unicycle_node:main",
    "unicycle_sim": "fblin_ros.ros.unicycle_sim_node:main",
    "planar_uav_controller": "fblin_ros.ros.planar_uav_node:main",
    "planar_uav_sim": "fblin_ros.ros.planar_uav_sim_node:main",
    "quadrotor_controller": "fblin_ros.ros.quadrotor_node:main",
    "quadrotor_sim": "fblin_ros.ros.quadrotor_sim_node:main",
    "model_controller": "fblin_ros.ros.model_node:main",
    "model_sim": "fblin_ros.ros.model_sim_node:main",
    "recorder": "fblin_ros.ros.recorder_node:main",
    "link_faults": "fblin_ros.ros.link_faults_node:main",
}

#: the command-line tool (not a node)
TOOLS = {"fblin": "fblin_ros.cli:main"}
