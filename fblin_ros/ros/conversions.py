"""Message ↔ array conversions, defined once (STYLE.md 14). Set fields with ``.tolist()`` and read
them with ``np.asarray``: (de)serialization costs more than the dynamics here."""
from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from builtin_interfaces.msg import Duration, Time as TimeMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from fblin_ros.bag.cdr import JointStateDecoder
from fblin_ros.bag.cdr import odometry as _odometry_cdr

#: the CDR encapsulation a raw message must start with to be read here: classic CDR, little-endian
CDR_LE = b"\x00\x01"


class StateError(ValueError):
    """A state message the controller cannot use (NaN, a missing joint, a wrong size)."""


def _deserialize(buf: bytes, cls, what: str):
    """A raw message that is not little-endian classic CDR, read by rclpy (``StateError`` when
    it cannot be)."""
    from rclpy.serialization import deserialize_message

    try:
        return deserialize_message(buf, cls)
    except Exception as exc:  # rclpy raises its own error types
        raise StateError(f"malformed {what} ({len(buf)} bytes): {exc}") from None


# -- time stamps ------------------------------------------------------------------------------
def stamp_to_sec(stamp) -> float:
    """``builtin_interfaces/Time`` → seconds (float)."""
    return stamp.sec + stamp.nanosec * 1e-9


def sec_to_stamp(t: float) -> TimeMsg:
    """Seconds → ``builtin_interfaces/Time`` (rounded to the nanosecond)."""
    ns = int(round(t * 1e9))
    return TimeMsg(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def duration(t: float) -> Duration:
    """Seconds → ``builtin_interfaces/Duration`` (rounded to the nanosecond)."""
    ns = int(round(t * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


# -- joint space ------------------------------------------------------------------------------


class JointStateReader:
    """``sensor_msgs/JointState`` → ``(t, x = (q, q̇))`` for the ``joints`` named, in that order.

    Joints are matched by name, in any order; extra joints are ignored. The name → index map is
    cached for the last name list seen, so steady streams cost one tuple comparison.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        self.joints = tuple(joints)
        self._names: tuple[str, ...] | None = None
        self._idx: np.ndarray | None = None
        self._decoder = JointStateDecoder()

    def _index(self, names: Sequence[str]) -> np.ndarray:
        key = tuple(names)
        if key != self._names:
            where = {n: i for i, n in enumerate(key)}
            missing = [j for j in self.joints if j not in where]
            if missing:
                raise StateError(f"joint_states lacks joint(s) {missing} (has {list(key)})")
            idx = np.array([where[j] for j in self.joints], dtype=int)
            # the common case, the message in our order with nothing extra: no fancy indexing;
            # else the rows of (q, q̇) within (positions, velocities), built once per name list
            self._idx = None if np.array_equal(idx, np.arange(len(key))) else np.concatenate(
                [idx, idx + len(key)])
            self._names = key
        return self._idx

    def read(self, msg: JointState) -> tuple[float, np.ndarray]:
        # array('d') + array('d') is one C concatenation, then one copy into numpy
        return stamp_to_sec(msg.header.stamp), self._state(msg.name, msg.position, msg.velocity)

    def read_cdr(self, buf: bytes) -> tuple[float, np.ndarray, tuple[int, int]]:
        """:meth:`read` of the CDR bytes of a JointState (a raw subscription's message), plus the
        stamp ``(sec, nanosec)``: the same numbers without an rclpy message — a stream whose frame
        and names do not change is one ``struct`` call (:class:`JointStateDecoder`). Bytes that
        are not a JointState raise :class:`StateError`; a big-endian message is read by rclpy."""
        if buf[:2] != CDR_LE:
            return self._read_foreign(buf)
        try:
            stamp_ns, names, pos, vel, _ = self._decoder(buf)
        except (struct.error, IndexError, UnicodeDecodeError) as exc:
            raise StateError(f"malformed joint_states ({len(buf)} bytes of CDR): {exc}") from None
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        return sec + nsec * 1e-9, self._state(names, pos, vel), (sec, nsec)

    def cached_layout(self) -> tuple | None:
        """The layout of the last CDR message read — :attr:`fblin_ros.bag.cdr.JointStateDecoder.
        layout` plus the message's index of each of :attr:`joints` — or None when it is not one
        a cached read takes (none yet, bytes after the effort, or not as many positions and
        velocities as names)."""
        layout = self._decoder.layout
        names = self._names
        if layout is None or names is None or names != self._decoder._names:
            return None
        m = len(names)
        if layout[3][:2] != (m, m):
            return None
        idx = list(range(len(self.joints))) if self._idx is None else \
            self._idx[:len(self.joints)].tolist()
        return (*layout, idx)

    def _read_foreign(self, buf: bytes) -> tuple[float, np.ndarray, tuple[int, int]]:
        msg = _deserialize(buf, JointState, "joint_states")
        t, x = self.read(msg)
        return t, x, (msg.header.stamp.sec, msg.header.stamp.nanosec)

    def _state(self, names, pos, vel) -> np.ndarray:
        idx = self._index(names)
        n = len(self._names)
        if len(pos) != n or len(vel) != n:
            raise StateError(f"joint_states has {n} names but {len(pos)} positions and "
                             f"{len(vel)} velocities")
        x = np.array(pos + vel, dtype=float)
        return x if idx is None else x[idx]


def joint_state(t: float, names: Sequence[str], q: np.ndarray, v: np.ndarray,
                effort: np.ndarray | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp = sec_to_stamp(t)
    msg.name = list(names)
    msg.position = q.tolist()
    msg.velocity = v.tolist()
    if effort is not None:
        msg.effort = effort.tolist()
    return msg


def float_array(values: np.ndarray) -> Float64MultiArray:
    msg = Float64MultiArray()
    msg.data = np.asarray(values, dtype=float).tolist()
    return msg


def read_float_array(msg: Float64MultiArray, n: int, what: str = "command") -> np.ndarray:
    u = np.asarray(msg.data, dtype=float)
    if u.size != n:
        raise ValueError(f"{what} has {u.size} values, expected {n}")
    return u


def reference_point(t: float, names: Sequence[str], ref: np.ndarray) -> JointTrajectory:
    """The reference used at ``t`` as a one-point JointTrajectory: positions ``q_d``, velocities
    ``q̇_d``, accelerations ``q̈_d`` (rows 0..2 of ``ref``), stamped ``t``."""
    msg = JointTrajectory()
    msg.header.stamp = sec_to_stamp(t)
    msg.joint_names = list(names)
    pt = JointTrajectoryPoint()
    pt.positions = ref[0].tolist()
    if ref.shape[0] > 1:
        pt.velocities = ref[1].tolist()
    if ref.shape[0] > 2:
        pt.accelerations = ref[2].tolist()
    msg.points = [pt]
    return msg


def trajectory_arrays(msg: JointTrajectory, joints: Sequence[str], t_start: float):
    """A JointTrajectory → ``(times, positions, velocities | None, accelerations | None)`` for
    ``joints`` (mapped by name), with absolute times ``t_start + time_from_start``.

    Raises ``ValueError`` when a joint is missing or the points are malformed.
    """
    where = {n: i for i, n in enumerate(msg.joint_names)}
    missing = [j for j in joints if j not in where]
    if missing:
        raise ValueError(f"trajectory lacks joint(s) {missing} (has {list(msg.joint_names)})")
    if not msg.points:
        raise ValueError("trajectory has no points")
    idx = [where[j] for j in joints]
    n = len(msg.joint_names)
    times, P, V, A = [], [], [], []
    full = True
    for k, pt in enumerate(msg.points):
        if len(pt.positions) != n:
            raise ValueError(f"point {k} has {len(pt.positions)} positions for {n} joints")
        times.append(t_start + pt.time_from_start.sec + pt.time_from_start.nanosec * 1e-9)
        P.append(np.asarray(pt.positions)[idx])
        if len(pt.velocities) == n and len(pt.accelerations) == n:
            V.append(np.asarray(pt.velocities)[idx])
            A.append(np.asarray(pt.accelerations)[idx])
        else:
            full = False
    return (np.array(times), np.array(P), np.array(V) if full else None,
            np.array(A) if full else None)


# -- mobile robots --------------------------------------------------------------------------------
def stamp_pair(stamp) -> tuple[int, int]:
    """``(sec, nanosec)`` of a builtin_interfaces/Time or of such a pair (a raw state's stamp)."""
    return stamp if isinstance(stamp, tuple) else (stamp.sec, stamp.nanosec)


def stamp_msg(stamp):
    """A builtin_interfaces/Time of such a message (itself) or of a ``(sec, nanosec)`` pair."""
    if isinstance(stamp, tuple):
        from builtin_interfaces.msg import Time

        return Time(sec=stamp[0], nanosec=stamp[1])
    return stamp


def odometry_cdr(buf: bytes) -> tuple[tuple[int, int], tuple[float, ...], tuple[float, ...]]:
    """``((sec, nanosec), pose, twist)`` of the CDR bytes of a nav_msgs/Odometry (a raw
    subscription's message): ``pose = (x, y, z, qx, qy, qz, qw)``, ``twist = (vx, vy, vz, wx,
    wy, wz)``; covariances and frames skipped. Bytes that are not an Odometry raise
    :class:`StateError`; a big-endian message is read by rclpy."""
    if buf[:2] != CDR_LE:
        from nav_msgs.msg import Odometry

        m = _deserialize(buf, Odometry, "odometry")
        p, q = m.pose.pose.position, m.pose.pose.orientation
        lin, ang = m.twist.twist.linear, m.twist.twist.angular
        return ((m.header.stamp.sec, m.header.stamp.nanosec), (p.x, p.y, p.z, q.x, q.y, q.z, q.w),
                (lin.x, lin.y, lin.z, ang.x, ang.y, ang.z))
    try:
        stamp_ns, pose, twist = _odometry_cdr(buf)
    except (struct.error, IndexError) as exc:
        raise StateError(f"malformed odometry ({len(buf)} bytes of CDR): {exc}") from None
    return divmod(stamp_ns, 1_000_000_000), pose, twist


def odometry_state_cdr(buf: bytes, to_state) -> tuple[float, np.ndarray, tuple[int, int]]:
    """``(t [s], x, (sec, nanosec))`` of an Odometry's CDR bytes, ``x = to_state(position,
    quaternion, linear, angular)`` (a model's ``odometry_to_state``; its ValueError — a zero
    quaternion — is a :class:`StateError`)."""
    (sec, nsec), pose, tw = odometry_cdr(buf)
    try:
        x = to_state(pose[:3], pose[3:], tw[:3], tw[3:])
    except ValueError as exc:
        raise StateError(str(exc)) from None
    return sec + nsec * 1e-9, x, (sec, nsec)
