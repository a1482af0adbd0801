"""``unicycle_controller``: odom → cmd_vel by dynamic feedback linearization (lecture (45)–(47)).

Subscribes ``odom`` (nav_msgs/Odometry, REP-105: pose of ``base_link`` in ``odom``; the yaw comes
from the quaternion; the header stamp is the time of the law — sim time, bag time or the robot's,
never the wall clock) and ``path`` (nav_msgs/Path: followed as a C² spline of its poses, see
below). Publishes ``cmd_vel`` — geometry_msgs/Twist, or TwistStamped (``header.frame_id`` =
``base_frame``) with ``use_stamped_cmd_vel: true`` as diff_drive_controller on Jazzy wants:
``linear.x = u1 = ξ`` [m/s], ``angular.z = u2`` [rad/s] — first, then the telemetry, each stamped
like the odometry it answers:

* ``~/reference`` (trajectory_msgs/JointTrajectory, joints ``x, y``, one point): ``y_d`` [m],
  ``ẏ_d`` [m/s], ``ÿ_d`` [m/s²];
* ``~/error`` (sensor_msgs/JointState, names ``x, y``): position ``e = y − y_d`` [m], velocity
  ``ė = ẏ − ẏ_d`` [m/s] (so ``(e, ė)`` is the ``z`` of ``ż = A z``), effort = the command
  ``(linear.x, angular.z)``;
* ``~/xi`` (sensor_msgs/JointState, name ``xi``): position ``ξ`` [m/s], velocity ``ξ̇`` [m/s²];
* ``/diagnostics``: OK while tracking or standing still, WARN while ``ξ`` is at its bound
  ``ξ_min`` (near the singularity), a limit is active, ERROR for a rejected or stale odom.

A NaN or inf in the odometry, a zero quaternion, or no odometry for ``state_timeout`` seconds: a
zero Twist and an ERROR diagnostic. Gains (``kp``/``kd`` or ``poles``) may change at run time and
are rejected, with the reason, unless ``A`` stays Hurwitz. The command held until the next
odometry is the law half a period ahead (``hold: predictive`` or ``midpoint``,
:mod:`fblin_ros.laws.hold`), or the plain law (``zoh``).

A Path: with poses stamped (strictly increasing, non-zero) the stamps are the times; otherwise
the poses are timed at ``path.speed`` from the header stamp, or from the latest odometry if that
is zero (:func:`fblin_ros.references.planar.time_path`). A path received before the first
odometry is followed from it. ``path.kind``: ``rest`` (quintic, starts and ends at rest) or
``natural`` (cubic).

A base behind its velocity loop (``base.tau_v > 0``): the law is the lagged-base one
(:mod:`fblin_ros.laws.unicycle_base`: relative degree 3, ``cmd_vel`` through the inverse of the
base's response), the state is the pose and the odometry's twist (``twist.linear.x``,
``twist.angular.z`` in ``base_link``), ``~/error`` carries ``e`` and ``ė`` (``ë`` is in the
law's ``z``), ``~/xi`` the compensator ``(a, v̂, d̂_v…, ŵ, d̂_w…)``, live gains are
``base.poles``; a reference that needs more than ``base.margin`` of a base limit is refused at
start-up, naming the limit.

The parameters and the controller's builder are in :mod:`fblin_ros.params.unicycle`.
"""
from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path

from fblin_ros.bag.encoders import stamped_six_template, twist_template
from fblin_ros.params.unicycle import (AXES, UNICYCLE_CONTROLLER_PARAMS, base_gains_from,
                                       hold_reference, lagged_base, unicycle_from_params,
                                       unicycle_gains_from)
from fblin_ros.plants.unicycle import yaw_from_quaternion
from fblin_ros.references.planar import PathSpline, time_path
from fblin_ros import topics
from fblin_ros.ros.conversions import (StateError, odometry_cdr, stamp_msg, stamp_pair,
                                       stamp_to_sec)
from fblin_ros.ros.diagnostics import OK, WARN
from fblin_ros.ros.odometry_node import OdometryControllerNode
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import Telemetry

#: Flags that mean the linear error dynamics do not hold right now.
WARN_FLAGS = ("xi_at_bound", "speed_limited", "saturated", "hold_fallback")


def path_arrays(msg: Path, t0: float, t_now: float, speed: float,
                current: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A nav_msgs/Path → ``(t, x, y)`` [s, m, m] in controller time (``stamp − t0``): its poses'
    positions and stamps, timed by :func:`fblin_ros.references.planar.time_path`."""
    xy = np.array([(ps.pose.position.x, ps.pose.position.y) for ps in msg.poses], dtype=float)
    stamps = [stamp_to_sec(ps.header.stamp) for ps in msg.poses]
    return time_path(xy, stamps, stamp_to_sec(msg.header.stamp), t0=t0, t_now=t_now,
                     speed=speed, current=current)


def unicycle_telemetry(node=None, xi_names=("xi",)) -> Telemetry:
    """The node's telemetry layout: ``~/error`` over ``x, y`` (position ``e``, velocity ``ė``,
    effort ``u``), ``~/xi`` (``ξ``, ``ξ̇``; the lagged-base law's compensator by name)."""
    return Telemetry.joint_space(AXES, xi_names=xi_names, node=node)


class UnicycleControllerNode(OdometryControllerNode):
    """Unicycle DFL controller node (see the module docstring for topics and parameters)."""

    path_topic = topics.PATH

    def __init__(self, **node_kwargs) -> None:
        super().__init__("unicycle_controller", extra_params=UNICYCLE_CONTROLLER_PARAMS,
                         **node_kwargs)
        p = self.params
        # the node owns the time origin (reference_time): the controller takes t as given
        self.lagged = lagged_base(p.values)
        self.controller = unicycle_from_params(p.values)
        self._hold = p["reference.type"] == "hold"
        self.stamped = p["use_stamped_cmd_vel"]
        if self.stamped:
            self._cmd = TwistStamped()
            self._cmd.header.frame_id = p["base_frame"]
            self._twist = self._cmd.twist
            self.cmd_pub = self.create_publisher(TwistStamped, topics.CMD_VEL, CONTROL_QOS)
        else:
            self._cmd = self._twist = Twist()
            self.cmd_pub = self.create_publisher(Twist, topics.CMD_VEL, CONTROL_QOS)
        # message_io cdr: the command's bytes from a template (rclpy's, tested equal)
        self._cmd_cdr = None if not self.cdr_io else (
            stamped_six_template(p["base_frame"]) if self.stamped else twist_template())
        self.telemetry = unicycle_telemetry(
            node=self, xi_names=self.controller.compensator_names if self.lagged else ("xi",))
        self._pending_path: Path | None = None
        self.log_start(f"unicycle DFL{' through the lagged base' if self.lagged else ''}, "
                       f"reference {p['reference.type']}, "
                       f"{'TwistStamped' if self.stamped else 'Twist'} on cmd_vel")

    # -- parameters ---------------------------------------------------------------------------
    def gains_from(self, values: dict):
        return base_gains_from(values) if self.lagged else unicycle_gains_from(values)

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: Odometry):
        pose = msg.pose.pose
        q = pose.orientation
        self._stamp = msg.header.stamp
        tw = msg.twist.twist
        return stamp_to_sec(msg.header.stamp), self._state(pose.position.x, pose.position.y,
                                                          (q.x, q.y, q.z, q.w),
                                                          (tw.linear.x, tw.angular.z))

    def parse_state_cdr(self, buf: bytes):
        (sec, nsec), pose, twist = odometry_cdr(buf)
        if self.stamped:  # the TwistStamped carries the odometry's stamp
            self._stamp = (sec, nsec)
        return (sec + nsec * 1e-9, self._state(pose[0], pose[1], pose[3:], (twist[0], twist[5])),
                (sec, nsec))

    def _state(self, px: float, py: float, quat, twist=None) -> np.ndarray:
        """The plant state: the pose, and with the lagged base the twist ``(linear.x,
        angular.z)``."""
        try:
            yaw = yaw_from_quaternion(*quat)
        except ValueError as exc:
            raise StateError(str(exc)) from None
        x = np.array((px, py, yaw, *twist)) if self.lagged else np.array((px, py, yaw))
        if self._hold and self.t0 is None and np.all(np.isfinite(x)):
            self.controller.set_reference(hold_reference(x[:2]), absolute_time=True)
        return x

    def publish_command(self, u: np.ndarray, stamp=None) -> None:
        if self.stamped and stamp is None:
            stamp = self._stamp
        tpl = self._cmd_cdr
        if tpl is not None:
            six = (float(u[0]), 0.0, 0.0, 0.0, 0.0, float(u[1]))
            self.cmd_pub.publish(tpl.fill(stamp_pair(stamp), six) if self.stamped
                                 else tpl.fill(six))
            return
        tw = self._twist
        tw.linear.x = float(u[0])
        tw.angular.z = float(u[1])
        if self.stamped:
            self._cmd.header.stamp = stamp_msg(stamp)
        self.cmd_pub.publish(self._cmd)

    def publish_safe_command(self) -> None:
        """``controller.safe_command``: a zero Twist, the robot stops (a TwistStamped carries the
        last odometry's stamp, or the node's clock before any)."""
        stamp = None
        if self.stamped and self._stamp is None:
            stamp = self.get_clock().now().to_msg()
        self.publish_command(self.controller.safe_command("zero"), stamp)

    def publish_telemetry(self, msg, t: float, ev) -> None:
        super().publish_telemetry(msg, t, ev)
        if self._pending_path is not None:  # a path that came before the first odometry
            path, self._pending_path = self._pending_path, None
            self._on_path(path)

    def status_values(self, ev):
        flags = ev.status
        warn = [k for k in WARN_FLAGS if flags.get(k)]
        if warn:
            level, text = WARN, "active: " + ", ".join(warn)
        elif flags.get("standstill"):
            level, text = OK, "standing still: the reference is at rest"
        else:
            level, text = OK, "tracking"
        ctrl = self.controller
        values = {"updates": self.n_updates, "rejected_states": self.n_rejected,
                  "xi": float(ctrl.xi[0]),
                  "xi_min": ctrl.v_min if self.lagged else ctrl.limits.xi_min,
                  "position_error": float(math.hypot(ev.error[0], ev.error[1])),
                  "xi_restarts": getattr(ctrl, "n_restarts", 0), **flags}
        return level, text, values

    def path_before_state(self, msg: Path) -> None:
        """Kept, and followed from the first odometry (:meth:`publish_telemetry`)."""
        self._pending_path = msg
        self.get_logger().info(f"path of {len(msg.poses)} pose(s) received before any "
                               "odometry: followed from the first one")

    def follow_path(self, msg: Path, t_now: float) -> str:
        """A C² spline of the poses (``path.kind``), timed by :func:`path_arrays`."""
        current = self.controller.reference.derivatives(t_now)[0]
        t, x, y = path_arrays(msg, self.t0, t_now, self.params["path.speed"], current)
        self.controller.set_reference(PathSpline(t, x, y, kind=self.params["path.kind"]),
                                      absolute_time=True)
        return (f"following a path of {len(msg.poses)} pose(s) from t = {t[0]:.3f} s to "
                f"t = {t[-1]:.3f} s")


def main(args=None) -> int:
    return run(UnicycleControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
