"""The base of the controllers that read odometry and send one command: the unicycle (cmd_vel),
the planar UAV and the quadrotor (cmd_wrench).

:class:`OdometryControllerNode` subscribes nav_msgs/Odometry on ``odom`` (REP-105: pose in
``odom``, twist in ``base_link``; the header stamp is the time of the law) and a nav_msgs/Path on
its :attr:`~OdometryControllerNode.path_topic`, keeps the last state's stamp for a stamped
command, and logs the node's start with the closed-loop eigenvalues. A Path that comes before the
first state, one it follows and one it rejects go to the hooks
:meth:`~OdometryControllerNode.path_before_state`,
:meth:`~OdometryControllerNode.follow_path` and :meth:`~OdometryControllerNode.path_rejected`.
The REP-105 message conversions of a 3-D state (:func:`odometry_of`, :func:`odometry_fields`,
:func:`read_odometry_with`) take the plant's plain-array conversions.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from nav_msgs.msg import Odometry, Path

from fblin_ros import topics
from fblin_ros.params.spec import Param
from fblin_ros.plants.thrust_vectored import OdometryFields
from fblin_ros.ros.controller_node import ControllerNode
from fblin_ros.ros.conversions import StateError, sec_to_stamp, stamp_to_sec


def odometry_of(t: float, fields: OdometryFields, odom_frame: str = "odom",
                base_frame: str = "base_link", msg: Odometry | None = None) -> Odometry:
    """REP-105 Odometry stamped ``t`` [s] holding ``fields`` (a plant's ``state_to_odometry``);
    ``msg`` is filled in place when given."""
    msg = msg or Odometry()
    msg.header.stamp = sec_to_stamp(t)
    msg.header.frame_id = odom_frame
    msg.child_frame_id = base_frame
    (px, py, pz), (qx, qy, qz, qw), (vx, vy, vz), (wx, wy, wz) = fields
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = px, py, pz
    q.x, q.y, q.z, q.w = qx, qy, qz, qw
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    lin.x, lin.y, lin.z = vx, vy, vz
    ang.x, ang.y, ang.z = wx, wy, wz
    return msg


def odometry_fields(msg: Odometry) -> OdometryFields:
    """The pose and twist of an Odometry as plain tuples (:data:`OdometryFields`)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    return (p.x, p.y, p.z), (q.x, q.y, q.z, q.w), (lin.x, lin.y, lin.z), (ang.x, ang.y, ang.z)


def read_odometry_with(msg: Odometry, to_state: Callable[..., np.ndarray]
                       ) -> tuple[float, np.ndarray]:
    """``(t [s], x)`` of an Odometry message, ``x = to_state(*fields)`` (a plant's
    ``odometry_to_state``); its ValueError — NaN/inf, a zero quaternion — is a ``StateError``."""
    try:
        x = to_state(*odometry_fields(msg))
    except ValueError as exc:
        raise StateError(str(exc)) from None
    return stamp_to_sec(msg.header.stamp), x


class OdometryControllerNode(ControllerNode):
    """A controller node with odometry in, one command out and a Path for a new reference.

    Subclasses set ``self.controller``, their command publisher ``cmd_pub`` and telemetry, and
    implement :meth:`follow_path`; :attr:`_stamp` holds the stamp a stamped command carries.
    """

    #: the topic of the nav_msgs/Path a new reference comes on
    path_topic: str = topics.PATH
    #: what the log calls that Path
    path_word: str = "path"

    def __init__(self, name: str, *, extra_params: Sequence[Param] = (), **node_kwargs) -> None:
        super().__init__(name, Odometry, topics.ODOM, extra_params=extra_params, **node_kwargs)
        #: the stamp the next stamped command carries (the last state's; None before one)
        self._stamp = None
        self.path_sub = self.create_subscription(Path, self.path_topic, self._on_path, 10)

    def log_start(self, summary: str) -> None:
        """The start-up log line: ``summary``, then the closed-loop eigenvalues."""
        eig = np.round(np.unique(self.controller.gains.eigenvalues()), 4)
        self.get_logger().info(f"{summary}; closed-loop eigenvalues {eig.tolist()}")

    # -- the Path -----------------------------------------------------------------------------
    def follow_path(self, msg: Path, t_now: float) -> str:
        """Make the Path the controller's reference from ``t_now`` [s] (controller time) on and
        say so (the log line); ``ValueError`` rejects it, the current reference stays."""
        raise NotImplementedError

    def path_before_state(self, msg: Path) -> None:
        """A Path before the first state: ignored, with a warning (override to keep it)."""
        self.get_logger().warning(f"{self.path_word} ignored: no state received yet")

    def path_rejected(self, exc: ValueError) -> None:
        """A Path :meth:`follow_path` refused: logged with the reason."""
        self.get_logger().error(f"{self.path_word} rejected: {exc}")

    def _on_path(self, msg: Path) -> None:
        if self.t0 is None or self.controller.t_last is None:
            self.path_before_state(msg)
            return
        try:
            text = self.follow_path(msg, self.controller.t_last)
        except ValueError as exc:
            self.path_rejected(exc)
            return
        self.get_logger().info(text)
