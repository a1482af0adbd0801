"""CDR encoders for the contract types without rclpy: the exact bytes ``rclpy`` serialization plus
:func:`fblin_ros.bag.cdr.exact_cdr` produce (little-endian, classic CDR), for synthetic bags
(:mod:`fblin_ros.bag.runbag`), tests and benchmarks. Times are [ns]."""
from __future__ import annotations

from fblin_ros.bag.cdr import HEADER, U32, f64_struct


class _Out:
    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        if pad:
            self.buf += bytes(pad)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += U32.pack(v)

    def string(self, s: str) -> None:
        b = s.encode("utf-8")
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"

    def strings(self, items) -> None:
        self.u32(len(items))
        for s in items:
            self.string(s)

    def f64s(self, values) -> None:
        n = len(values)
        self.u32(n)
        if n:
            self.align(8)
            self.buf += f64_struct(n).pack(*values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        self.buf += HEADER.pack(sec, nsec)
        self.string(frame_id)


def encode_joint_state(stamp_ns: int, names, position, velocity=(), effort=(),
                       frame_id: str = "") -> bytes:
    o = _Out()
    o.header(stamp_ns, frame_id)
    o.strings(names)
    o.f64s(position)
    o.f64s(velocity)
    o.f64s(effort)
    return bytes(o.buf)


def encode_float64_multi_array(values) -> bytes:
    o = _Out()
    o.u32(0)  # no layout dimensions
    o.u32(0)  # data_offset
    o.f64s(values)
    return bytes(o.buf)


def encode_joint_trajectory_point(stamp_ns: int, names, positions, velocities=(),
                                  accelerations=(), frame_id: str = "") -> bytes:
    o = _Out()
    o.header(stamp_ns, frame_id)
    o.strings(names)
    o.u32(1)
    o.f64s(positions)
    o.f64s(velocities)
    o.f64s(accelerations)
    o.f64s(())  # effort
    o.align(4)
    o.buf += HEADER.pack(0, 0)  # time_from_start
    return bytes(o.buf)


def encode_clock(t_ns: int) -> bytes:
    o = _Out()
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    o.buf += HEADER.pack(sec, nsec)
    return bytes(o.buf)


def encode_diagnostic_array(stamp_ns: int, statuses, frame_id: str = "") -> bytes:
    """``statuses``: ``(level, name, message, hardware_id, {key: value})`` tuples."""
    o = _Out()
    o.header(stamp_ns, frame_id)
    o.u32(len(statuses))
    for level, name, message, hw, values in statuses:
        o.buf.append(int(level))
        o.string(name)
        o.string(message)
        o.string(hw)
        o.u32(len(values))
        for k, v in values.items():
            o.string(k)
            o.string(v)
    return bytes(o.buf)


def encode_stamped_six(stamp_ns: int, values, frame_id: str = "") -> bytes:
    """A TwistStamped (linear, angular) or WrenchStamped (force, torque)."""
    o = _Out()
    o.header(stamp_ns, frame_id)
    o.align(8)
    o.buf += f64_struct(6).pack(*values)
    return bytes(o.buf)


def encode_float64_multi_array_labeled(label: str, values) -> bytes:
    """A Float64MultiArray with one labelled dimension (the model controller's telemetry)."""
    o = _Out()
    o.u32(1)
    o.string(label)
    o.u32(len(values))
    o.u32(len(values))
    o.u32(0)  # data_offset
    o.f64s(values)
    return bytes(o.buf)
