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
Modes ``lockstep`` / ``realtime``: see SimNode.
"""
from __future__ import annotations

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry

from fblin_ros.laws.flatness import flat_state
from fblin_ros.plants.planar_uav import STATE_NAMES, PlanarUAV
from fblin_ros.params.spec import Param, one_of
from fblin_ros.ros.sim_node import SimNode
from fblin_ros.ros.planar_uav_node import (odometry_message, reference_from, reference_params,
                                           vehicle_from, vehicle_params)
from fblin_ros.ros.runner import run


class PlanarUAVSimNode(SimNode):
    """Planar-UAV simulation node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            *vehicle_params(), *reference_params(),
            Param("limits", True, "apply 0 ≤ u1 ≤ thrust_max, |u2| ≤ torque_max", kind="bool"),
            Param("initial_state", [0.0, 1.5, 0.0, 0.0, 0.0, 0.0], "x(0) = (y, z, roll, ẏ, ż, "
                  "roll_rate) [m, m, rad, m/s, m/s, rad/s]", kind="double_array"),
            Param("start_on_reference", False, "start on the reference's flat state at t = 0 "
                  "(plus initial_offset)", kind="bool"),
            Param("initial_offset", [0.0] * 6, "added to the flat start state", kind="double_array"),
            Param("initial_command", "hover", "command held until the first cmd_wrench arrives: "
                  "hover (u1 = m g, u2 = 0) | zero (rotors off)", kind="string",
                  check=one_of("hover", "zero")),
            Param("odom_frame", "odom", "frame of the pose", kind="string"),
            Param("base_frame", "base_link", "frame of the twist and of cmd_wrench", kind="string"),
        ]
        super().__init__("planar_uav_sim", Odometry, "odom", WrenchStamped, "cmd_wrench",
                         extra_params=specs, **node_kwargs)
        p = self.params
        self.plant = PlanarUAV(vehicle_from(p.values), limits=p["limits"])
        self._odom = Odometry()
        self.start()
        self.get_logger().info(f"simulating the planar UAV from x0 = "
                               f"{dict(zip(STATE_NAMES, np.round(self.x, 6).tolist()))}, "
                               f"mode {p['mode']}")

    def initial_state(self) -> np.ndarray:
        p = self.params
        if p["start_on_reference"]:
            ref, _ = reference_from(p.values)
            offset = np.asarray(p["initial_offset"], dtype=float)
            if offset.shape != (6,):
                raise ValueError(f"parameter 'initial_offset' needs 6 values {STATE_NAMES}, got "
                                 f"{offset.size}")
            t0 = getattr(ref, "t_start", 0.0)
            return flat_state(ref.derivatives(t0), self.plant.params).x + offset
        x0 = np.asarray(p["initial_state"], dtype=float)
        if x0.shape != (6,):
            raise ValueError(f"parameter 'initial_state' needs 6 values {STATE_NAMES}, got "
                             f"{x0.size}")
        return x0

    def zero_command(self) -> np.ndarray:
        """Held until the first command: ``initial_command`` (hover by default, so that a realtime
        sim started before its controller does not drop the vehicle)."""
        if self.params["initial_command"] == "hover":
            return np.array([self.plant.params.hover_thrust, 0.0])
        return np.zeros(2)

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
