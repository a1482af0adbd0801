"""``planar_uav_controller``: odom → cmd_wrench by dynamic feedback linearization, (56)–(57).

Topics (DESIGN.md): subscribes ``odom`` (nav_msgs/Odometry, REP-105: pose in ``odom``, twist in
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

The reference and vehicle parameter sets are shared with ``planar_uav_sim`` (defined here once).
"""
from __future__ import annotations

from array import array

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fblin_ros.laws.flatness import reference_feasibility
from fblin_ros.laws.planar_uav import PlanarUAVController, planar_uav_gains
from fblin_ros.plants.planar_uav import PlanarUAVParams, odometry_to_state, state_to_odometry
from fblin_ros.references.minsnap import MinimumSnap, minimum_snap_through
from fblin_ros.references.planar_uav_refs import circle, figure_eight, hover, period
from fblin_ros.params.spec import Param, one_of
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import StateError, sec_to_stamp, stamp_to_sec
from fblin_ros.ros.diagnostics import WARN
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run

REFERENCE_TYPES = ("hover", "circle", "figure_eight", "min_snap")


# -- parameter sets shared with the sim node ----------------------------------------------------
def vehicle_params() -> list[Param]:
    d = PlanarUAVParams()
    return [
        Param("mass", d.m, "vehicle mass m [kg]", minimum=1e-9),
        Param("inertia", d.J, "roll inertia J [kg·m²]", minimum=1e-12),
        Param("gravity", d.g, "gravity g [m/s²]", minimum=0.0),
        Param("thrust_max", d.u1_max, "thrust limit u1_max [N] (0 ≤ u1 ≤ u1_max)", minimum=1e-9),
        Param("torque_max", d.u2_max, "torque limit u2_max [N·m] (|u2| ≤ u2_max)", minimum=1e-12),
    ]


def vehicle_from(values: dict) -> PlanarUAVParams:
    """PlanarUAVParams from parameter values (``PlanarUAVParamError``, a ValueError, if unphysical)."""
    return PlanarUAVParams(m=values["mass"], J=values["inertia"], g=values["gravity"],
                           u1_max=values["thrust_max"], u2_max=values["torque_max"])


def _pairs(name: str, flat: list[float]) -> np.ndarray:
    if len(flat) % 2:
        raise ValueError(f"{name} must list y, z pairs (an even count), got {len(flat)} values")
    return np.asarray(flat, dtype=float).reshape(-1, 2)


def reference_params() -> list[Param]:
    return [
        Param("reference.type", "figure_eight", "hover | circle | figure_eight | min_snap",
              kind="string", check=one_of(*REFERENCE_TYPES)),
        Param("reference.center", [0.0, 1.5], "hover point / circle or figure-eight centre "
              "(y, z) [m]", kind="double_array", check=lambda v: _pairs("center", v)),
        Param("reference.radius", 1.0, "circle radius [m]", minimum=1e-6),
        Param("reference.a", 1.0, "figure-eight half-width along y [m]", minimum=1e-6),
        Param("reference.b", 0.8, "figure-eight lobe height along z [m]", minimum=1e-6),
        Param("reference.omega", 0.6, "circle / figure-eight angular rate [rad/s]"),
        Param("reference.phase", 0.0, "circle / figure-eight phase at t = 0 [rad]"),
        Param("reference.waypoints", [0.0, 1.0, 1.0, 2.0], "min_snap waypoints y0, z0, y1, z1, "
              "... [m]", kind="double_array", check=lambda v: _pairs("waypoints", v)),
        Param("reference.times", None, "min_snap knot times [s], one per waypoint (default: "
              "from average_speed)", kind="double_array"),
        Param("reference.average_speed", 1.0, "min_snap speed along the waypoints [m/s]",
              minimum=1e-6),
    ]


def reference_from(values: dict):
    """The reference of the ``reference.*`` parameters and the horizon [s] to check it over.

    Raises ``ValueError`` (``TrajectoryError`` included) naming what is wrong.
    """
    kind = values["reference.type"]
    center = tuple(values["reference.center"])
    if len(center) != 2:
        raise ValueError(f"parameter 'reference.center' needs (y, z), got {list(center)}")
    if kind == "hover":
        return hover(*center), 1.0
    if kind in ("circle", "figure_eight"):
        if values["reference.omega"] == 0:
            raise ValueError(f"parameter 'reference.omega' must be nonzero for a {kind}; use "
                             "reference.type: hover to hold a point")
        common = dict(center=center, omega=values["reference.omega"],
                      phase=values["reference.phase"])
        ref = (circle(radius=values["reference.radius"], **common) if kind == "circle" else
               figure_eight(a=values["reference.a"], b=values["reference.b"], **common))
        return ref, period(ref)
    w = _pairs("reference.waypoints", values["reference.waypoints"])
    times = values.get("reference.times")
    ref = (MinimumSnap(w, times) if times else
           MinimumSnap(w, average_speed=values["reference.average_speed"]))
    return ref, ref.t_end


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


class Telemetry:
    """``~/reference``, ``~/error`` and ``~/xi`` (module docstring), allocated once and refilled.

    The reference has the layout of ``conversions.reference_point``; arrays go in as
    ``array('d')``, which the generated setters take without a per-element check.
    """

    def __init__(self) -> None:
        self.ref = JointTrajectory(joint_names=["y", "z"], points=[JointTrajectoryPoint()])
        self.err = JointState(name=["y", "z", "y_ddot", "z_ddot"])
        self.xi = JointState(name=["thrust", "thrust_rate"])

    def fill(self, stamp, ev, xi: np.ndarray) -> tuple[JointTrajectory, JointState, JointState]:
        r = ev.reference[:3].tolist()
        pt = self.ref.points[0]
        pt.positions = array("d", r[0])
        pt.velocities = array("d", r[1])
        pt.accelerations = array("d", r[2])
        self.ref.header.stamp = stamp
        z = ev.error.tolist()                      # (e_y, e_z, ė_y, ė_z, ë_y, ë_z, e⃛_y, e⃛_z)
        err = self.err
        err.header.stamp = stamp
        err.position = array("d", (z[0], z[1], z[4], z[5]))
        err.velocity = array("d", (z[2], z[3], z[6], z[7]))
        self.xi.header.stamp = stamp
        self.xi.position = array("d", xi.tolist())
        self.xi.velocity = array("d", ev.xi_dot.tolist())
        return self.ref, err, self.xi


# -- the node ------------------------------------------------------------------------------------
def gain_params() -> list[Param]:
    return [
        Param("k", None, "K0..K3 of (57): k0, k1, k2, k3 for both axes, or 8 values (y row then "
              "z row) [1/s⁴, 1/s³, 1/s², 1/s]", kind="double_array", dynamic=True),
        Param("poles", [-2.0, -2.5, -3.0, -3.5], "instead of k: the 4 closed-loop poles' real "
              "parts [1/s], for both axes", kind="double_array", dynamic=True),
        Param("poles_imag", None, "imaginary parts of the poles [1/s] (conjugate pairs)",
              kind="double_array", dynamic=True),
    ]


def gains_from(values: dict):
    """ChainGains (2, 4) from ``k`` or ``poles``/``poles_imag``; GainError (a ValueError) says why."""
    k = values.get("k")
    if k:
        if len(k) not in (4, 8):
            raise ValueError(f"parameter 'k' needs 4 values (k0..k3) or 8 (y row, z row), got "
                             f"{len(k)}")
        return planar_uav_gains(k=np.reshape(k, (-1, 4)) if len(k) == 8 else k)
    re = values.get("poles") or []
    im = values.get("poles_imag") or [0.0] * len(re)
    if len(im) != len(re):
        raise ValueError(f"'poles_imag' needs one value per pole ({len(re)}), got {len(im)}")
    return planar_uav_gains(poles=[complex(a, b) for a, b in zip(re, im)])


class PlanarUAVNode(ControllerNode):
    """Planar-UAV controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            *vehicle_params(), *gain_params(), *reference_params(),
            Param("thrust_min", 0.0, "singularity guard ξ1 ≥ thrust_min [N]; 0 means 0.05 m g",
                  minimum=0.0),
            Param("refuse_infeasible", True, "refuse a reference that needs negative thrust or "
                  "exceeds the limits (else fly it saturated, reported)", kind="bool"),
            Param("check_horizon", 0.0, "seconds of reference checked at start; 0: one period / "
                  "the min-snap duration", minimum=0.0),
            Param("path_average_speed", 1.0, "speed for an unstamped Path [m/s]", minimum=1e-6),
            Param("safe_mode", "hover", "command on a bad or stale state: hover (m g, 0) | zero",
                  kind="string", check=one_of("hover", "zero")),
            Param("base_frame", "base_link", "frame of cmd_wrench", kind="string"),
        ]
        super().__init__("planar_uav_controller", Odometry, "odom", extra_params=specs,
                         **node_kwargs)
        p = self.params
        self.vehicle = vehicle_from(p.values)
        gains = gains_from(p.values)
        ref, horizon = reference_from(p.values)
        self.controller = PlanarUAVController(self.vehicle, gains, ref,
                                              thrust_min=p["thrust_min"] or None)
        horizon = p["check_horizon"] or min(horizon, 120.0)
        t_begin = getattr(ref, "t_start", 0.0)
        report = reference_feasibility(ref, self.vehicle, t_begin, t_begin + horizon,
                                       thrust_min=self.controller.thrust_min)
        if not report.ok:
            if p["refuse_infeasible"]:
                raise ValueError(f"reference refused (refuse_infeasible: true): {report.reason}")
            self.get_logger().warning(f"reference needs more than the vehicle has, flying it "
                                      f"saturated: {report.reason}")
        self.cmd_pub = self.create_publisher(WrenchStamped, "cmd_wrench", CONTROL_QOS)
        self.ref_pub = self.create_publisher(JointTrajectory, "~/reference", CONTROL_QOS)
        self.err_pub = self.create_publisher(JointState, "~/error", CONTROL_QOS)
        self.xi_pub = self.create_publisher(JointState, "~/xi", CONTROL_QOS)
        self.path_sub = self.create_subscription(Path, "waypoints", self._on_path, 10)
        self.telemetry = Telemetry()
        self._cmd = WrenchStamped()
        self._cmd.header.frame_id = p["base_frame"]
        self._stamp = None
        self.get_logger().info(
            f"planar UAV DFL: {p['reference.type']} reference, thrust {report.thrust_range[0]:.3g}"
            f"..{report.thrust_range[1]:.3g} N needed; closed-loop eigenvalues "
            f"{np.round(np.unique(gains.eigenvalues()), 4).tolist()}")

    # -- parameters ---------------------------------------------------------------------------
    def gains_from(self, values: dict):
        return gains_from(values)

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: Odometry):
        t, x = read_odometry(msg)
        self._stamp = msg.header.stamp
        return t, x

    def publish_command(self, u: np.ndarray, stamp=None) -> None:
        c = self._cmd
        if stamp is not None:
            c.header.stamp = stamp
        elif self._stamp is not None:
            c.header.stamp = self._stamp
        c.wrench.force.z = float(u[0])
        c.wrench.torque.x = float(u[1])
        self.cmd_pub.publish(c)

    def publish_safe_command(self) -> None:
        """``safe_mode``: hover ``(m g, 0)`` or zero, stamped with the node's clock (it answers no
        valid state)."""
        thrust = self.vehicle.hover_thrust if self.params["safe_mode"] == "hover" else 0.0
        self.publish_command(np.array([thrust, 0.0]), self.get_clock().now().to_msg())

    def publish_telemetry(self, msg, t: float, ev) -> None:
        ref, err, xi = self.telemetry.fill(msg.header.stamp, ev, self.controller.xi)
        self.ref_pub.publish(ref)
        self.err_pub.publish(err)
        self.xi_pub.publish(xi)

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
            report = reference_feasibility(ref, self.vehicle, ref.t_start, ref.t_end,
                                           thrust_min=ctl.thrust_min)
            if not report.ok and self.params["refuse_infeasible"]:
                raise ValueError(f"infeasible: {report.reason}")
        except ValueError as exc:
            self.get_logger().error(f"waypoints rejected, keeping the current reference: {exc}")
            self.diag.report(WARN, f"waypoints rejected: {exc}")
            return
        ctl.set_reference(ref)
        self.get_logger().info(f"following {len(pts)} waypoint(s) by minimum snap until "
                               f"t = {ref.t_end:.3f} s (thrust {report.thrust_range[0]:.3g}.."
                               f"{report.thrust_range[1]:.3g} N)")


def main(args=None) -> int:
    return run(PlanarUAVNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
