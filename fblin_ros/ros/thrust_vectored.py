"""The nodes of the thrust-vectored vehicles: odom → cmd_wrench controllers and cmd_wrench → odom
sims for the planar UAV and the quadrotor (the planar UAV is the quadrotor's restriction to the
world ``y``–``z`` plane, so one adapter serves both).

The command is geometry_msgs/WrenchStamped in ``base_link``: ``force.z = u1`` [N] and ``torque``
the body torques ``u[1:]`` [N·m] — the planar UAV's one torque is ``torque.x``, the quadrotor's
three ``torque.(x, y, z)``; ``force.x``/``force.y`` are zero (rotors push along body ``z``).
:class:`ThrustVectoredNode` is the controller (:mod:`fblin_ros.ros.planar_uav_node`,
:mod:`fblin_ros.ros.quadrotor_node`), :class:`ThrustVectoredSimNode` the sim
(:mod:`fblin_ros.ros.planar_uav_sim_node`, :mod:`fblin_ros.ros.quadrotor_sim_node`); a vehicle
module gives its parameters, builders, plant conversions and its Path's reference.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path

from fblin_ros import topics
from fblin_ros.bag.encoders import stamped_six_template
from fblin_ros.laws.thrust_vectored import InfeasibleReference
from fblin_ros.params.spec import Param
from fblin_ros.ros.conversions import odometry_state_cdr, stamp_msg, stamp_pair, stamp_to_sec
from fblin_ros.ros.diagnostics import ERROR, WARN
from fblin_ros.ros.odometry_node import OdometryControllerNode, odometry_of, read_odometry_with
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.sim_node import SimNode


def wrench_of(u: np.ndarray) -> tuple[float, float, float, float, float, float]:
    """``(force.x, force.y, force.z, torque.x, torque.y, torque.z)`` of ``u = (u1, torques…)``:
    ``force.z = u1``, the torques from ``torque.x`` on, the rest zero."""
    torques = [float(v) for v in u[1:]]
    return (0.0, 0.0, float(u[0]), *torques, *(0.0,) * (3 - len(torques)))


def path_stamps(msg: Path) -> np.ndarray | None:
    """The stamps [s] of a Path's poses if every pose has one, else None."""
    stamps = np.array([stamp_to_sec(ps.header.stamp) for ps in msg.poses])
    return stamps if np.all(stamps > 0) else None


class ThrustVectoredNode(OdometryControllerNode):
    """An odom → cmd_wrench controller of a thrust-vectored vehicle.

    A subclass names :attr:`vehicle` and gives :meth:`odometry_to_state` (its plant's), the
    controller's parameters and builder, its telemetry, :meth:`gains_from` and
    :meth:`path_reference` (a Path → the minimum snap from the current reference).
    """

    path_topic = topics.WAYPOINTS
    path_word = "waypoints"
    #: the log's name of the vehicle
    vehicle: str = ""

    @staticmethod
    def odometry_to_state(position, orientation, linear, angular) -> np.ndarray:
        raise NotImplementedError

    def __init__(self, name: str, extra_params: Sequence[Param], controller_from: Callable,
                 telemetry: Callable, **node_kwargs) -> None:
        super().__init__(name, extra_params=extra_params, **node_kwargs)
        p = self.params
        self.controller = controller_from(p.values)  # refuses an infeasible reference
        report = self.controller.reference_report
        if not report.ok:
            self.get_logger().warning(f"reference needs more than the vehicle has, flying it "
                                      f"saturated: {report.reason}")
        self.cmd_pub = self.create_publisher(WrenchStamped, topics.CMD_WRENCH, CONTROL_QOS)
        self.telemetry = telemetry(node=self)
        self._cmd = WrenchStamped()
        self._cmd.header.frame_id = p["base_frame"]
        # message_io cdr: the command's bytes from a template (rclpy's, tested equal)
        self._cmd_cdr = stamped_six_template(p["base_frame"]) if self.cdr_io else None
        self.log_start(
            f"{self.vehicle} DFL: {p['reference.type']} reference, thrust "
            f"{report.thrust_range[0]:.3g}..{report.thrust_range[1]:.3g} N, tilt up to "
            f"{np.degrees(report.tilt_peak):.1f}° needed")

    def start_controller(self, t: float, x: np.ndarray) -> None:
        """The first state: the controller enters its reference from there (``entry``: where
        the designed transient would saturate, through a blend the vehicle can fly — logged
        with its duration; a blend that cannot stay within the limits is an ERROR and the
        reference is flown from the state unblended)."""
        ctl = self.controller
        try:
            T = ctl.enter(t, x, mode=self.params["entry"])
        except InfeasibleReference as exc:
            ctl.reset(t, x)
            self.get_logger().error(f"no entry into the reference within the limits ({exc}): "
                                    "flying the designed transient from the state, saturated")
            self.diag.report(ERROR, f"entry infeasible: {exc}")
            return
        if T > 0.0:
            self.get_logger().info(
                f"starting {np.linalg.norm(ctl.reference.offset[0][:3]):.3g} m from the "
                f"reference: entering it over {T:.2f} s (the designed transient from here "
                "would saturate)")

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: Odometry):
        t, x = read_odometry_with(msg, self.odometry_to_state)
        self._stamp = msg.header.stamp
        return t, x

    def parse_state_cdr(self, buf: bytes):
        t, x, stamp = odometry_state_cdr(buf, self.odometry_to_state)
        self._stamp = stamp  # the command carries it
        return t, x, stamp

    def publish_command(self, u: np.ndarray, stamp=None) -> None:
        if stamp is None:
            stamp = self._stamp
        wrench = wrench_of(u)
        tpl = self._cmd_cdr
        if tpl is not None:
            self.cmd_pub.publish(tpl.fill(stamp_pair(stamp) if stamp is not None else (0, 0),
                                          wrench))
            return
        c = self._cmd
        if stamp is not None:
            c.header.stamp = stamp_msg(stamp)
        f, tq = c.wrench.force, c.wrench.torque
        f.x, f.y, f.z, tq.x, tq.y, tq.z = wrench
        self.cmd_pub.publish(c)

    def publish_safe_command(self) -> None:
        """``controller.safe_command(safe_mode)``: hover ``(m g, 0, …)`` or zero, stamped with
        the node's clock (it answers no valid state)."""
        self.publish_command(self.controller.safe_command(self.params["safe_mode"]),
                             self.get_clock().now().to_msg())

    # -- the Path -----------------------------------------------------------------------------
    def path_reference(self, msg: Path, t_now: float, current: np.ndarray, average_speed: float):
        """``(poses, reference)``: the Path's pose count and its minimum snap from ``current``
        (the reference's derivatives at ``t_now``), in controller time; ``ValueError`` if the
        Path is empty or not finite."""
        raise NotImplementedError

    def controller_time(self, stamps: np.ndarray | None) -> np.ndarray | None:
        """Path stamps [s] in controller time (``stamp − t0``), None kept."""
        return None if stamps is None else stamps - self.t0

    def follow_path(self, msg: Path, t_now: float) -> str:
        ctl = self.controller
        n, ref = self.path_reference(msg, t_now, ctl.reference.derivatives(t_now),
                                     self.params["path_average_speed"])
        report = ctl.set_reference(ref, check=(ref.t_start, ref.t_end),
                                   refuse_infeasible=self.params["refuse_infeasible"])
        return (f"following {n} waypoint(s) by minimum snap until t = {ref.t_end:.3f} s (thrust "
                f"{report.thrust_range[0]:.3g}..{report.thrust_range[1]:.3g} N)")

    def path_rejected(self, exc: ValueError) -> None:
        """Logged and reported (WARN on /diagnostics); the current reference stays."""
        self.get_logger().error(f"waypoints rejected, keeping the current reference: {exc}")
        self.diag.report(WARN, f"waypoints rejected: {exc}")


class ThrustVectoredSimNode(SimNode):
    """A cmd_wrench → odom sim of a thrust-vectored vehicle.

    A subclass names :attr:`vehicle`, gives :meth:`state_to_odometry` (its plant's), the sim's
    parameters, the plant's and initial state's builders, and :meth:`start_text` (the start-up
    log's initial state).
    """

    #: the log's name of the vehicle
    vehicle: str = ""

    @staticmethod
    def state_to_odometry(x: np.ndarray):
        raise NotImplementedError

    def __init__(self, name: str, extra_params: Sequence[Param], plant_from: Callable,
                 initial_state_from: Callable, **node_kwargs) -> None:
        super().__init__(name, Odometry, topics.ODOM, WrenchStamped, topics.CMD_WRENCH,
                         extra_params=extra_params, **node_kwargs)
        self._initial_state_from = initial_state_from
        self.plant = plant_from(self.params.values)
        self._odom = Odometry()
        self.start()
        self.get_logger().info(f"simulating the {self.vehicle} from {self.start_text()}, mode "
                               f"{self.params['mode']}")

    def start_text(self) -> str:
        """The initial state as the start-up log line gives it."""
        raise NotImplementedError

    def initial_state(self) -> np.ndarray:
        return self._initial_state_from(self.params.values)

    def _hover_or_zero(self, choice: str) -> np.ndarray:
        u = np.zeros(self.plant.n_u)
        if choice == "hover":
            u[0] = self.plant.params.hover_thrust
        return u

    def zero_command(self) -> np.ndarray:
        """Held until the first command: ``initial_command`` (hover by default, so that a realtime
        sim started before its controller does not drop the vehicle)."""
        return self._hover_or_zero(self.params["initial_command"])

    def safe_action(self, x: np.ndarray) -> np.ndarray:
        """After ``command_timeout`` (realtime): ``hover`` thrust and zero torque, or ``zero``."""
        return self._hover_or_zero(self.params["safe_action"])

    def state_message(self, t: float, x: np.ndarray) -> Odometry:
        return odometry_of(t, self.state_to_odometry(x), self.params["odom_frame"],
                           self.params["base_frame"], self._odom)

    def parse_command(self, msg: WrenchStamped) -> np.ndarray:
        """``u = (force.z, torque.x, …)``: the thrust, then as many torques as the plant has."""
        frame = msg.header.frame_id
        if frame and frame != self.params["base_frame"]:
            raise ValueError(f"cmd_wrench must be in '{self.params['base_frame']}', got frame "
                             f"'{frame}'")
        w = msg.wrench
        return np.array((w.force.z, w.torque.x, w.torque.y, w.torque.z)[:self.plant.n_u])
