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
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path

from fblin_ros.bag.encoders import stamped_six_template
from fblin_ros.laws.quadrotor import Z_INDEX
from fblin_ros.params.quadrotor import (QUADROTOR_CONTROLLER_PARAMS, quadrotor_from_params,
                                        quadrotor_gains_from)
from fblin_ros.plants.quadrotor import (odometry_to_state, rotation_matrix, state_to_odometry,
                                        yaw_of)
from fblin_ros.references.minsnap import minimum_snap_with_yaw
from fblin_ros import topics
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import (StateError, odometry_state_cdr, sec_to_stamp, stamp_msg,
                                       stamp_pair, stamp_to_sec)
from fblin_ros.ros.diagnostics import WARN
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import NEVER, Telemetry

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
    msg = msg or Odometry()
    msg.header.stamp = sec_to_stamp(t)
    msg.header.frame_id = odom_frame
    msg.child_frame_id = base_frame
    (px, py, pz), (qx, qy, qz, qw), (vx, vy, vz), (wx, wy, wz) = state_to_odometry(x)
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = px, py, pz
    q.x, q.y, q.z, q.w = qx, qy, qz, qw
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = vx, vy, vz
    ang.x, ang.y, ang.z = wx, wy, wz
    return msg


def read_odometry(msg: Odometry) -> tuple[float, np.ndarray]:
    """``(t [s], x)`` of an Odometry message; ``StateError`` for NaN/inf or a zero quaternion."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    try:
        x = odometry_to_state((p.x, p.y, p.z), (q.x, q.y, q.z, q.w), (lin.x, lin.y, lin.z),
                              (ang.x, ang.y, ang.z))
    except ValueError as exc:
        raise StateError(str(exc)) from None
    return stamp_to_sec(msg.header.stamp), x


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
    stamps = np.array([stamp_to_sec(ps.header.stamp) for ps in msg.poses])
    return pts, yaws, (stamps if np.all(stamps > 0) else None)


class QuadrotorNode(ControllerNode):
    """Quadrotor controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("quadrotor_controller", Odometry, topics.ODOM,
                         extra_params=QUADROTOR_CONTROLLER_PARAMS, **node_kwargs)
        p = self.params
        self.controller = quadrotor_from_params(p.values)  # refuses an infeasible reference
        report = self.controller.reference_report
        if not report.ok:
            self.get_logger().warning(f"reference needs more than the vehicle has, flying it "
                                      f"saturated: {report.reason}")
        self.cmd_pub = self.create_publisher(WrenchStamped, topics.CMD_WRENCH, CONTROL_QOS)
        self.path_sub = self.create_subscription(Path, topics.WAYPOINTS, self._on_path, 10)
        self.telemetry = quadrotor_telemetry(node=self)
        self._cmd = WrenchStamped()
        self._cmd.header.frame_id = p["base_frame"]
        # message_io cdr: the command's bytes from a template (rclpy's, tested equal)
        self._cmd_cdr = stamped_six_template(p["base_frame"]) if self.cdr_io else None
        self._stamp = None
        self.get_logger().info(
            f"quadrotor DFL: {p['reference.type']} reference, thrust {report.thrust_range[0]:.3g}"
            f"..{report.thrust_range[1]:.3g} N, tilt up to {np.degrees(report.tilt_peak):.1f}° "
            f"needed; closed-loop eigenvalues "
            f"{np.round(np.unique(self.controller.gains.eigenvalues()), 4).tolist()}")

    def gains_from(self, values: dict):
        return quadrotor_gains_from(values)

    def parse_state(self, msg: Odometry):
        t, x = read_odometry(msg)
        self._stamp = msg.header.stamp
        return t, x

    def parse_state_cdr(self, buf: bytes):
        t, x, stamp = odometry_state_cdr(buf, odometry_to_state)
        self._stamp = stamp  # the command carries it
        return t, x, stamp

    def publish_command(self, u: np.ndarray, stamp=None) -> None:
        if stamp is None:
            stamp = self._stamp
        tpl = self._cmd_cdr
        if tpl is not None:
            wrench = (0.0, 0.0, float(u[0]), float(u[1]), float(u[2]), float(u[3]))
            self.cmd_pub.publish(tpl.fill(stamp_pair(stamp) if stamp is not None else (0, 0),
                                          wrench))
            return
        c = self._cmd
        if stamp is not None:
            c.header.stamp = stamp_msg(stamp)
        c.wrench.force.z = float(u[0])
        tq = c.wrench.torque
        tq.x, tq.y, tq.z = float(u[1]), float(u[2]), float(u[3])
        self.cmd_pub.publish(c)

    def publish_safe_command(self) -> None:
        """``controller.safe_command(safe_mode)``: hover ``(m g, 0, 0, 0)`` or zero, stamped with
        the node's clock (it answers no valid state)."""
        self.publish_command(self.controller.safe_command(self.params["safe_mode"]),
                             self.get_clock().now().to_msg())

    def _on_path(self, msg: Path) -> None:
        ctl = self.controller
        if self.t0 is None or ctl.t_last is None:
            self.get_logger().warning("waypoints ignored: no state received yet")
            return
        t_now = ctl.t_last
        try:
            pts, yaws, stamps = path_poses(msg)
            if stamps is not None:
                stamps = stamps - self.t0
            ref = minimum_snap_with_yaw(pts, yaws, stamps, t_now=t_now,
                                        current=ctl.reference.derivatives(t_now),
                                        average_speed=self.params["path_average_speed"])
            report = ctl.set_reference(ref, check=(ref.t_start, ref.t_end),
                                       refuse_infeasible=self.params["refuse_infeasible"])
        except ValueError as exc:
            self.get_logger().error(f"waypoints rejected, keeping the current reference: {exc}")
            self.diag.report(WARN, f"waypoints rejected: {exc}")
            return
        self.get_logger().info(f"following {len(pts)} waypoint(s) by minimum snap until "
                               f"t = {ref.t_end:.3f} s (thrust {report.thrust_range[0]:.3g}.."
                               f"{report.thrust_range[1]:.3g} N)")


def main(args=None) -> int:
    return run(QuadrotorNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
