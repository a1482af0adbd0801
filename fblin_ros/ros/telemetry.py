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
layout equals :func:`fblin_ros.ros.conversions.reference_point` / ``joint_state`` (tested). Under
a node's ``message_io: cdr`` :meth:`Telemetry.publish` sends the same messages as CDR bytes from
templates (:class:`fblin_ros.bag.encoders.CdrTemplate`: the bytes rclpy would send, for a fifth of
the cost).

The general-model controller, whose contract is std_msgs/Float64MultiArray throughout, publishes
the same three facts as labeled arrays stamped in their first entry (:class:`ArrayTelemetry`):
``~/reference`` ``[t, y_d, ẏ_d, …]``, ``~/error`` ``[t, z]``, ``~/compensator`` ``[t, ξ]``.
"""
from __future__ import annotations

from array import array
from collections.abc import Sequence

from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fblin_ros.bag.encoders import joint_state_template, joint_trajectory_point_template
from fblin_ros import topics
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
        A node whose ``cdr_io`` is true (``message_io: cdr``) gets them as CDR bytes.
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
        #: publish CDR bytes (the node's ``message_io: cdr``); templates per message size
        self.cdr = bool(getattr(node, "cdr_io", False))
        self._templates: dict[tuple, object] = {}
        if node is not None:
            self.ref_pub = node.create_publisher(JointTrajectory, topics.REFERENCE, CONTROL_QOS)
            self.err_pub = node.create_publisher(JointState, topics.ERROR, CONTROL_QOS)
            if self.xi is not None:
                self.xi_pub = node.create_publisher(JointState, topics.XI, CONTROL_QOS)

    @classmethod
    def joint_space(cls, names: Sequence[str], *, effort: str = ALWAYS,
                    xi_names: Sequence[str] | None = None,
                    node: Node | None = None) -> Telemetry:
        """The layout of a law whose error is ``z = (e, ė)`` over ``names`` (a joint-space law,
        the unicycle's planar position)."""
        n = len(names)
        return cls(names, names, range(n), range(n, 2 * n), effort=effort, xi_names=xi_names,
                   node=node)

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
        """``fill`` and publish on the node's telemetry topics (``stamp``: a Time message, or
        ``(sec, nanosec)`` under CDR)."""
        ref, err, xi_msg = (self.fill_cdr if self.cdr else self.fill)(stamp, ev, xi)
        self.ref_pub.publish(ref)
        self.err_pub.publish(err)
        if xi_msg is not None:
            self.xi_pub.publish(xi_msg)

    def fill_cdr(self, stamp, ev, xi=None) -> tuple[bytes, bytes, bytes | None]:
        """:meth:`fill` as CDR bytes: the three messages' serialized form."""
        if not isinstance(stamp, tuple):
            stamp = (stamp.sec, stamp.nanosec)
        r = ev.reference
        rows = (r[0].tolist(), r[1].tolist(), r[2].tolist())
        z = ev.error.tolist()
        pos, vel = self._pos(z), self._vel(z)
        u = ev.u.tolist() if (self._effort == ALWAYS or (
            self._effort == IF_SAME_SIZE and ev.u.size == self._n_err)) else []
        xis = (xi.tolist(), ev.xi_dot.tolist()) if self.xi is not None else ((), ())
        key = (len(rows[0]), len(rows[1]), len(rows[2]), len(pos), len(vel), len(u),
               len(xis[0]), len(xis[1]))
        tpl = self._templates.get(key)
        if tpl is None:
            tpl = self._templates[key] = self._make_templates(key)
        ref_t, err_t, xi_t = tpl
        ref = ref_t.fill(stamp, *(row for row in rows if row))
        err = err_t.fill(stamp, *(v for v in (pos, vel, u) if v))
        xi_b = None
        if xi_t is not None:
            xi_b = xi_t.fill(stamp, *(v for v in xis if v))
        return ref, err, xi_b

    def _make_templates(self, key: tuple) -> tuple:
        n0, n1, n2, n_pos, n_vel, n_u, n_xi, n_xi_dot = key
        ref = joint_trajectory_point_template(self.ref.joint_names, n0, n1, n2)
        err = joint_state_template(self.err.name, n_pos, n_vel, n_u)
        xi = None
        if self.xi is not None:
            xi = joint_state_template(self.xi.name, n_xi, n_xi_dot, 0)
        return ref, err, xi


def labeled_array(label: str, size: int) -> Float64MultiArray:
    """A Float64MultiArray whose one layout dimension names its ``size`` entries (``label``)."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=size)]
    return msg


class ArrayTelemetry:
    """Writer of ``~/reference``, ``~/error`` and ``~/compensator`` as stamped Float64MultiArray.

    Each message is ``[t, …]``: the time [s] first, then the reference derivatives ``y_d^{(j)}``
    row-major (``reference_rows`` rows of ``len(output_names)``), the error ``z`` (``ż = A z``,
    entries named ``error_names``) or the compensator ``ξ`` (``xi_names``; ``None``: a static law,
    no ``~/compensator``). The layout labels say so, for a reader of the bag alone.

    Parameters
    ----------
    output_names : sequence of str
    reference_rows : int
        Rows of ``ev.reference`` published (``max γ + 1``, at least 3).
    error_names : sequence of str
    xi_names : sequence of str, optional
    node : Node, optional
        Creates the publishers (``publish``); without one, ``fill`` builds the messages only.
    """

    def __init__(self, output_names: Sequence[str], reference_rows: int,
                 error_names: Sequence[str], xi_names: Sequence[str] | None = None, *,
                 node: Node | None = None) -> None:
        self.ref = labeled_array("t,y_d^(0..%d) x %s row-major" % (reference_rows - 1,
                                                                     ",".join(output_names)),
                                 1 + reference_rows * len(output_names))
        self.err = labeled_array("t," + ",".join(error_names), 1 + len(error_names))
        self.xi = (labeled_array("t," + ",".join(xi_names), 1 + len(xi_names))
                   if xi_names else None)
        self.ref_pub = self.err_pub = self.xi_pub = None
        if node is not None:
            self.ref_pub = node.create_publisher(Float64MultiArray, topics.REFERENCE, CONTROL_QOS)
            self.err_pub = node.create_publisher(Float64MultiArray, topics.ERROR, CONTROL_QOS)
            if self.xi is not None:
                self.xi_pub = node.create_publisher(Float64MultiArray, topics.COMPENSATOR,
                                                    CONTROL_QOS)

    def fill(self, t: float, ev, xi=None):
        """The messages for one evaluation ``ev`` at time ``t`` [s] and the compensator ``xi``."""
        self.ref.data = [t, *ev.reference.ravel().tolist()]
        self.err.data = [t, *ev.error.tolist()]
        if self.xi is not None:
            self.xi.data = [t, *xi.tolist()]
        return self.ref, self.err, self.xi

    def publish(self, t: float, ev, xi=None) -> None:
        """``fill`` and publish on the node's telemetry topics."""
        ref, err, xi_msg = self.fill(t, ev, xi)
        self.ref_pub.publish(ref)
        self.err_pub.publish(err)
        if xi_msg is not None:
            self.xi_pub.publish(xi_msg)

    @property
    def publishers(self) -> list:
        return [p for p in (self.ref_pub, self.err_pub, self.xi_pub) if p is not None]
