"""``quadrotor_controller``: odom → cmd_wrench by dynamic feedback linearization, (Q51)–(Q57).

Topics (docs/architecture.md):
subscribes ``odom`` (nav_msgs/Odometry, REP-105: pose in ``odom``, twist in
``base_link``) and ``waypoints`` (nav_msgs/Path: the poses' positions and headings — the yaw of
each orientation — become a minimum-snap trajectory of ``(x, y, z, ψ)`` from the current
reference, continuous to snap; passed at the poses' stamps if all are set, else at
``path_average_speed``); publishes ``cmd_wrench`` (geometry_msgs/WrenchStamped in ``base_link``:
``force.z = u1`` [N], ``torque`` = body moments [N·m], stamped like the state it answers; a safe
command carries the node's clock) first, then

* ``~/reference`` trajectory_msgs/JointTrajectory, joints ``(x, y, z, yaw)``, one point:
  ``y_d, ẏ_d, ÿ_d``;
* ``~/error`` sensor_msgs/JointState, names ``(x, y, z, yaw, x_ddot, y_ddot, z_ddot)``:
  ``position = (e, ë)``, ``velocity = (ė, e⃛)`` — the linear error state ``z`` of ``ż = A z``
  (``ë``, ``e⃛`` of the position only: the heading's chain has order 2);
* ``~/xi`` sensor_msgs/JointState, names ``(thrust, thrust_rate)``: ``position = ξ = (u1, u̇1)``
  [N, N/s], ``velocity = ξ̇``;
* ``/diagnostics``: ``thrust_guard`` (ξ1 at its floor: near the singularity u1 = 0),
  ``tilt_guard`` (beyond ``tilt_max``: near R33 = 0), ``thrust_saturated``, ``torque_saturated``,
  ``inverted``, stale or rejected states.

A reference the vehicle cannot fly (negative thrust, beyond ``thrust_max``, ``tilt_max`` or
``torque_max``) is refused with the time and the reason when ``refuse_infeasible`` (the node does
not start; a Path is ignored and reported); otherwise it is flown saturated and reported. Bad or
stale states give the ``safe_mode`` command: ``hover`` (``u = (m g, 0, 0, 0)``) or ``zero``.

The parameters and the controller's builder are in :mod:`fblin_ros.params.quadrotor` (the
reference and vehicle sets are shared with ``quadrotor_sim``).
"""
from __future__ import annotations

import numpy as np
from nav_msgs.msg import Odometry, Path

from fblin_ros.laws.quadrotor import Z_INDEX, augmented_closed_loop_matrix
from fblin_ros.params.quadrotor import (QUADROTOR_CONTROLLER_PARAMS, quadrotor_from_params,
                                        quadrotor_gains_from)
from fblin_ros.plants.quadrotor import (odometry_to_state, rotation_matrix, state_to_odometry,
                                        yaw_of)
from fblin_ros.references.minsnap import minimum_snap_with_yaw
from fblin_ros.ros.odometry_node import odometry_of, read_odometry_with
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import NEVER, Telemetry
from fblin_ros.ros.thrust_vectored import ThrustVectoredNode, path_stamps

ERROR_NAMES = ("x", "y", "z", "yaw", "x_ddot", "y_ddot", "z_ddot")


def quadrotor_telemetry(node=None) -> Telemetry:
    """The node's telemetry layout: ``~/error`` names :data:`ERROR_NAMES` with position
    ``(e, ë)`` and velocity ``(ė, e⃛)`` picked from ``z`` (:data:`fblin_ros.laws.quadrotor.Z_ORDER`),
    no effort; ``~/xi`` ``(thrust, thrust_rate)``."""
    pos = [Z_INDEX[(i, 0)] for i in range(4)] + [Z_INDEX[(i, 2)] for i in range(3)]
    vel = [Z_INDEX[(i, 1)] for i in range(4)] + [Z_INDEX[(i, 3)] for i in range(3)]
    return Telemetry(("x", "y", "z", "yaw"), ERROR_NAMES, pos, vel, effort=NEVER,
                     xi_names=("thrust", "thrust_rate"), node=node)


# -- message conversions (the arithmetic is in plants.quadrotor) --------------------------------
def odometry_message(t: float, x: np.ndarray, odom_frame: str = "odom",
                     base_frame: str = "base_link", msg: Odometry | None = None) -> Odometry:
    """The state ``x`` as REP-105 Odometry stamped ``t`` [s]."""
    return odometry_of(t, state_to_odometry(x), odom_frame, base_frame, msg)


def read_odometry(msg: Odometry) -> tuple[float, np.ndarray]:
    """``(t [s], x)`` of an Odometry message; ``StateError`` for NaN/inf or a zero quaternion."""
    return read_odometry_with(msg, odometry_to_state)


def path_poses(msg: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Positions (K, 3) [m], headings (K,) [rad] (the ZYX yaw of each orientation; a zero
    quaternion counts as heading 0) and the stamps [s] if every pose has one."""
    if not msg.poses:
        raise ValueError("the Path has no poses")
    pts = np.array([(ps.pose.position.x, ps.pose.position.y, ps.pose.position.z)
                    for ps in msg.poses], dtype=float)
    quats = np.array([(ps.pose.orientation.x, ps.pose.orientation.y, ps.pose.orientation.z,
                       ps.pose.orientation.w) for ps in msg.poses], dtype=float)
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(quats))):
        raise ValueError("the Path has NaN or inf positions or orientations")
    yaws = np.array([yaw_of(rotation_matrix(*q)) if q @ q > 1e-12 else 0.0 for q in quats])
    return pts, yaws, path_stamps(msg)


class QuadrotorNode(ThrustVectoredNode):
    """Quadrotor controller node (see the module docstring for topics and parameters)."""

    vehicle = "quadrotor"
    odometry_to_state = staticmethod(odometry_to_state)

    def __init__(self, **node_kwargs) -> None:
        super().__init__("quadrotor_controller", QUADROTOR_CONTROLLER_PARAMS,
                         quadrotor_from_params, quadrotor_telemetry, **node_kwargs)

    def gains_from(self, values: dict):
        return quadrotor_gains_from(values)

    def candidate_closed_loop(self, gains) -> np.ndarray | None:
        """New gains' closed loop, with the disturbance observer's errors where the law runs
        one (:func:`~fblin_ros.laws.quadrotor.augmented_closed_loop_matrix`): the loop the
        sampled check must hold."""
        observer = getattr(self.controller, "observer", None)
        if observer is None:
            return super().candidate_closed_loop(gains)
        return augmented_closed_loop_matrix(gains, observer)

    def path_reference(self, msg: Path, t_now: float, current: np.ndarray, average_speed: float):
        """The Path's positions and headings by minimum snap of ``(x, y, z, ψ)``
        (:func:`path_poses`)."""
        pts, yaws, stamps = path_poses(msg)
        return len(pts), minimum_snap_with_yaw(pts, yaws, self.controller_time(stamps),
                                               t_now=t_now, current=current,
                                               average_speed=average_speed)


def main(args=None) -> int:
    return run(QuadrotorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
