"""``computed_torque``: joint_states → effort_controller/commands by computed torque (7), (10).

Subscribes ``joint_states`` (sensor_msgs/JointState, joints mapped by name) and
``joint_trajectory`` (trajectory_msgs/JointTrajectory: followed from its arrival, or from its
header stamp if set); publishes ``effort_controller/commands`` (std_msgs/Float64MultiArray in the
order of ``joints``, what ros2_control's JointGroupEffortController takes), then
``~/reference`` (JointTrajectory, one point: q_d, q̇_d, q̈_d), ``~/error`` (JointState: position
= q − q_d, velocity = q̇ − q̇_d, effort = the command u [N·m]; stamped like the state it answers)
and ``/diagnostics``. Telemetry is in URDF joint order. Bad or stale states: the ``safe_mode``
command — ``gravity`` (hold: N(q) at the last valid configuration) or ``zero``.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from fblin_ros.laws.computed_torque import ComputedTorqueController, joint_gains
from fblin_ros.plants.manipulator import ManipulatorModel
from fblin_ros.references.joint import JointTrajectoryReference, joint_reference
from fblin_ros.ros import conversions as conv
from fblin_ros.ros.common import (CONTROL_QOS, ControllerNode, Param, one_of, resolve_path,
                                  stamp_to_sec)
from fblin_ros.ros.runner import run


def gain_params() -> list[Param]:
    return [
        Param("kp", None, "position gains k_p [1/s²], one per joint or one for all",
              kind="double_array", dynamic=True),
        Param("kd", None, "velocity gains k_d [1/s], one per joint or one for all",
              kind="double_array", dynamic=True),
        Param("natural_frequency", None, "instead of kp, kd: ω_n [rad/s] per joint or one",
              kind="double_array", dynamic=True),
        Param("damping", None, "with natural_frequency: ζ per joint or one",
              kind="double_array", dynamic=True),
    ]


def reference_params() -> list[Param]:
    return [
        Param("reference.type", "sinusoid", "sinusoid | setpoint | quintic", kind="string",
              check=one_of("sinusoid", "setpoint", "quintic")),
        Param("reference.offset", [0.0], "q_d offset / setpoint / quintic start [rad]",
              kind="double_array"),
        Param("reference.amplitude", [0.0], "sinusoid amplitude [rad]", kind="double_array"),
        Param("reference.frequency", [0.0], "sinusoid frequency [Hz]", kind="double_array",
              minimum=0.0),
        Param("reference.phase", [0.0], "sinusoid phase [rad]", kind="double_array"),
        Param("reference.goal", None, "quintic goal [rad]", kind="double_array"),
        Param("reference.duration", 2.0, "quintic duration [s]", minimum=1e-3),
    ]


def reference_from(values: dict, n: int):
    """The joint reference the ``reference.*`` parameters describe, for ``n`` joints."""
    return joint_reference(values["reference.type"], n, offset=values["reference.offset"],
                           amplitude=values["reference.amplitude"],
                           frequency=values["reference.frequency"],
                           phase=values["reference.phase"], goal=values["reference.goal"],
                           duration=values["reference.duration"])


def gains_from(values: dict, joints) -> object:
    """ChainGains from a parameter dict (kp/kd or natural_frequency/damping)."""
    return joint_gains(n=len(joints), kp=values.get("kp"), kd=values.get("kd"),
                       natural_frequency=values.get("natural_frequency"),
                       damping=values.get("damping"), names=tuple(joints))


class ComputedTorqueNode(ControllerNode):
    """Computed-torque controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            Param("urdf", "", "the controller's robot model (URDF path; relative paths are "
                  "looked up in the package's config/)", kind="string"),
            Param("joints", None, "controlled joints, in command order (default: all URDF "
                  "joints)", kind="string_array"),
            Param("law", "computed_torque", "computed_torque | pd_gravity (baseline)",
                  kind="string", check=one_of("computed_torque", "pd_gravity")),
            Param("effort_limits", None, "|u| limits [N·m] (default: the URDF's)",
                  kind="double_array", minimum=0.0),
            Param("safe_mode", "gravity", "command on a bad or stale state: gravity (N(q) at the "
                  "last valid q) | zero", kind="string", check=one_of("gravity", "zero")),
            Param("gravity", 9.81, "gravity of the controller's model [m/s²]", minimum=0.0),
            *gain_params(), *reference_params(),
        ]
        super().__init__("computed_torque", JointState, "joint_states", extra_params=specs,
                         on_change=self._on_gains_change, **node_kwargs)
        p = self.params
        if not p["urdf"]:
            raise ValueError("parameter 'urdf' is required: the path of the robot's URDF")
        self.model = ManipulatorModel.from_urdf(resolve_path(p["urdf"], what="URDF"),
                                                gravity=p["gravity"])
        joints = list(p["joints"] or self.model.joint_names)
        if len(joints) != self.model.n:
            raise ValueError(f"computed torque needs every joint actuated: 'joints' lists "
                             f"{len(joints)} of the model's {self.model.n}; use pfl_controller "
                             "for an underactuated robot")
        # the law runs in URDF order; commands go out in the order of `joints`
        self.command_order = self.model.joint_indices(joints)  # raises for an unknown joint
        self.joints = joints
        model_joints = list(self.model.joint_names)
        gains = gains_from(p.values, model_joints)
        n = len(joints)
        ref = reference_from(p.values, n)
        limits = p["effort_limits"]
        self.controller = ComputedTorqueController(
            self.model, ref, gains, law=p["law"],
            effort_limit=None if limits is None else np.broadcast_to(np.asarray(limits), (n,)))
        self.reader = conv.JointStateReader(model_joints)
        self.telemetry = conv.JointTelemetry(model_joints)
        self.cmd_pub = self.create_publisher(Float64MultiArray, "effort_controller/commands",
                                             CONTROL_QOS)
        self.ref_pub = self.create_publisher(JointTrajectory, "~/reference", CONTROL_QOS)
        self.err_pub = self.create_publisher(JointState, "~/error", CONTROL_QOS)
        self.traj_sub = self.create_subscription(JointTrajectory, "joint_trajectory",
                                                 self._on_trajectory, 10)
        self._cmd = Float64MultiArray()
        eig = np.round(gains.eigenvalues(), 4)
        self.get_logger().info(f"computed torque on {joints}; closed-loop eigenvalues {eig.tolist()}")

    # -- parameters ---------------------------------------------------------------------------
    def _on_gains_change(self, values: dict) -> None:
        if getattr(self, "controller", None) is None:
            return
        gains = gains_from(values, list(self.model.joint_names))  # GainError (a ValueError) rejects the change
        self.controller.set_gains(gains)
        self.get_logger().info(f"new gains; closed-loop eigenvalues "
                               f"{np.round(gains.eigenvalues(), 4).tolist()}")

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: JointState):
        t, x = self.reader.read(msg)
        return t, x

    def publish_command(self, u: np.ndarray) -> None:
        self._cmd.data = u[self.command_order].tolist()
        self.cmd_pub.publish(self._cmd)

    def publish_safe_command(self) -> None:
        n = len(self.joints)
        last = self.controller.last  # the last valid evaluation
        if self.params["safe_mode"] == "gravity" and last is not None:
            q = last.reference[0] + last.error[:n]
            u = np.clip(self.model.gravity(q), -self.controller.effort_limit,
                        self.controller.effort_limit)
        else:
            u = np.zeros(n)
        self.cmd_pub.publish(conv.float_array(u[self.command_order]))

    def publish_telemetry(self, msg, t: float, ev) -> None:
        stamp = msg.header.stamp
        self.ref_pub.publish(self.telemetry.reference(stamp, ev.reference))
        self.err_pub.publish(self.telemetry.error(stamp, ev.error, ev.u))

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        if self.t0 is None or self.controller.t_last is None:
            self.get_logger().warning("trajectory ignored: no state received yet")
            return
        stamp = stamp_to_sec(msg.header.stamp)
        start = self.controller.t_last if stamp == 0.0 else stamp - self.t0
        try:
            times, P, V, A = conv.trajectory_arrays(msg, self.model.joint_names, start)
            if times[0] > start + 1e-9:
                # begin from where the robot's reference is now, so q_d stays continuous
                cur = self.controller.reference.derivatives(start)
                times = np.concatenate([[start], times])
                P = np.vstack([cur[0], P])
                if V is not None:
                    V = np.vstack([cur[1], V])
                    A = np.vstack([cur[2], A])
            self.controller.reference = JointTrajectoryReference(times, P, V, A)
        except ValueError as exc:
            self.get_logger().error(f"trajectory rejected: {exc}")
            return
        self.get_logger().info(f"following a trajectory of {len(msg.points)} point(s) until "
                               f"t = {times[-1]:.3f} s")


def main(args=None) -> int:
    return run(ComputedTorqueNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
