"""``computed_torque``: joint_states → effort_controller/commands by computed torque (7), (10).

Subscribes ``joint_states`` (sensor_msgs/JointState, joints mapped by name) and
``joint_trajectory`` (trajectory_msgs/JointTrajectory: followed from its arrival, or from its
header stamp if set); publishes ``effort_controller/commands`` (std_msgs/Float64MultiArray in the
order of ``joints``, what ros2_control's JointGroupEffortController takes), then
``~/reference`` (JointTrajectory, one point: q_d, q̇_d, q̈_d), ``~/error`` (JointState: position
= q − q_d, velocity = q̇ − q̇_d, effort = the command u [N·m]; stamped like the state it answers)
and ``/diagnostics``. With ``adaptive.enabled`` the law is Slotine–Li adaptive computed torque
(:mod:`fblin_ros.laws.adaptive`) and ``~/xi`` (JointState: name = the parameters
``<body>.<m|mcx|mcy|mcz|Ixx|…|Izz>``, ``<joint>.viscous``…, position = the estimate π̂ after
projection, velocity = π̂̇ of the update law before it) carries the estimate. Telemetry is in URDF
joint order. Under ``message_io: cdr`` (the default)
joint_states is read from its CDR bytes and the command and telemetry are written as CDR bytes
(:mod:`fblin_ros.ros.controller_node`). A trajectory's ``q_d`` is clipped into the
URDF's position limits (WARN ``reference_clipped`` on ``/diagnostics``); a params-file reference
outside them is refused at start. Bad or stale states: the ``safe_mode``
command — ``hold`` (the default: gravity plus damping toward zero velocity, the model braked from
the last valid state at ``safe_damping``), ``gravity`` (N(q) at the last valid configuration: the
arm coasts) or ``zero``.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from fblin_ros.bag.encoders import float64_multi_array_template
from fblin_ros.laws.adaptive import AdaptiveComputedTorqueController
from fblin_ros.params.manipulator import (COMPUTED_TORQUE_PARAMS, command_joints,
                                          computed_torque_from_params, joint_gains_from)
from fblin_ros.laws.computed_torque import (BLEND_EFFORT_MARGIN, hold_command,
                                          reference_effort, resume_blend_within_limits,
                                          saturation_ratio)
from fblin_ros.laws.controller import Evaluation
from fblin_ros.laws.gains import ChainGains, GainError
from fblin_ros.plants.manipulator import wrap_to_pi
from fblin_ros.references.joint import ResumeBlend, continue_trajectory
from fblin_ros.ros import conversions as conv
from fblin_ros import topics
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import stamp_to_sec
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import Telemetry


class ComputedTorqueNode(ControllerNode):
    """Computed-torque controller node (see the module docstring for topics and parameters)."""

    #: loaded in the background after start-up (:func:`fblin_ros.ros.runner.run`): a received
    #: trajectory without velocities is a scipy spline
    warm_imports = ("scipy.interpolate",)

    def __init__(self, **node_kwargs) -> None:
        super().__init__("computed_torque", JointState, topics.JOINT_STATES,
                         extra_params=COMPUTED_TORQUE_PARAMS, **node_kwargs)
        self.controller = computed_torque_from_params(self.params.values)
        self.model = self.controller.model
        self._check_reference_effort()
        self.joints = command_joints(self.params.values, self.model)
        # the law runs in URDF order; commands go out in the order of `joints`
        order = self.model.joint_indices(self.joints)
        # None: the URDF's own order (no fancy indexing per command)
        self.command_order = None if list(order) == list(range(self.model.n)) else order
        model_joints = list(self.model.joint_names)
        self.reader = conv.JointStateReader(model_joints)
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS,
                                             CONTROL_QOS)
        #: Slotine–Li adaptive computed torque (``adaptive.enabled``): ``ξ`` is the estimate π̂
        self.adaptive = isinstance(self.controller, AdaptiveComputedTorqueController)
        xi_names = list(self.controller.regressor.names) if self.adaptive else None
        self.telemetry = Telemetry.joint_space(model_joints, node=self, xi_names=xi_names)
        self.traj_sub = self.create_subscription(JointTrajectory, topics.JOINT_TRAJECTORY,
                                                 self._on_trajectory, 10)
        self._cmd = Float64MultiArray()
        self._cmd_cdr = float64_multi_array_template(self.model.n)
        if self.adaptive:
            ctl = self.controller
            eig = np.unique(np.round(np.linalg.eigvals(ctl.closed_loop_matrix), 3))
            self.get_logger().info(
                f"adaptive computed torque (Slotine–Li) on {self.joints}: Λ "
                f"{np.round(ctl.lam, 3).tolist()} 1/s, K_D {np.round(ctl.kd, 4).tolist()} "
                f"N·m·s/rad{' (its diagonal; a full matrix)' if ctl.kd_full else ''}, "
                f"{ctl.n_xi} parameters estimated (published on ~/xi); the linear "
                f"part's eigenvalues {eig.tolist()}")
            return
        eig = np.round(self.controller.gains.eigenvalues(), 4)
        self.get_logger().info(f"computed torque on {self.joints}; closed-loop eigenvalues "
                               f"{eig.tolist()}")

    def gains_from(self, values: dict):
        """The new gains; refused (GainError) when they would saturate the command at the
        current state more than the gains running do, with the largest that would not."""
        if isinstance(self.controller, AdaptiveComputedTorqueController):
            raise GainError("adaptive.enabled: kp, kd, natural_frequency and damping are not "
                            "used (adaptive.rate, adaptive.lambda and adaptive.kd set the loop, "
                            "at start-up)")
        gains = joint_gains_from(values, self.model.joint_names)
        ctl = self.controller
        if ctl.x_last is None or ctl.t_last is None:
            return gains
        t, x = ctl.t_last, ctl.x_last
        now = saturation_ratio(ctl, ctl.gains, t, x)
        new = saturation_ratio(ctl, gains, t, x)
        bound = max(1.0, now)
        if new <= bound:
            return gains

        def scaled(s):
            return ChainGains(np.column_stack([gains.kp * s * s, gains.kd * s]), gains.names)

        lo, hi = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if saturation_ratio(ctl, scaled(mid), t, x) <= bound:
                lo = mid
            else:
                hi = mid
        raise GainError(f"the new gains refused: at the current state they ask {100 * new:.0f} % "
                        f"of the effort limits (the running gains {100 * now:.0f} %), the "
                        f"command would saturate; the largest that would not: "
                        f"{self.largest_gains(values, gains, lo)}")

    def _check_reference_effort(self) -> None:
        """Refuse a reference whose own torque (the law's feedforward at zero error) leaves
        the effort limits within its first 10 s (or its duration)."""
        ctl = self.controller
        lim = ctl.effort_limit
        law = getattr(ctl, "law", None)  # None: adaptive, its nominal model's feedforward
        if not np.isfinite(lim).any() or (law is not None and law.__name__ != "computed_torque"):
            return
        end = getattr(ctl.reference, "duration", None) or 10.0
        peak, when = reference_effort(self.model, ctl.reference, 0.0, float(min(end, 10.0)))
        over = np.flatnonzero(peak > lim)
        if over.size:
            j = int(over[np.argmax(peak[over] / lim[over])])
            raise ValueError(f"the reference needs {peak[j]:.1f} N·m on joint "
                             f"'{self.model.joint_names[j]}' at t = {when[j]:.2f} s, over its "
                             f"effort limit {lim[j]:g} N·m: the loop cannot follow it there "
                             "(slow the reference, or raise effort_limits if the robot can)")

    def largest_gains(self, values: dict, gains, scale: float) -> str:
        """``natural_frequency`` (or ``kp``, ``kd``) ``scale`` times faster, per joint."""
        if values.get("adaptive.enabled"):  # the linear part's fast modes: M(q)⁻¹ K_D's
            if values.get("adaptive.lambda") is None and values.get("adaptive.kd") is None:
                return f"adaptive.rate {values['adaptive.rate'] * scale:.3g} 1/s"
            return f"adaptive.lambda and adaptive.kd × {scale:.3g}"
        g = self.controller.gains if gains is None else gains
        if values.get("natural_frequency") is not None:
            w = np.sqrt(np.asarray(g.kp, float)) * scale
            return f"natural_frequency {np.round(w, 1).tolist()} rad/s (the same damping)"
        kp, kd = np.asarray(g.kp, float) * scale ** 2, np.asarray(g.kd, float) * scale
        return (f"kp {np.round(kp, 1).tolist()} with kd {np.round(kd, 2).tolist()} (the same "
                "damping ratios)")

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: JointState):
        return self.reader.read(msg)

    def parse_state_cdr(self, buf: bytes):
        return self.reader.read_cdr(buf)

    def publish_command(self, u: np.ndarray) -> None:
        order = self.command_order
        data = (u if order is None else u[order]).tolist()
        if self.cdr_io:
            self.cmd_pub.publish(self._cmd_cdr.fill(data))
            return
        self._cmd.data = data
        self.cmd_pub.publish(self._cmd)

    def on_reference_start(self, t: float, x: np.ndarray) -> None:
        """``resume_blend``: a start far from the reference blends onto it (quintic); a start
        with a joint faster than ``recovery_speed`` first brings the arm to rest
        (:meth:`recovery_evaluation`)."""
        T = self.params["resume_blend"]
        self.recovering = False
        if T <= 0.0:
            return
        n = self.model.n
        speed = float(np.abs(x[n:]).max())
        if self.params["recovery_speed"] > 0.0 and speed > self.params["recovery_speed"]:
            self.recovering = True
            self._recovery_start = t
            self.get_logger().warning(
                f"starting with a joint at {speed:.3g} rad/s: bringing the arm to rest within "
                f"the effort limits, then blending onto the reference (at least {T:g} s)")
            return
        self._blend_from(t, x)

    def recovery_evaluation(self, t: float, x: np.ndarray, ev):
        """While recovering: gravity compensation plus damping toward rest at
        ``safe_damping`` — :func:`~fblin_ros.laws.computed_torque.hold_command` at the fresh
        state, within the effort limits; once every joint is slower than ``recovery_speed`` the
        controller restarts there and blends onto the reference (the law's evaluation then)."""
        n = self.model.n
        ctl = self.controller
        if float(np.abs(x[n:]).max()) <= self.params["recovery_speed"]:
            self.recovering = False
            self.get_logger().info(f"at rest after {t - self._recovery_start:.3f} s: blending "
                                   "onto the reference")
            ctl.reset(t, x)
            self._blend_from(t, x)
            return ctl.update(t, x)
        period = ctl.hold_period or 0.0
        u = hold_command(self.model, x[:n], x[n:], self.params["safe_damping"], 0.0,
                         period=period)
        lim = ctl.effort_limit
        u = np.clip(u, -lim, lim)
        brake = Evaluation(u, ev.xi_dot, ev.error, ev.reference,
                           {**ev.status, "recovering": True})
        ctl.last = brake  # what the robot holds (a stale state's safe command starts from it)
        return brake

    def _blend_from(self, t: float, x: np.ndarray) -> None:
        T = self.params["resume_blend"]
        n = self.model.n
        ref = self.controller.reference
        if isinstance(ref, ResumeBlend):
            ref = ref.base  # a restart blends onto the trajectory, not onto the last blend
        err = x[:n] - ref.derivatives(t)[0]
        if self.controller._wrap is not None:
            err[self.controller._wrap] = wrap_to_pi(err[self.controller._wrap])
        worst = float(np.abs(err).max())
        if worst <= self.params["resume_threshold"]:
            if ref is not self.controller.reference:
                self.controller.set_reference(ref)  # the last start's blend is over
            return
        blend, T = resume_blend_within_limits(self.model, ref, t, x, T,
                                              self.controller.effort_limit)
        self.controller.set_reference(blend)
        stretched = "" if T <= self.params["resume_blend"] else (
            f", stretched from resume_blend = {self.params['resume_blend']:g} s so that its "
            f"torque stays within {BLEND_EFFORT_MARGIN:.0%} of the effort limits")
        self.get_logger().warning(
            f"starting {worst:.3g} from the reference: blending onto it over {T:.3g} s (quintic "
            f"from the measured state{stretched})")

    def publish_safe_command(self) -> None:
        """``safe_command(safe_mode)`` timed from the last valid state (:meth:`safe_timing`)."""
        elapsed, start, period = self.safe_timing()
        self.publish_command(self.controller.safe_command(
            self.params["safe_mode"], elapsed=elapsed, start=start, period=period))

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        if self.t0 is None or self.controller.t_last is None:
            self.get_logger().warning("trajectory ignored: no state received yet")
            return
        stamp = stamp_to_sec(msg.header.stamp)
        start = self.controller.t_last if stamp == 0.0 else stamp - self.t0
        try:
            times, P, V, A = conv.trajectory_arrays(msg, self.model.joint_names, start)
            reference = continue_trajectory(self.controller.reference, start, times, P, V, A)
            self.controller.set_reference(reference, clip=True)  # q_d kept inside the limits
        except ValueError as exc:
            self.get_logger().error(f"trajectory rejected: {exc}")
            return
        self.get_logger().info(f"following a trajectory of {len(msg.points)} point(s) until "
                               f"t = {reference.times[-1]:.3f} s")


def main(args=None) -> int:
    return run(ComputedTorqueNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
