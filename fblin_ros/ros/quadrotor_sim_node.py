"""``quadrotor_sim``: the quadrotor (Q48)–(Q50) integrated with RK4; cmd_wrench → odom.

Subscribes ``cmd_wrench`` (geometry_msgs/WrenchStamped in ``base_link``: ``force.z`` is the
collective thrust ``u1`` [N], ``torque`` the body moments [N·m]; ``force.x``/``force.y`` are
ignored — rotors push along body z; a frame other than ``base_frame`` is rejected); publishes
``odom`` (nav_msgs/Odometry, REP-105: pose in ``odom_frame``, twist in ``base_frame``),
``/clock`` and ``/diagnostics``. With ``limits`` the thrust is clipped to ``[0, thrust_max]`` and
each moment to ``±torque_max``; ``motor_time_constant`` and ``drag`` switch on a first-order
motor lag and linear rotor drag (off by default). Until the first command arrives
``initial_command`` is held (hover thrust by default). The start is ``initial_state``, or — with
``start_on_reference`` — the flat state of the ``reference.*`` parameters (the controller's) at
t = 0 moved by ``initial_offset`` (x, y, z [m], heading [rad]). Modes ``lockstep`` /
``realtime``: see SimNode. Parameters and builders: :mod:`fblin_ros.params.quadrotor`.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry

from fblin_ros.params.quadrotor import (QUADROTOR_SIM_PARAMS, quadrotor_initial_state,
                                        quadrotor_plant_from_params)
from fblin_ros import topics
from fblin_ros.ros.quadrotor_node import odometry_message
from fblin_ros.ros.runner import run
from fblin_ros.ros.sim_node import SimNode


class QuadrotorSimNode(SimNode):
    """Quadrotor simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("quadrotor_sim", Odometry, topics.ODOM, WrenchStamped,
                         topics.CMD_WRENCH, extra_params=QUADROTOR_SIM_PARAMS, **node_kwargs)
        p = self.params
        self.plant = quadrotor_plant_from_params(p.values)
        self._odom = Odometry()
        self.start()
        self.get_logger().info(f"simulating the quadrotor from p0 = "
                               f"{np.round(self.x[:3], 6).tolist()} m, q0 = "
                               f"{np.round(self.x[6:10], 6).tolist()}, mode {p['mode']}")

    def initial_state(self) -> np.ndarray:
        return quadrotor_initial_state(self.params.values)

    def zero_command(self) -> np.ndarray:
        """Held until the first command: ``initial_command`` (hover by default)."""
        if self.params["initial_command"] == "hover":
            return np.array([self.plant.params.hover_thrust, 0.0, 0.0, 0.0])
        return np.zeros(4)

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
        w = msg.wrench
        return np.array([w.force.z, w.torque.x, w.torque.y, w.torque.z])


def main(args=None) -> int:
    return run(QuadrotorSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
