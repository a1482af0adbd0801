"""``pfl_controller``: joint_states → effort_controller/commands by partial feedback linearization.

Collocated (18) or non-collocated (29) PFL (lecture 2.1.2, :mod:`fblin_ros.laws.partial`) on an
underactuated URDF robot, the passive/actuated split given by joint names. Subscribes
``joint_states`` (sensor_msgs/JointState, joints mapped by name, extra joints ignored); publishes
``effort_controller/commands`` (std_msgs/Float64MultiArray, **the actuated joints only**, in the
order of ``actuated``), then ``~/reference`` (JointTrajectory, one point: y_d, ẏ_d, ÿ_d of the
output joints), ``~/error`` (JointState of the output joints: position = y − y_d, velocity =
ẏ − ẏ_d, effort = the command when it has one value per output joint) and ``/diagnostics``
(``singular``, ``saturated``, and ``coupling`` = σ_min(M12)/tr M against
``coupling_threshold`` in the non-collocated case). Bad or stale states: zero effort
(:meth:`PFLController.safe_command`, its only mode, so the node has no ``safe_mode`` parameter).
Parameters: :data:`fblin_ros.params.manipulator.PFL_PARAMS`.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from fblin_ros.params.manipulator import PFL_PARAMS, joint_gains_from, pfl_from_params
from fblin_ros.ros import conversions as conv
from fblin_ros import topics
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.ros.runner import run
from fblin_ros.ros.telemetry import IF_SAME_SIZE, Telemetry


class PFLNode(ControllerNode):
    """PFL controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        super().__init__("pfl_controller", JointState, topics.JOINT_STATES,
                         extra_params=PFL_PARAMS, **node_kwargs)
        self.controller = pfl_from_params(self.params.values)
        self.model = self.controller.model
        self.output_names = list(self.controller.output_names)
        split = self.controller.split
        self.actuated = list(split.actuated_names)
        self.reader = conv.JointStateReader(self.model.joint_names)
        self.cmd_pub = self.create_publisher(Float64MultiArray, topics.EFFORT_COMMANDS,
                                             CONTROL_QOS)
        # the non-collocated command (m values) is not per output joint (ℓ): effort only if it is
        self.telemetry = Telemetry.joint_space(self.output_names, effort=IF_SAME_SIZE, node=self)
        self._cmd = Float64MultiArray()
        eig = np.round(self.controller.gains.eigenvalues(), 4)
        self.get_logger().info(
            f"{self.controller.mode} PFL: output {self.output_names}, passive "
            f"{list(split.passive_names)}, actuated {self.actuated}; closed-loop eigenvalues "
            f"{eig.tolist()}")

    def gains_from(self, values: dict):
        return joint_gains_from(values, self.output_names)

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: JointState):
        return self.reader.read(msg)

    def publish_command(self, u: np.ndarray) -> None:
        self._cmd.data = u.tolist()
        self.cmd_pub.publish(self._cmd)

    def publish_safe_command(self) -> None:
        """Zero effort, the PFL controller's one safe command (no ``safe_mode`` to choose)."""
        self.publish_command(self.controller.safe_command("zero"))


def main(args=None) -> int:
    return run(PFLNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
