"""``planar_uav_controller``: odom → cmd_wrench by dynamic feedback linearization, (56)–(57).

Topics (docs/architecture.md):
subscribes ``odom`` (nav_msgs/Odometry, REP-105: pose in ``odom``, twist in
``base_link``; world ``y, z`` and the roll about ``x`` carry the planar state) and ``waypoints``
(nav_msgs/Path: the points' world ``y, z`` become a minimum-snap trajectory from the current
reference — passed at the poses' stamps if all are set, else at ``path_average_speed``);
publishes ``cmd_wrench`` (geometry_msgs/WrenchStamped in ``base_link``: ``force.z = u1`` [N],
``torque.x = u2`` [N·m], stamped like the state it answers; a safe command carries the node's
clock) first, then

* ``~/reference`` trajectory_msgs/JointTrajectory, joints ``(y, z)``, one point: ``y_d, ẏ_d, ÿ_d``;
* ``~/error`` sensor_msgs/JointState, names ``(y, z, y_ddot, z_ddot)``: ``position = (e, ë)``,
  ``velocity = (ė, e⃛)`` — the linear error state ``z`` of the lecture, two chains of two;
* ``~/xi`` sensor_msgs/JointState, names ``(thrust, thrust_rate)``: ``position = ξ = (u1, u̇1)``
  [N, N/s], ``velocity = ξ̇``;
* ``/diagnostics``: ``thrust_guard`` (ξ1 at its floor: the law is near its singularity),
  ``thrust_saturated``, ``torque_saturated``, ``inverted``, stale or rejected states.

A reference the vehicle cannot fly (negative thrust on the upright branch, beyond ``thrust_max``
or ``torque_max``) is refused with the reason when ``refuse_infeasible`` (the node does not
start; a Path is ignored); otherwise it is flown saturated and reported. Bad or stale states give
the ``safe_mode`` command: ``hover`` (``u = (m g, 0)``) or ``zero``.

The parameters and the controller's builder are in :mod:`fblin_ros.params.planar_uav` (the
reference and vehicle sets are shared with ``planar_uav_sim``).
"""
from __future__ import annotations

import numpy as np
from nav_msgs.msg import Odometry, Path

from fblin_ros.params.planar_uav import (PLANAR_UAV_CONTROLLER_PARAMS, planar_uav_from_params,
                                         planar_uav_gains_from)
from fblin_ros.plants.planar_uav import odometry_to_state, state_to_odometry
from fblin_ros.references.minsnap import minimum_snap_through
from fblin_ros.ros.odometry_node import odometry_of, read_odometry_with
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import NEVER, Telemetry
from fblin_ros.ros.thrust_vectored import ThrustVectoredNode, path_stamps


def planar_uav_telemetry(node=None) -> Telemetry:
    """The node's telemetry layout: ``~/error`` names ``(y, z, y_ddot, z_ddot)`` with position
    ``(e, ë)`` and velocity ``(ė, e⃛)`` — entries ``(0, 1, 4, 5)`` and ``(2, 3, 6, 7)`` of
    ``z = (e, ė, ë, e⃛)``, each ``(y, z)`` — no effort; ``~/xi`` ``(thrust, thrust_rate)``."""
    return Telemetry(("y", "z"), ("y", "z", "y_ddot", "z_ddot"), (0, 1, 4, 5), (2, 3, 6, 7),
                     effort=NEVER, xi_names=("thrust", "thrust_rate"), node=node)


# -- message conversions (the arithmetic is in plants.planar_uav) ------------------------------
def odometry_message(t: float, x: np.ndarray, odom_frame: str = "odom",
                     base_frame: str = "base_link", msg: Odometry | None = None) -> Odometry:
    """The planar state ``x`` as REP-105 Odometry stamped ``t`` [s]."""
    return odometry_of(t, state_to_odometry(x), odom_frame, base_frame, msg)


def read_odometry(msg: Odometry) -> tuple[float, np.ndarray]:
    """``(t [s], x)`` of an Odometry message; ``StateError`` for NaN/inf or a zero quaternion."""
    return read_odometry_with(msg, odometry_to_state)


def path_points(msg: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """World ``(y, z)`` of each pose [m], and their stamps [s] if every pose has one."""
    if not msg.poses:
        raise ValueError("the Path has no poses")
    pts = np.array([(ps.pose.position.y, ps.pose.position.z) for ps in msg.poses], dtype=float)
    if not np.all(np.isfinite(pts)):
        raise ValueError("the Path has NaN or inf positions")
    return pts, path_stamps(msg)


class PlanarUAVNode(ThrustVectoredNode):
    """Planar-UAV controller node (see the module docstring for topics and parameters)."""

    vehicle = "planar UAV"
    odometry_to_state = staticmethod(odometry_to_state)

    def __init__(self, **node_kwargs) -> None:
        super().__init__("planar_uav_controller", PLANAR_UAV_CONTROLLER_PARAMS,
                         planar_uav_from_params, planar_uav_telemetry, **node_kwargs)

    def gains_from(self, values: dict):
        return planar_uav_gains_from(values)

    def path_reference(self, msg: Path, t_now: float, current: np.ndarray, average_speed: float):
        """The Path's world ``(y, z)`` by minimum snap (:func:`path_points`)."""
        pts, stamps = path_points(msg)
        return len(pts), minimum_snap_through(pts, self.controller_time(stamps), t_now=t_now,
                                              current=current, average_speed=average_speed)


def main(args=None) -> int:
    return run(PlanarUAVNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
