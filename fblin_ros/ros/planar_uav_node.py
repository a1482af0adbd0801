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
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path

from fblin_ros.bag.encoders import stamped_six_template
from fblin_ros.params.planar_uav import (PLANAR_UAV_CONTROLLER_PARAMS, planar_uav_from_params,
                                         planar_uav_gains_from)
from fblin_ros.plants.planar_uav import odometry_to_state, state_to_odometry
from fblin_ros.references.minsnap import minimum_snap_through
from fblin_ros import topics
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import (StateError, odometry_state_cdr, sec_to_stamp, stamp_msg,
                                       stamp_pair, stamp_to_sec)
from fblin_ros.ros.diagnostics import WARN
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import NEVER, Telemetry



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


def path_points(msg: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """World ``(y, z)`` of each pose [m], and their stamps [s] if every pose has one."""
    if not msg.poses:
        raise ValueError("the Path has no poses")
    pts = np.array([(ps.pose.position.y, ps.pose.position.z) for ps in msg.poses], dtype=float)
    if not np.all(np.isfinite(pts)):
        raise ValueError("the Path has NaN or inf positions")
    stamps = np.array([stamp_to_sec(ps.header.stamp) for ps in msg.poses])
    return pts, (stamps if np.all(stamps > 0) else None)


class PlanarUAVNode(ControllerNode):
    """Planar-UAV controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("planar_uav_controller", Odometry, topics.ODOM,
                         extra_params=PLANAR_UAV_CONTROLLER_PARAMS, **node_kwargs)
        p = self.params
        self.controller = planar_uav_from_params(p.values)  # refuses an infeasible reference
        report = self.controller.reference_report
        if not report.ok:
            self.get_logger().warning(f"reference needs more than the vehicle has, flying it "
                                      f"saturated: {report.reason}")
        self.cmd_pub = self.create_publisher(WrenchStamped, topics.CMD_WRENCH, CONTROL_QOS)
        self.path_sub = self.create_subscription(Path, topics.WAYPOINTS, self._on_path, 10)
        self.telemetry = planar_uav_telemetry(node=self)
        self._cmd = WrenchStamped()
        self._cmd.header.frame_id = p["base_frame"]
        # message_io cdr: the command's bytes from a template (rclpy's, tested equal)
        self._cmd_cdr = stamped_six_template(p["base_frame"]) if self.cdr_io else None
        self._stamp = None
        self.get_logger().info(
            f"planar UAV DFL: {p['reference.type']} reference, thrust {report.thrust_range[0]:.3g}"
            f"..{report.thrust_range[1]:.3g} N needed; closed-loop eigenvalues "
            f"{np.round(np.unique(self.controller.gains.eigenvalues()), 4).tolist()}")

    # -- parameters ---------------------------------------------------------------------------
    def gains_from(self, values: dict):
        return planar_uav_gains_from(values)

    # -- adapter ------------------------------------------------------------------------------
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
            self.cmd_pub.publish(tpl.fill(stamp_pair(stamp) if stamp is not None else (0, 0),
                                          (0.0, 0.0, float(u[0]), float(u[1]), 0.0, 0.0)))
            return
        c = self._cmd
        if stamp is not None:
            c.header.stamp = stamp_msg(stamp)
        c.wrench.force.z = float(u[0])
        c.wrench.torque.x = float(u[1])
        self.cmd_pub.publish(c)

    def publish_safe_command(self) -> None:
        """``controller.safe_command(safe_mode)``: hover ``(m g, 0)`` or zero, stamped with the
        node's clock (it answers no valid state)."""
        self.publish_command(self.controller.safe_command(self.params["safe_mode"]),
                             self.get_clock().now().to_msg())

    def _on_path(self, msg: Path) -> None:
        ctl = self.controller
        if self.t0 is None or ctl.t_last is None:
            self.get_logger().warning("waypoints ignored: no state received yet")
            return
        t_now = ctl.t_last
        try:
            pts, stamps = path_points(msg)
            if stamps is not None:
                stamps = stamps - self.t0
            ref = minimum_snap_through(pts, stamps, t_now=t_now,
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
    return run(PlanarUAVNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
