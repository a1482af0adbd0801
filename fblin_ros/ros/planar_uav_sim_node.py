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
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry

from fblin_ros.params.planar_uav import (PLANAR_UAV_SIM_PARAMS, planar_uav_initial_state,
                                         planar_uav_plant_from_params)
from fblin_ros.plants.planar_uav import STATE_NAMES
from fblin_ros import topics
from fblin_ros.ros.planar_uav_node import odometry_message
from fblin_ros.ros.runner import run
from fblin_ros.ros.sim_node import SimNode


class PlanarUAVSimNode(SimNode):
    """Planar-UAV simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("planar_uav_sim", Odometry, topics.ODOM, WrenchStamped,
                         topics.CMD_WRENCH, extra_params=PLANAR_UAV_SIM_PARAMS, **node_kwargs)
        p = self.params
        self.plant = planar_uav_plant_from_params(p.values)
        self._odom = Odometry()
        self.start()
        self.get_logger().info(f"simulating the planar UAV from x0 = "
                               f"{dict(zip(STATE_NAMES, np.round(self.x, 6).tolist()))}, "
                               f"mode {p['mode']}")

    def initial_state(self) -> np.ndarray:
        return planar_uav_initial_state(self.params.values)

    def zero_command(self) -> np.ndarray:
        """Held until the first command: ``initial_command`` (hover by default, so that a realtime
        sim started before its controller does not drop the vehicle)."""
        if self.params["initial_command"] == "hover":
            return np.array([self.plant.params.hover_thrust, 0.0])
        return np.zeros(2)

    def safe_action(self, x: np.ndarray) -> np.ndarray:
        """After ``command_timeout`` (realtime): ``hover`` thrust and zero torque, or ``zero``."""
        u = np.zeros(self.plant.n_u)
        if self.params["safe_action"] == "hover":
            u[0] = self.plant.params.hover_thrust
        return u

    def state_message(self, t: float, x: np.ndarray) -> Odometry:
        return odometry_message(t, x, self.params["odom_frame"], self.params["base_frame"],
                                self._odom)

    def parse_command(self, msg: WrenchStamped) -> np.ndarray:
        frame = msg.header.frame_id
        if frame and frame != self.params["base_frame"]:
            raise ValueError(f"cmd_wrench must be in '{self.params['base_frame']}', got frame "
                             f"'{frame}'")
        return np.array([msg.wrench.force.z, msg.wrench.torque.x])


def main(args=None) -> int:
    return run(PlanarUAVSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
