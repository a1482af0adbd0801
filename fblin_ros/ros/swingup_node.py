"""``swingup_controller``: joint_states → effort_controller/commands by Spong's acrobot swing-up.

Energy pumping through collocated PFL (18) far from the upright, the LQR of the linearization
about the upright near it (:mod:`fblin_ros.laws.swingup`), the elbow torque limited to
``torque_limit`` in both phases. Subscribes ``joint_states`` (sensor_msgs/JointState, joints mapped
by name); publishes ``effort_controller/commands`` (std_msgs/Float64MultiArray, **one value**: the
driven joint's torque [N·m]), then ``~/reference`` (JointTrajectory, one point: the upright
``q*``), ``~/error`` (JointState: position = the wrapped ``q − q*``, velocity = ``q̇``) and
``/diagnostics``: the phase as the message (``swing: pumping energy`` / ``balance: LQR``, reported
at once when it changes) with ``energy_error`` ``E − E*`` [J], ``lqr_cost`` ``x̃ᵀ S x̃`` and
``saturated`` as values. Bad or stale states: zero torque. Parameters:
:data:`fblin_ros.params.swingup.SWINGUP_PARAMS`.
"""
from __future__ import annotations

from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fblin_ros.params.swingup import SWINGUP_PARAMS, swingup_from_params
from fblin_ros.ros import conversions as conv
from fblin_ros import topics
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.diagnostics import OK
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import IF_SAME_SIZE, Telemetry

#: the diagnostic message of each phase
PHASE_MESSAGES = {"swing": "swing: pumping energy (collocated PFL)", "balance": "balance: LQR"}


class SwingUpNode(ControllerNode):
    """Acrobot swing-up node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("swingup_controller", JointState, topics.JOINT_STATES,
                         extra_params=SWINGUP_PARAMS, **node_kwargs)
        self.controller = swingup_from_params(self.params.values)
        self.model = self.controller.model
        names = list(self.model.joint_names)
        self.reader = conv.JointStateReader(names)
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS,
                                             CONTROL_QOS)
        self.telemetry = Telemetry.joint_space(names, effort=IF_SAME_SIZE, node=self)
        self._cmd = Float64MultiArray()
        self._phase = None
        p = self.controller.params
        driven = self.model.joint_names[self.controller.split.actuated[0]]
        self.get_logger().info(
            f"swing-up on {self.model.source}: passive {self.params['passive']}, driven "
            f"{driven}, |u| <= {p.torque_limit:g} N·m, upright {self.params['upright']}, target "
            f"energy {self.controller.target_energy:.4g} J")

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: JointState):
        return self.reader.read(msg)

    def publish_command(self, u) -> None:
        self._cmd.data = u.tolist()
        self.cmd_pub.publish(self._cmd)

    def publish_safe_command(self) -> None:
        """Zero torque (the swing-up has no other safe command)."""
        self.publish_command(self.controller.safe_command())

    def status_values(self, ev):
        s = ev.status
        return OK, PHASE_MESSAGES[s["phase"]], {
            "updates": self.n_updates, "rejected_states": self.n_rejected, "phase": s["phase"],
            "energy_error": s["energy_error"], "lqr_cost": s["lqr_cost"],
            "saturated": s["saturated"]}

    def _flags_changed(self, ev) -> bool:
        changed = ev.status["phase"] != self._phase  # the phase is what this node reports
        self._phase = ev.status["phase"]
        return changed


def main(args=None) -> int:
    return run(SwingUpNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
