"""The controller telemetry every joint-space and mobile controller publishes, one writer for all.

After the command, a controller publishes (each stamped like the state it answers):

* ``~/reference`` trajectory_msgs/JointTrajectory, one point: ``y_d, ẏ_d, ÿ_d`` (rows 0..2 of the
  reference derivatives) under ``reference_names``;
* ``~/error`` sensor_msgs/JointState under ``error_names``: ``position`` and ``velocity`` are the
  entries of the linear error ``z`` (``ż = A z``) at ``position_index`` / ``velocity_index``,
  ``effort`` the command ``u`` (when ``effort`` says so);
* ``~/xi`` sensor_msgs/JointState under ``xi_names`` (dynamic laws only): position ``ξ``,
  velocity ``ξ̇``.

The messages are allocated once and refilled; arrays go in as ``array('d')``, which the generated
setters take without a per-element check (a third of the cost of new messages from lists). The
layout equals :func:`fblin_ros.ros.conversions.reference_point` / ``joint_state`` (tested).
"""
from __future__ import annotations

from array import array
from collections.abc import Sequence

from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fblin_ros.ros import topics
from fblin_ros.ros.qos import CONTROL_QOS

#: ``effort`` of :class:`Telemetry`: always ``u``; ``u`` only when it has one value per error name
#: (PFL: the non-collocated command is not per output); never
ALWAYS, IF_SAME_SIZE, NEVER = "always", "if_same_size", "never"


def _picker(index: Sequence[int]):
    """``list → the entries at index`` as a slice when contiguous (no per-entry work)."""
    idx = list(index)
    if idx and idx == list(range(idx[0], idx[0] + len(idx))):
        sl = slice(idx[0], idx[0] + len(idx))
        return lambda values: values[sl]
    return lambda values: [values[i] for i in idx]


class Telemetry:
    """Writer of ``~/reference``, ``~/error`` and ``~/xi`` for one controller node.

    Parameters
    ----------
    reference_names, error_names : sequence of str
        ``joint_names`` of the reference and ``name`` of the error message.
    position_index, velocity_index : sequence of int
        Where in the error ``z`` the ``position`` and ``velocity`` entries come from.
    effort : {"always", "if_same_size", "never"}
        Whether ``effort`` carries the command ``u``.
    xi_names : sequence of str, optional
        Names of the compensator ``ξ``; ``None`` for a static law (no ``~/xi``).
    node : Node, optional
        Creates the publishers (``publish``); without one, ``fill`` builds the messages only.
    """

    def __init__(self, reference_names: Sequence[str], error_names: Sequence[str],
                 position_index: Sequence[int], velocity_index: Sequence[int], *,
                 effort: str = ALWAYS, xi_names: Sequence[str] | None = None,
                 node: Node | None = None) -> None:
        if effort not in (ALWAYS, IF_SAME_SIZE, NEVER):
            raise ValueError(f"effort must be {ALWAYS}, {IF_SAME_SIZE} or {NEVER}, got {effort!r}")
        self.ref = JointTrajectory(joint_names=list(reference_names),
                                   points=[JointTrajectoryPoint()])
        self.err = JointState(name=list(error_names))
        self.xi = JointState(name=list(xi_names)) if xi_names is not None else None
        self._pos, self._vel = _picker(position_index), _picker(velocity_index)
        self._effort = effort
        self._n_err = len(error_names)
        self.ref_pub = self.err_pub = self.xi_pub = None
        if node is not None:
            self.ref_pub = node.create_publisher(JointTrajectory, topics.REFERENCE, CONTROL_QOS)
            self.err_pub = node.create_publisher(JointState, topics.ERROR, CONTROL_QOS)
            if self.xi is not None:
                self.xi_pub = node.create_publisher(JointState, topics.XI, CONTROL_QOS)

    @classmethod
    def joint_space(cls, names: Sequence[str], *, effort: str = ALWAYS,
                    node: Node | None = None) -> Telemetry:
        """The layout of a joint-space law: ``z = (e, ė)`` over ``names``."""
        n = len(names)
        return cls(names, names, range(n), range(n, 2 * n), effort=effort, node=node)

    def fill(self, stamp, ev, xi=None) -> tuple[JointTrajectory, JointState, JointState | None]:
        """The three messages for one evaluation ``ev`` (``ev.reference``, ``ev.error``,
        ``ev.u``, ``ev.xi_dot``) and the compensator ``xi``, stamped ``stamp``."""
        r = ev.reference
        pt = self.ref.points[0]
        pt.positions = array("d", r[0].tolist())
        pt.velocities = array("d", r[1].tolist())
        pt.accelerations = array("d", r[2].tolist())
        self.ref.header.stamp = stamp
        z = ev.error.tolist()
        err = self.err
        err.header.stamp = stamp
        err.position = array("d", self._pos(z))
        err.velocity = array("d", self._vel(z))
        if self._effort == ALWAYS or (self._effort == IF_SAME_SIZE and ev.u.size == self._n_err):
            err.effort = array("d", ev.u.tolist())
        if self.xi is not None:
            self.xi.header.stamp = stamp
            self.xi.position = array("d", xi.tolist())
            self.xi.velocity = array("d", ev.xi_dot.tolist())
        return self.ref, err, self.xi

    def publish(self, stamp, ev, xi=None) -> None:
        """``fill`` and publish on the node's telemetry topics."""
        ref, err, xi_msg = self.fill(stamp, ev, xi)
        self.ref_pub.publish(ref)
        self.err_pub.publish(err)
        if xi_msg is not None:
            self.xi_pub.publish(xi_msg)
