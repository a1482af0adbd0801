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

from fblin_ros.params.quadrotor import (QUADROTOR_SIM_PARAMS, quadrotor_initial_state,
                                        quadrotor_plant_from_params)
from fblin_ros.plants.quadrotor import state_to_odometry
from fblin_ros.ros.runner import run
from fblin_ros.ros.thrust_vectored import ThrustVectoredSimNode


class QuadrotorSimNode(ThrustVectoredSimNode):
    """Quadrotor simulation node (see the module docstring for topics and parameters)."""

    vehicle = "quadrotor"
    state_to_odometry = staticmethod(state_to_odometry)

    def __init__(self, **node_kwargs) -> None:
        super().__init__("quadrotor_sim", QUADROTOR_SIM_PARAMS, quadrotor_plant_from_params,
                         quadrotor_initial_state, **node_kwargs)

    def start_text(self) -> str:
        return (f"p0 = {np.round(self.x[:3], 6).tolist()} m, q0 = "
                f"{np.round(self.x[6:10], 6).tolist()}")


def main(args=None) -> int:
    return run(QuadrotorSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
