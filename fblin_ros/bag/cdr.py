"""Fast decoders of the contract types' CDR bytes (classic CDR, little-endian), ROS-free.

Analysis reads millions of messages; these read only the numbers it needs straight from the bytes
a bag holds. :mod:`fblin_ros.bag.encoders` writes such bytes without rclpy; ROS message objects
to bytes and back (rclpy's typesupport, the exact wire framing) are in
:mod:`fblin_ros.ros.bag_io`.
"""
from __future__ import annotations

import struct

import numpy as np

U32 = struct.Struct("<I")  # CDR: little-endian uint32 (lengths, counts)


# -- fast decoders for the contract types ---------------------------------------------------------
# Analysis reads millions of messages; rclpy's deserialize_message builds a full Python object
# (~25 µs for a 7-joint JointState). These read only the numbers analysis needs straight from the
# little-endian CDR bytes (offsets are absolute; alignment is relative to byte 4, the CDR body).
_SEQ_F64: dict[int, struct.Struct] = {}
HEADER = struct.Struct("<iI")  # std_msgs/Header stamp: int32 sec, uint32 nanosec


def f64_struct(n: int) -> struct.Struct:
    """The cached ``struct`` of ``n`` little-endian float64."""
    s = _SEQ_F64.get(n)
    if s is None:
        s = _SEQ_F64[n] = struct.Struct(f"<{n}d")
    return s


def _a4(o: int) -> int:
    return o + (-(o - 4) & 3)


def _a8(o: int) -> int:
    return o + (-(o - 4) & 7)


def _skip_string(buf, o: int) -> int:
    o = _a4(o)
    return o + 4 + U32.unpack_from(buf, o)[0]


def _read_string(buf, o: int) -> tuple[str, int]:
    o = _a4(o)
    (n,) = U32.unpack_from(buf, o)
    return bytes(buf[o + 4:o + 3 + n]).decode("utf-8"), o + 4 + n


def _read_strings(buf, o: int) -> tuple[tuple[str, ...], int]:
    o = _a4(o)
    (n,) = U32.unpack_from(buf, o)
    o += 4
    out = []
    for _ in range(n):
        s, o = _read_string(buf, o)
        out.append(s)
    return tuple(out), o


def _read_f64s(buf, o: int) -> tuple[tuple[float, ...], int]:
    o = _a4(o)
    (n,) = U32.unpack_from(buf, o)
    o += 4
    if not n:
        return (), o
    o = _a8(o)
    return f64_struct(n).unpack_from(buf, o), o + 8 * n


def _header(buf) -> tuple[int, int]:
    """(stamp [ns], offset after frame_id) of a message that starts with std_msgs/Header."""
    sec, nsec = HEADER.unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec, _skip_string(buf, 12)


def joint_state(buf, names: bool = True):
    """``(stamp_ns, name, position, velocity, effort)`` of a sensor_msgs/JointState."""
    stamp, o = _header(buf)
    if names:
        name, o = _read_strings(buf, o)
    else:
        o = _a4(o)
        (n,) = U32.unpack_from(buf, o)
        o += 4
        for _ in range(n):
            o = _skip_string(buf, o)
        name = None
    pos, o = _read_f64s(buf, o)
    vel, o = _read_f64s(buf, o)
    eff, o = _read_f64s(buf, o)
    return stamp, name, pos, vel, eff


class JointStateDecoder:
    """:func:`joint_state` with a layout cache: a stream whose header frame, joint names and
    sequence lengths do not change (every telemetry stream) is decoded with one ``struct`` call
    per message, or a block of such messages at once with numpy (:meth:`decode_batch`)."""

    def __init__(self) -> None:
        self._key: bytes | None = None
        self._len = -1
        self._names: tuple[str, ...] = ()
        self._tail: struct.Struct | None = None
        self._counts = (0, 0, 0)
        self._count_at = (0, 0, 0)  # byte offsets of the three sequence lengths
        self._names_end = 0
        self._segments: list[tuple[int, int]] = []  # (byte offset, count) of each float64 run

    @property
    def counts(self) -> tuple[int, int, int]:
        """``(len(position), len(velocity), len(effort))`` of the cached layout."""
        return self._counts

    @property
    def layout(self) -> tuple | None:
        """The cached layout — ``(key, length, count_at, counts, position_at, velocity_at)``: the
        bytes from offset 12 (frame and names), the message's length, the byte offsets of the
        three sequence lengths and their values, where the positions and velocities start — or
        None (no message cached yet, or its bytes did not end with the effort)."""
        if self._len < 0:
            return None
        a, b, _ = self._counts
        pos = self._segments[0][0] if a else 0
        vel = self._segments[1 if a else 0][0] if b else 0
        return self._key, self._len, self._count_at, self._counts, pos, vel

    def decode_batch(self, bufs: list[bytes]):
        """``(stamps_ns (N,) int64, values (N, n_pos + n_vel + n_eff))`` — position, velocity,
        effort side by side — of messages that all have the cached layout (what ``self(buf)``
        would return for each, as arrays), or None when one of them does not (then decode them
        one by one). The cache is not changed."""
        n = self._len
        if n < 0 or not bufs or set(map(len, bufs)) != {n}:
            return None
        raw = np.frombuffer(b"".join(bufs), dtype=np.uint8).reshape(len(bufs), n)
        key = np.frombuffer(self._key, dtype=np.uint8)
        if not (raw[:, 12:self._names_end] == key).all():
            return None
        for at, count in zip(self._count_at, self._counts):
            if not (raw[:, at:at + 4] == np.frombuffer(U32.pack(count), np.uint8)).all():
                return None
        sec = raw[:, 4:8].copy().view("<i4")[:, 0].astype(np.int64)
        nsec = raw[:, 8:12].copy().view("<u4")[:, 0].astype(np.int64)
        cols = [raw[:, o:o + 8 * k].copy().view("<f8") for o, k in self._segments]
        values = np.hstack(cols) if cols else np.empty((len(bufs), 0))
        return sec * 1_000_000_000 + nsec, values

    def __call__(self, buf):
        """``(stamp_ns, name, position, velocity, effort)``."""
        if len(buf) == self._len and buf[12:self._names_end] == self._key:
            vals = self._tail.unpack_from(buf, self._names_end)
            a, b, c = self._counts
            # the lengths are in the bytes too: the same length and names with other sequence
            # lengths (velocities swapped for efforts) is another layout
            if (vals[0], vals[a + 1], vals[a + b + 2]) == self._counts:
                sec, nsec = HEADER.unpack_from(buf, 4)
                return (sec * 1_000_000_000 + nsec, self._names, vals[1:a + 1],
                        vals[a + 2:a + b + 2], vals[a + b + 3:a + b + c + 3])
        out = joint_state(buf)
        self._learn(buf)
        return out

    def _learn(self, buf) -> None:
        o = _skip_string(buf, 12)
        names, o = _read_strings(buf, o)
        start = o
        fmt, counts, segments, count_at = "<", [], [], []
        for _ in range(3):
            o4 = _a4(o)
            fmt += "x" * (o4 - o)
            (n,) = U32.unpack_from(buf, o4)
            count_at.append(o4)
            o = o4 + 4
            fmt += "I"
            if n:
                o8 = _a8(o)
                fmt += "x" * (o8 - o) + f"{n}d"
                segments.append((o8, n))
                o = o8 + 8 * n
            counts.append(n)
        if o != len(buf):
            self._len = -1  # trailing bytes: do not cache
            return
        self._segments = segments
        self._names = names
        self._names_end = start
        self._key = bytes(buf[12:start])
        self._tail = struct.Struct(fmt)
        self._counts = tuple(counts)
        self._count_at = tuple(count_at)
        self._len = len(buf)


def float64_multi_array(buf) -> tuple[float, ...]:
    """``data`` of a std_msgs/Float64MultiArray."""
    o = 4
    (n_dim,) = U32.unpack_from(buf, o)
    o += 4
    for _ in range(n_dim):  # MultiArrayDimension: string label, uint32 size, uint32 stride
        o = _a4(_skip_string(buf, o)) + 8
    o = _a4(o) + 4  # data_offset
    return _read_f64s(buf, o)[0]


def float64_multi_array_labeled(buf) -> tuple[str, tuple[float, ...]]:
    """``(label of the first dimension or '', data)`` of a std_msgs/Float64MultiArray."""
    o = 4
    (n_dim,) = U32.unpack_from(buf, o)
    o += 4
    label = ""
    for i in range(n_dim):
        if i == 0:
            label, o = _read_string(buf, o)
        else:
            o = _skip_string(buf, o)
        o = _a4(o) + 8
    o = _a4(o) + 4
    return label, _read_f64s(buf, o)[0]


def joint_trajectory_point(buf):
    """``(stamp_ns, joint_names, positions, velocities, accelerations)`` of the first point of a
    trajectory_msgs/JointTrajectory (the one-point reference telemetry)."""
    stamp, o = _header(buf)
    names, o = _read_strings(buf, o)
    o = _a4(o)
    (n_points,) = U32.unpack_from(buf, o)
    o += 4
    if not n_points:
        return stamp, names, (), (), ()
    pos, o = _read_f64s(buf, o)
    vel, o = _read_f64s(buf, o)
    acc, o = _read_f64s(buf, o)
    return stamp, names, pos, vel, acc


class TrajectoryPositionsDecoder:
    """``(stamp_ns, positions)`` of the first point of a trajectory_msgs/JointTrajectory (what
    :func:`joint_trajectory_point` returns, without the rest), with a layout cache: a stream whose
    header frame, joint names and number of positions do not change (the reference telemetry)
    is read with two ``struct`` calls per message."""

    def __init__(self) -> None:
        self._key: bytes | None = None  # bytes 12 .. the positions' count, inclusive
        self._end = 0
        self._offset = 0
        self._values = f64_struct(0)

    def __call__(self, buf) -> tuple[int, tuple[float, ...]]:
        if self._key is not None and buf[12:self._end] == self._key:
            sec, nsec = HEADER.unpack_from(buf, 4)
            return sec * 1_000_000_000 + nsec, self._values.unpack_from(buf, self._offset)
        stamp, _names, pos, _vel, _acc = joint_trajectory_point(buf)
        self._learn(buf, len(pos))
        return stamp, pos

    def _learn(self, buf, n: int) -> None:
        o = _skip_string(buf, 12)
        o = _a4(o)
        (n_names,) = U32.unpack_from(buf, o)
        o += 4
        for _ in range(n_names):
            o = _skip_string(buf, o)
        o = _a4(o) + 4  # the number of points
        if U32.unpack_from(buf, o - 4)[0]:
            o = _a4(o) + 4  # the number of positions
        self._end = o
        self._key = bytes(buf[12:o])
        self._offset = _a8(o) if n else 0
        self._values = f64_struct(n)


_POSE_TWIST = struct.Struct("<7d")
_SIX = struct.Struct("<6d")


def odometry(buf) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """``(stamp_ns, pose (x, y, z, qx, qy, qz, qw), twist (vx, vy, vz, wx, wy, wz))`` of a
    nav_msgs/Odometry (child_frame_id skipped; covariances ignored)."""
    stamp, o = _header(buf)
    o = _a8(_skip_string(buf, o))
    pose = _POSE_TWIST.unpack_from(buf, o)
    o += 56 + 36 * 8
    twist = _SIX.unpack_from(buf, o)
    return stamp, pose, twist


def twist(buf) -> tuple[float, ...]:
    """``(vx, vy, vz, wx, wy, wz)`` of a geometry_msgs/Twist."""
    return _SIX.unpack_from(buf, 4)


def stamped_six(buf) -> tuple[int, tuple[float, ...]]:
    """``(stamp_ns, 6 values)`` of a TwistStamped (linear, angular) or WrenchStamped (force,
    torque)."""
    stamp, o = _header(buf)
    return stamp, _SIX.unpack_from(buf, _a8(o))


def clock(buf) -> int:
    """rosgraph_msgs/Clock → time [ns]."""
    sec, nsec = HEADER.unpack_from(buf, 4)
    return sec * 1_000_000_000 + nsec


def diagnostic_array(buf):
    """``(stamp_ns, [(level, name, message, hardware_id, {key: value}), ...])``."""
    stamp, o = _header(buf)
    o = _a4(o)
    (n,) = U32.unpack_from(buf, o)
    o += 4
    out = []
    for _ in range(n):
        level = buf[o]
        name, o = _read_string(buf, o + 1)
        message, o = _read_string(buf, o)
        hw, o = _read_string(buf, o)
        o = _a4(o)
        (n_kv,) = U32.unpack_from(buf, o)
        o += 4
        values = {}
        for _ in range(n_kv):
            k, o = _read_string(buf, o)
            v, o = _read_string(buf, o)
            values[k] = v
        out.append((level, name, message, hw, values))
    return stamp, out
