"""CDR encoders for the contract types without rclpy: the exact bytes ``rclpy`` serialization plus
:func:`fblin_ros.ros.bag_io.exact_cdr` produce (little-endian, classic CDR), for synthetic bags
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


# -- templates: a message whose layout is fixed, refilled per message (the control loop) --------
class CdrTemplate:
    """The CDR bytes of one message type with a fixed layout — names, frame and sequence lengths
    set once — whose *slots* (a stamp, each float64 sequence's values) change per message:
    :meth:`fill` is one ``struct.pack`` per slot and one join, what a controller's command and
    telemetry cost on the wire instead of an rclpy message's conversion. Built by the
    ``*_template`` functions below; the bytes equal their ``encode_*`` twins' (tested against
    rclpy's serialization).
    """

    __slots__ = ("_pieces", "_structs", "size")

    def __init__(self, buf: bytes, slots: list[tuple[int, object]]) -> None:
        pieces, structs, at = [], [], 0
        for offset, st in slots:
            pieces.append(bytes(buf[at:offset]))
            structs.append(st)
            at = offset + st.size
        pieces.append(bytes(buf[at:]))
        self._pieces = tuple(pieces)
        self._structs = tuple(structs)
        #: the message's length [bytes]
        self.size = len(buf)

    def fill(self, *values) -> bytes:
        """The message with ``values[i]`` (a sequence) in slot ``i``."""
        p, s = self._pieces, self._structs
        out = [p[0]]
        for i, v in enumerate(values):
            out.append(s[i].pack(*v))
            out.append(p[i + 1])
        return b"".join(out)


class _Slots(_Out):
    """An :class:`_Out` that records where the changing fields go."""

    __slots__ = ("slots",)

    def __init__(self) -> None:
        super().__init__()
        self.slots: list[tuple[int, object]] = []

    def stamp_slot(self) -> None:
        self.align(4)
        self.slots.append((len(self.buf), HEADER))
        self.buf += HEADER.pack(0, 0)

    def f64_slot(self, n: int) -> None:
        self.u32(n)
        if n:
            self.align(8)
            st = f64_struct(n)
            self.slots.append((len(self.buf), st))
            self.buf += bytes(st.size)

    def fixed_f64_slot(self, n: int) -> None:
        """``n`` float64 of fixed-size fields (no length: Vector3s, a Twist)."""
        self.align(8)
        st = f64_struct(n)
        self.slots.append((len(self.buf), st))
        self.buf += bytes(st.size)

    def template(self) -> CdrTemplate:
        return CdrTemplate(bytes(self.buf), self.slots)


def joint_state_template(names, n_position: int, n_velocity: int, n_effort: int,
                         frame_id: str = "") -> CdrTemplate:
    """sensor_msgs/JointState; slots: stamp ``(sec, nanosec)``, position, velocity, effort (a
    sequence of length 0 has no slot)."""
    o = _Slots()
    o.stamp_slot()
    o.string(frame_id)
    o.strings(names)
    for n in (n_position, n_velocity, n_effort):
        o.f64_slot(n)
    return o.template()


def float64_multi_array_template(n: int) -> CdrTemplate:
    """std_msgs/Float64MultiArray without layout dimensions; one slot: ``data``."""
    o = _Slots()
    o.u32(0)
    o.u32(0)
    o.f64_slot(n)
    return o.template()


def joint_trajectory_point_template(names, n_positions: int, n_velocities: int,
                                    n_accelerations: int, frame_id: str = "") -> CdrTemplate:
    """trajectory_msgs/JointTrajectory of one point (no effort, ``time_from_start`` 0); slots:
    stamp, positions, velocities, accelerations."""
    o = _Slots()
    o.stamp_slot()
    o.string(frame_id)
    o.strings(names)
    o.u32(1)
    for n in (n_positions, n_velocities, n_accelerations):
        o.f64_slot(n)
    o.f64s(())  # effort
    o.align(4)
    o.buf += HEADER.pack(0, 0)  # time_from_start
    return o.template()


def time_reference_template(source: str, frame_id: str = "") -> CdrTemplate:
    """sensor_msgs/TimeReference; slots: header stamp, ``time_ref``."""
    o = _Slots()
    o.stamp_slot()
    o.string(frame_id)
    o.stamp_slot()
    o.string(source)
    return o.template()


def twist_template() -> CdrTemplate:
    """geometry_msgs/Twist; one slot: ``(linear.x, .y, .z, angular.x, .y, .z)``."""
    o = _Slots()
    o.fixed_f64_slot(6)
    return o.template()


def stamped_six_template(frame_id: str = "") -> CdrTemplate:
    """geometry_msgs/TwistStamped or WrenchStamped (the same layout); slots: stamp, ``(linear,
    angular)`` / ``(force, torque)``: :func:`encode_stamped_six`'s bytes."""
    o = _Slots()
    o.stamp_slot()
    o.string(frame_id)
    o.fixed_f64_slot(6)
    return o.template()
