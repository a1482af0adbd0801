"""``planar_uav_sim``: the planar UAV (48)–(49) integrated with RK4; cmd_wrench → odom.

Subscribes ``cmd_wrench`` (geometry_msgs/WrenchStamped in ``base_link``: ``force.z`` is the thrust
``u1`` [N], ``torque.x`` the torque ``u2`` [N·m]; other components are ignored — the model is
planar; a frame other than ``base_frame`` is rejected); publishes ``odom`` (nav_msgs/Odometry,
REP-105: pose in ``odom_frame``, twist in ``base_frame``), ``/clock`` and ``/diagnostics``.
With ``limits`` the thrust is clipped to ``[0, thrust_max]`` and the torque to
``±torque_max`` before it acts. Until the first command arrives ``initial_command`` is held (hover
thrust ``m g`` by default, or zero). The start is ``initial_state`` (y, z, roll, ẏ, ż, roll_rate), or —
with ``start_on_reference`` — the flat state of the ``reference.*`` parameters at t = 0 (the same
parameters as ``planar_uav_controller``'s): the vehicle starts exactly on the trajectory.
Modes ``lockstep`` / ``realtime``: see SimNode; in realtime, ``command_timeout`` without a command
applies ``safe_action`` (``hover`` or ``zero``). The parameters, the plant's and the initial
state's builders are in :mod:`fblin_ros.params.planar_uav`.
"""
from __future__ import annotations

import numpy as np

from fblin_ros.params.planar_uav import (PLANAR_UAV_SIM_PARAMS, planar_uav_initial_state,
                                         planar_uav_plant_from_params)
from fblin_ros.plants.planar_uav import STATE_NAMES, state_to_odometry
from fblin_ros.ros.runner import run
from fblin_ros.ros.thrust_vectored import ThrustVectoredSimNode


class PlanarUAVSimNode(ThrustVectoredSimNode):
    """Planar-UAV simulation node (see the module docstring for topics and parameters)."""

    vehicle = "planar UAV"
    state_to_odometry = staticmethod(state_to_odometry)

    def __init__(self, **node_kwargs) -> None:
        super().__init__("planar_uav_sim", PLANAR_UAV_SIM_PARAMS, planar_uav_plant_from_params,
                         planar_uav_initial_state, **node_kwargs)

    def start_text(self) -> str:
        return f"x0 = {dict(zip(STATE_NAMES, np.round(self.x, 6).tolist()))}"


def main(args=None) -> int:
    return run(PlanarUAVSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
