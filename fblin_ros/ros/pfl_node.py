"""``pfl_controller``: joint_states → effort_controller/commands by partial feedback linearization.

Collocated (18) or non-collocated (29) PFL (lecture 2.1.2, :mod:`fblin_ros.laws.partial`) on an
underactuated URDF robot, the passive/actuated split given by joint names. Subscribes
``joint_states`` (sensor_msgs/JointState, joints mapped by name, extra joints ignored); publishes
``effort_controller/commands`` (std_msgs/Float64MultiArray, **the actuated joints only**, in the
order of ``actuated``), then ``~/reference`` (JointTrajectory, one point: y_d, ẏ_d, ÿ_d of the
output joints), ``~/error`` (JointState of the output joints: position = y − y_d, velocity =
ẏ − ẏ_d, effort = the command when it has one value per output joint) and ``/diagnostics``
(``singular``, ``saturated``, and ``coupling`` = σ_min(M12)/tr M against
``coupling_threshold`` in the non-collocated case). Bad or stale states: zero effort.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from fblin_ros.laws.partial import COLLOCATED, MODES, JointSplit, PFLController
from fblin_ros.plants.manipulator import ManipulatorModel
from fblin_ros.ros import conversions as conv
from fblin_ros.params.spec import Param, one_of
from fblin_ros.paths import resolve_path
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import stamp_to_sec
from fblin_ros.ros.qos import CONTROL_QOS
from fblin_ros.params.manipulator import (JOINT_GAIN_PARAMS, JOINT_REFERENCE_PARAMS,
                                          joint_gains_from, joint_reference_from)
from fblin_ros.ros.runner import run

TELEMETRY_DEPTH = 200


class PFLNode(ControllerNode):
    """PFL controller node (see the module docstring for topics and parameters)."""

    def __init__(self, **node_kwargs) -> None:
        specs = [
            Param("urdf", "", "the controller's robot model (URDF path; relative paths are "
                  "looked up in the package's config/)", kind="string"),
            Param("mode", COLLOCATED, "collocated: y = actuated joints (18); noncollocated: "
                  "y = passive joints (29)", kind="string", check=one_of(*MODES)),
            Param("passive", None, "passive joints (default: those not in 'actuated')",
                  kind="string_array"),
            Param("actuated", None, "actuated joints, in command order (default: those not in "
                  "'passive')", kind="string_array"),
            Param("coupling_threshold", 0.01, "noncollocated: σ_min(M12)/tr M below this is "
                  "reported singular and the damped pseudo-inverse is used", minimum=1e-9,
                  maximum=0.999),
            Param("effort_limits", None, "|u| limits of the actuated joints [N·m or N] "
                  "(default: the URDF's)", kind="double_array", minimum=0.0),
            Param("gravity", 9.81, "gravity of the controller's model [m/s²]", minimum=0.0),
            *JOINT_GAIN_PARAMS, *JOINT_REFERENCE_PARAMS,
        ]
        super().__init__("pfl_controller", JointState, "joint_states", extra_params=specs,
                         **node_kwargs)
        p = self.params
        if not p["urdf"]:
            raise ValueError("parameter 'urdf' is required: the path of the robot's URDF")
        if p["passive"] is None and p["actuated"] is None:
            raise ValueError("give 'passive' or 'actuated' (joint names): which joints have "
                             "no actuator")
        self.model = ManipulatorModel.from_urdf(resolve_path(p["urdf"], what="URDF"),
                                                gravity=p["gravity"])
        split = JointSplit.from_names(self.model.joint_names, passive=p["passive"],
                                      actuated=p["actuated"])  # a bad name raises ValueError
        self.output_names = [self.model.joint_names[i] for i in split.output(p["mode"])]
        n_out = len(self.output_names)
        ref = joint_reference_from(p.values, n_out)
        limits = p["effort_limits"]
        self.controller = PFLController(
            self.model, ref, joint_gains_from(p.values, self.output_names),
            passive=split.passive_names, actuated=split.actuated_names, mode=p["mode"],
            coupling_threshold=p["coupling_threshold"],
            effort_limit=None if limits is None else np.broadcast_to(
                np.asarray(limits, float), (split.m,)))
        self.actuated = list(split.actuated_names)
        self.reader = conv.JointStateReader(self.model.joint_names)
        self.cmd_pub = self.create_publisher(Float64MultiArray, "effort_controller/commands",
                                             CONTROL_QOS)
        # deep queues: in lockstep the loop never waits for telemetry, a recorder may lag
        self.ref_pub = self.create_publisher(JointTrajectory, "~/reference", TELEMETRY_DEPTH)
        self.err_pub = self.create_publisher(JointState, "~/error", TELEMETRY_DEPTH)
        self._cmd = Float64MultiArray()
        self._zero = [0.0] * split.m
        eig = np.round(self.controller.gains.eigenvalues(), 4)
        self.get_logger().info(
            f"{p['mode']} PFL: output {self.output_names}, passive {list(split.passive_names)}, "
            f"actuated {self.actuated}; closed-loop eigenvalues {eig.tolist()}")

    # -- parameters ---------------------------------------------------------------------------
    def gains_from(self, values: dict):
        return joint_gains_from(values, self.output_names)

    # -- adapter ------------------------------------------------------------------------------
    def parse_state(self, msg: JointState):
        return self.reader.read(msg)

    def publish_command(self, u: np.ndarray) -> None:
        self._cmd.data = u.tolist()
        self.cmd_pub.publish(self._cmd)

    def publish_safe_command(self) -> None:
        self._cmd.data = self._zero
        self.cmd_pub.publish(self._cmd)

    def publish_telemetry(self, msg, t: float, ev) -> None:
        stamp = stamp_to_sec(msg.header.stamp)
        k = len(self.output_names)
        self.ref_pub.publish(conv.reference_point(stamp, self.output_names, ev.reference[:3]))
        self.err_pub.publish(conv.joint_state(stamp, self.output_names, ev.error[:k],
                                              ev.error[k:], ev.u if ev.u.size == k else None))


def main(args=None) -> int:
    return run(PFLNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
