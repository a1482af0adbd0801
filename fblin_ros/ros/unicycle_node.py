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
odometry is the law half a period ahead (``hold: midpoint``, see ``UnicycleController.update``).

A Path: with poses stamped (strictly increasing, non-zero) the stamps are the times; otherwise
the poses are timed at ``path.speed`` from the header stamp, or from the latest odometry if that
is zero. A path received before the first odometry is followed from it. ``path.kind``: ``rest``
(quintic, starts and ends at rest) or ``natural`` (cubic).
"""
from __future__ import annotations

import math
from array import array

import numpy as np
from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fblin_ros.laws.unicycle import (
    UnicycleController,
    UnicycleGains,
    UnicycleLimitsConfig,
)
from fblin_ros.plants.unicycle import yaw_from_quaternion
from fblin_ros.references.planar import (
    Circle,
    FigureEight,
    PathSpline,
    StopAndRestart,
    StraightLine,
    times_from_speed,
)
from fblin_ros.params.spec import Param, one_of
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import StateError, stamp_to_sec
from fblin_ros.ros.diagnostics import OK, WARN
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run

REFERENCE_TYPES = ("figure_eight", "circle", "line", "stop_and_restart", "hold")
AXES = ("x", "y")
#: Flags that mean the linear error dynamics do not hold right now.
WARN_FLAGS = ("xi_at_bound", "speed_limited", "saturated")


def _limit(value: float) -> float:
    """A limit parameter: 0 means none."""
    return math.inf if value == 0.0 else value


def gain_params() -> list[Param]:
    return [
        Param("kp", None, "position gain k_p [1/s²]: 1 value (k I), 2 (diagonal) or 4 "
              "(row-major 2×2)", kind="double_array", dynamic=True),
        Param("kd", None, "velocity gain k_d [1/s]: 1, 2 or 4 values, like kp",
              kind="double_array", dynamic=True),
        Param("poles", [-1.5, -1.5], "instead of kp, kd: closed-loop poles of each axis [1/s], 2 "
              "for both axes or 4 (x pair, then y pair); real parts < 0", kind="double_array",
              dynamic=True),
    ]


def gains_from(values: dict) -> UnicycleGains:
    """UnicycleGains from parameter values (kp and kd together win over poles)."""
    kp, kd, poles = values.get("kp"), values.get("kd"), values.get("poles")
    if (kp is None) != (kd is None):
        raise ValueError("give kp and kd together (or neither, and poles)")
    if kp is not None:
        for name, v in (("kp", kp), ("kd", kd)):
            if len(v) not in (1, 2, 4):
                raise ValueError(f"{name} needs 1, 2 or 4 values, got {len(v)}")
        return UnicycleGains(np.asarray(kp if len(kp) != 1 else kp[0]),
                             np.asarray(kd if len(kd) != 1 else kd[0]))
    if poles is None or len(poles) not in (2, 4):
        raise ValueError(f"poles needs 2 or 4 values, got {poles}")
    return UnicycleGains.from_poles(poles if len(poles) == 2 else [poles[:2], poles[2:]])


def reference_params() -> list[Param]:
    return [
        Param("reference.type", "figure_eight", " | ".join(REFERENCE_TYPES) + " ('hold': stay "
              "at the first odometry pose until a Path arrives)", kind="string",
              check=one_of(*REFERENCE_TYPES)),
        Param("reference.center", [0.0, 0.0], "circle / figure-eight centre [m]",
              kind="double_array"),
        Param("reference.radius", 1.0, "circle radius [m]", minimum=1e-6),
        Param("reference.omega", 0.3, "circle / figure-eight angular rate [rad/s]"),
        Param("reference.phase", 0.0, "circle / figure-eight phase at t = 0 [rad]"),
        Param("reference.a", 2.0, "figure-eight half-width along x [m]", minimum=1e-6),
        Param("reference.b", 2.0, "figure-eight height: loops reach y = ±b/2 [m]", minimum=1e-6),
        Param("reference.start", [0.0, 0.0], "line / stop-and-restart start [m]",
              kind="double_array"),
        Param("reference.velocity", [0.3, 0.0], "line velocity [m/s]", kind="double_array"),
        Param("reference.heading", 0.0, "stop-and-restart initial heading [rad]"),
        Param("reference.speed", 0.5, "stop-and-restart cruise speed [m/s]", minimum=1e-6),
        Param("reference.ramp", 2.0, "stop-and-restart speed ramp [s]", minimum=1e-3),
        Param("reference.cruise", 3.0, "stop-and-restart cruise time [s]", minimum=0.0),
        Param("reference.dwell", 3.0, "stop-and-restart time at rest [s]", minimum=0.0),
        Param("reference.turn_radius", 0.0, "stop-and-restart path radius [m]; 0 is a straight "
              "line, negative turns right"),
        Param("reference.cycles", 0, "stop-and-restart cycles; 0 repeats forever", kind="int",
              minimum=0),
        Param("path.speed", 0.3, "speed [m/s] used to time a Path whose poses carry no stamps",
              minimum=1e-6),
        Param("path.kind", "rest", "rest (quintic, from and to rest) | natural (cubic)",
              kind="string", check=one_of("rest", "natural")),
    ]


def reference_from(p) -> object:
    """The analytic reference the parameters name (``hold`` is made at the first odometry)."""
    kind = p["reference.type"]
    if kind == "figure_eight":
        return FigureEight(p["reference.center"], p["reference.a"], p["reference.b"],
                           p["reference.omega"], p["reference.phase"])
    if kind == "circle":
        return Circle(p["reference.center"], p["reference.radius"], p["reference.omega"],
                      p["reference.phase"])
    if kind == "line":
        return StraightLine(p["reference.start"], p["reference.velocity"])
    if kind == "stop_and_restart":
        r = p["reference.turn_radius"]
        return StopAndRestart(p["reference.start"], p["reference.heading"], p["reference.speed"],
                              p["reference.ramp"], p["reference.cruise"], p["reference.dwell"],
                              radius=math.inf if r == 0.0 else r,
                              cycles=p["reference.cycles"] or None)
    return StraightLine((0.0, 0.0), (0.0, 0.0))  # "hold": replaced at the first odometry


def path_arrays(msg: Path, t0: float, t_now: float, speed: float,
                current: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A nav_msgs/Path → ``(t, x, y)`` [s, m, m] in controller time (``stamp − t0``).

    Poses whose stamps are all non-zero and strictly increasing keep them. Otherwise consecutive
    repeated positions are dropped, ``current`` (the reference position now) is put first if the
    path does not start there (so ``y_d`` stays continuous), and the poses are timed at ``speed``
    [m/s] from the header stamp, or from ``t_now`` when the header stamp is zero.
    """
    if not msg.poses:
        raise ValueError("the path has no poses")
    xy = np.array([(ps.pose.position.x, ps.pose.position.y) for ps in msg.poses], dtype=float)
    st = np.array([stamp_to_sec(ps.header.stamp) for ps in msg.poses])
    if not np.all(np.isfinite(xy)):
        raise ValueError("the path has NaN or inf positions")
    if len(st) >= 2 and np.all(st > 0.0) and np.all(np.diff(st) > 0.0):
        return st - t0, xy[:, 0], xy[:, 1]
    if current is not None and np.hypot(*(xy[0] - current)) > 1e-3:
        xy = np.vstack([current, xy])
    keep = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0.0, axis=1)])
    xy = xy[keep]
    if len(xy) < 2:
        raise ValueError("the path needs two distinct positions (or stamped poses); it has one "
                         "and the robot's reference is already there")
    header = stamp_to_sec(msg.header.stamp)
    start = header - t0 if header > 0.0 else t_now
    return times_from_speed(xy[:, 0], xy[:, 1], speed, start), xy[:, 0], xy[:, 1]


class Telemetry:
    """The three telemetry messages, allocated once and refilled for every state.

    The layout is that of ``conversions.reference_point`` and ``conversions.joint_state`` (a test
    checks they are equal); the arrays go in as ``array('d')``, which the generated setters take
    without a per-element check — a third of the cost of new messages from lists.
    """

    def __init__(self) -> None:
        self.ref = JointTrajectory(joint_names=list(AXES), points=[JointTrajectoryPoint()])
        self.err = JointState(name=list(AXES))
        self.xi = JointState(name=["xi"])

    def fill(self, stamp, ev, xi: np.ndarray) -> tuple[JointTrajectory, JointState, JointState]:
        r = ev.reference
        pt = self.ref.points[0]
        pt.positions = array("d", r[0].tolist())
        pt.velocities = array("d", r[1].tolist())
        pt.accelerations = array("d", r[2].tolist())
        self.ref.header.stamp = stamp
        e = ev.error.tolist()
        err = self.err
        err.header.stamp = stamp
        err.position = array("d", e[:2])
        err.velocity = array("d", e[2:])
        err.effort = array("d", ev.u.tolist())
        self.xi.header.stamp = stamp
        self.xi.position = array("d", xi.tolist())
        self.xi.velocity = array("d", ev.xi_dot.tolist())
        return self.ref, err, self.xi


class UnicycleControllerNode(ControllerNode):
    """Unicycle DFL controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            *gain_params(),
            Param("xi_min", 0.05, "bound kept on |ξ| = |u1| away from the singularity [m/s]",
                  minimum=1e-6),
            Param("max_speed", 1.0, "|linear.x| limit [m/s]; 0 for none", minimum=0.0),
            Param("max_turn_rate", 2.0, "|angular.z| limit [rad/s]; 0 for none", minimum=0.0),
            Param("reverse", False, "drive backwards (k = 1 in x3d = atan2(ẏ2d, ẏ1d) + kπ)",
                  kind="bool"),
            Param("stop_radius", 0.05, "standstill radius around a reference at rest [m]; 0 "
                  "disables standstill", minimum=0.0),
            Param("max_gap", 0.5, "a gap between odometry stamps longer than this restarts ξ "
                  "from the feedforward [s]", minimum=1e-6),
            Param("hold", "midpoint", "command held until the next odometry: midpoint (the law "
                  "half a period ahead, O(T²) sampled error) | zoh (the plain law, O(T))",
                  kind="string", check=one_of("midpoint", "zoh")),
            Param("hold_period", 0.0, "the odometry period T for the midpoint hold [s]; 0 "
                  "takes it from the stamps", minimum=0.0),
            Param("use_stamped_cmd_vel", False, "publish geometry_msgs/TwistStamped instead of "
                  "Twist", kind="bool"),
            Param("base_frame", "base_link", "frame_id of a TwistStamped command", kind="string"),
            *reference_params(),
        ]
        super().__init__("unicycle_controller", Odometry, "odom", extra_params=specs,
                         **node_kwargs)
        p = self.params
        gains = gains_from(p.values)
        limits = UnicycleLimitsConfig(xi_min=p["xi_min"], max_speed=_limit(p["max_speed"]),
                                      max_turn_rate=_limit(p["max_turn_rate"]),
                                      reverse=p["reverse"], stop_radius=p["stop_radius"])
        self._hold = p["reference.type"] == "hold"
        # the node owns the time origin (reference_time): the controller takes t as given
        self.controller = UnicycleController(reference_from(p), gains, limits,
                                             absolute_time=True, max_gap=p["max_gap"],
                                             hold=p["hold"], hold_period=p["hold_period"])
        self.stamped = p["use_stamped_cmd_vel"]
        if self.stamped:
            self._cmd = TwistStamped()
            self._cmd.header.frame_id = p["base_frame"]
            self._twist = self._cmd.twist
            self.cmd_pub = self.create_publisher(TwistStamped, "cmd_vel", CONTROL_QOS)
        else:
            self._cmd = self._twist = Twist()
            self.cmd_pub = self.create_publisher(Twist, "cmd_vel", CONTROL_QOS)
        self.ref_pub = self.create_publisher(JointTrajectory, "~/reference", CONTROL_QOS)
        self.err_pub = self.create_publisher(JointState, "~/error", CONTROL_QOS)
        self.xi_pub = self.create_publisher(JointState, "~/xi", CONTROL_QOS)
        self.telemetry = Telemetry()
        self.path_sub = self.create_subscription(Path, "path", self._on_path, 10)
        self._stamp = None
        self._pending_path: Path | None = None
        eig = np.round(gains.eigenvalues(), 4)
        self.get_logger().info(
            f"unicycle DFL, reference {p['reference.type']}, "
            f"{'TwistStamped' if self.stamped else 'Twist'} on cmd_vel; closed-loop eigenvalues "
            f"{eig.tolist()}")

    # -- parameters ---------------------------------------------------------------------------
    def gains_from(self, values: dict):
        return gains_from(values)

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: Odometry):
        pose = msg.pose.pose
        q = pose.orientation
        try:
            yaw = yaw_from_quaternion(q.x, q.y, q.z, q.w)
        except ValueError as exc:
            raise StateError(str(exc)) from None
        x = np.array((pose.position.x, pose.position.y, yaw))
        if self._hold and self.t0 is None and np.all(np.isfinite(x)):
            self.controller.set_reference(StraightLine(x[:2], (0.0, 0.0)), absolute_time=True)
        self._stamp = msg.header.stamp
        return stamp_to_sec(msg.header.stamp), x

    def publish_command(self, u: np.ndarray) -> None:
        tw = self._twist
        tw.linear.x = float(u[0])
        tw.angular.z = float(u[1])
        if self.stamped:
            self._cmd.header.stamp = self._stamp
        self.cmd_pub.publish(self._cmd)

    def publish_safe_command(self) -> None:
        """A zero Twist: the robot stops (ξ is left as is; a long gap restarts it)."""
        if self.stamped:
            msg = TwistStamped()
            msg.header.frame_id = self.params["base_frame"]
            msg.header.stamp = self._stamp if self._stamp is not None else \
                self.get_clock().now().to_msg()
        else:
            msg = Twist()
        self.cmd_pub.publish(msg)

    def publish_telemetry(self, msg, t: float, ev) -> None:
        ref, err, xi = self.telemetry.fill(msg.header.stamp, ev, self.controller.xi)
        self.ref_pub.publish(ref)
        self.err_pub.publish(err)
        self.xi_pub.publish(xi)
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
        values = {"updates": self.n_updates, "rejected_states": self.n_rejected,
                  "xi": float(self.controller.xi[0]), "xi_min": self.controller.limits.xi_min,
                  "position_error": float(math.hypot(ev.error[0], ev.error[1])),
                  "xi_restarts": self.controller.n_restarts, **flags}
        return level, text, values

    def _on_path(self, msg: Path) -> None:
        if self.t0 is None or self.controller.t_last is None:
            self._pending_path = msg
            self.get_logger().info(f"path of {len(msg.poses)} pose(s) received before any "
                                   "odometry: followed from the first one")
            return
        try:
            now = self.controller.t_last
            current = self.controller.reference.derivatives(now)[0]
            t, x, y = path_arrays(msg, self.t0, now, self.params["path.speed"], current)
            spline = PathSpline(t, x, y, kind=self.params["path.kind"])
        except ValueError as exc:
            self.get_logger().error(f"path rejected: {exc}")
            return
        self.controller.set_reference(spline, absolute_time=True)
        self.get_logger().info(f"following a path of {len(msg.poses)} pose(s) from t = "
                               f"{t[0]:.3f} s to t = {t[-1]:.3f} s")


def main(args=None) -> int:
    return run(UnicycleControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
