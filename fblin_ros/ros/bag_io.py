"""ROS message objects in and out of bags: the part of bag I/O that needs a ROS install.

:mod:`fblin_ros.bag` is ROS-free: it writes CDR bytes, decodes a bag's messages from the bag's own
``ros2msg`` schema and reads the contract types' numbers straight from the bytes
(:mod:`fblin_ros.bag.cdr`). What needs the generated message classes and rclpy's typesupport is
here, and a caller that wants ROS message objects hands it to the bag code:

* :data:`ROS_TYPES` — the installed decoding path of :class:`fblin_ros.bag.BagReader`
  (``BagReader(path, installed=ROS_TYPES)``): ``deserialize_message`` into the installed class,
  exactly as a subscriber would;
* :func:`serialize` — a message object to the CDR bytes :meth:`fblin_ros.bag.BagWriter.write`
  takes.

Exact CDR framing: with rmw_fastrtps (Jazzy), ``serialize_message`` returns a buffer sized by the
*estimated* serialized size: a ``sensor_msgs/JointState`` with two joints comes back as 76 bytes
where the wire carries 68, the tail and the alignment padding holding stale memory. ``rosbags``
rejects such a message ("CDR message size mismatch": it allows at most 3 bytes of trailing
padding), and a bag whose bytes depend on heap contents is not reproducible. :func:`exact_cdr`
walks the serialized bytes with the message's field layout (classic CDR, XCDR1: each primitive
aligned to its size, at most 8, relative to the end of the 4-byte encapsulation header), zeroes
the padding and cuts the buffer at the true end — the bytes a raw DDS subscription receives for
the same message. :mod:`fblin_ros.bag.encoders` writes such bytes without rclpy.
"""
from __future__ import annotations

import importlib
import re
import struct
from functools import lru_cache
from typing import Any

from fblin_ros.bag.cdr import U32
from fblin_ros.bag.decode import InstalledTypes
from fblin_ros.bag.msgdefs import MessageDefinitionError, normalize_type


@lru_cache(maxsize=None)
def message_class(msg_type: str):
    """The generated Python class of ``msg_type`` (``pkg/msg/Type`` or ``pkg/Type``); raises
    :class:`~fblin_ros.bag.msgdefs.MessageDefinitionError` when it cannot be imported here."""
    package, _, name = normalize_type(msg_type).split("/")
    try:
        module = importlib.import_module(f"{package}.msg")
        return getattr(module, name)
    except (ImportError, AttributeError) as exc:
        raise MessageDefinitionError(
            f"cannot import the Python class of {msg_type} ({exc}); install or source the "
            f"package {package}") from None


@lru_cache(maxsize=None)
def installed_class(msg_type: str):
    """The generated Python class of ``msg_type``, or None when it (or rclpy's serialization,
    which the installed path needs) cannot be imported here."""
    try:
        import rclpy.serialization  # noqa: F401  (the installed path needs it)

        return message_class(msg_type)
    except (ImportError, MessageDefinitionError):
        return None


def deserialize(data: bytes, cls) -> Any:
    """The ``cls`` message object of the CDR bytes ``data`` (rclpy's typesupport)."""
    from rclpy.serialization import deserialize_message

    return deserialize_message(data, cls)


#: the installed decoding path of :class:`fblin_ros.bag.BagReader` on this ROS install
ROS_TYPES = InstalledTypes(message_class=installed_class, deserialize=deserialize)


# -- exact CDR framing of rclpy's serialize_message -------------------------------------------
_PRIMITIVE_SIZE = {
    "boolean": 1, "byte": 1, "octet": 1, "char": 1, "int8": 1, "uint8": 1,
    "int16": 2, "uint16": 2, "int32": 4, "uint32": 4, "float": 4,
    "int64": 8, "uint64": 8, "double": 8,
}
_SEQ = re.compile(r"^sequence<(.+?)(?:,\s*\d+)?>$")
_ARRAY = re.compile(r"^(.+)\[(\d+)\]$")


class CdrLayoutError(ValueError):
    """A field type this walker does not handle (``wstring``, ``long double``)."""


# A layout is a tuple of steps. Steps: ("p", size, count) primitive(s); ("s", count) strings;
# ("S", elem_layout_or_size) sequence; ("m", layout, count) nested message(s).
@lru_cache(maxsize=None)
def _layout(cls) -> tuple:
    steps = []
    for _name, ftype in cls.get_fields_and_field_types().items():
        steps.append(_step(ftype))
    return tuple(steps)


def _step(ftype: str) -> tuple:
    seq = _SEQ.match(ftype)
    if seq:
        return ("S", _step(seq.group(1)))
    arr = _ARRAY.match(ftype)
    count = 1
    if arr:
        ftype, count = arr.group(1), int(arr.group(2))
    if ftype in _PRIMITIVE_SIZE:
        return ("p", _PRIMITIVE_SIZE[ftype], count)
    if ftype == "string" or ftype.startswith("string<="):
        return ("s", count)
    if "/" in ftype:
        pkg, name = ftype.split("/")[0], ftype.split("/")[-1]
        return ("m", _layout(message_class(f"{pkg}/msg/{name}")), count)
    raise CdrLayoutError(f"CDR field type {ftype!r} is not supported")


def _walk(buf: bytearray, pos: int, layout: tuple) -> int:
    """Offset (relative to the CDR body) after ``layout``; zeroes alignment padding."""
    for step in layout:
        pos = _walk_step(buf, pos, step)
    return pos


def _align(buf: bytearray, pos: int, size: int) -> int:
    rem = pos % size
    if rem:
        new = pos + size - rem
        buf[4 + pos:4 + new] = bytes(new - pos)
        return new
    return pos


def _walk_step(buf: bytearray, pos: int, step: tuple) -> int:
    kind = step[0]
    if kind == "p":
        size, count = step[1], step[2]
        return _align(buf, pos, size) + size * count
    if kind == "s":
        for _ in range(step[1]):
            pos = _align(buf, pos, 4)
            (n,) = U32.unpack_from(buf, 4 + pos)
            pos += 4 + n
        return pos
    if kind == "S":
        pos = _align(buf, pos, 4)
        (n,) = U32.unpack_from(buf, 4 + pos)
        pos += 4
        elem = step[1]
        if elem[0] == "p" and elem[2] == 1:
            return (_align(buf, pos, elem[1]) if n else pos) + elem[1] * n
        for _ in range(n):
            pos = _walk_step(buf, pos, elem)
        return pos
    # nested message(s)
    for _ in range(step[2]):
        pos = _walk(buf, pos, step[1])
    return pos


def exact_cdr(data: bytes, cls) -> bytes:
    """``data`` (CDR of a ``cls`` message) cut to its true length, padding zeroed.

    Raises :class:`CdrLayoutError` for a field type the walker does not handle and ``ValueError``
    when ``data`` is shorter than its own layout says (not a ``cls`` message).
    """
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise ValueError("not a classic-CDR buffer (encapsulation header must be 00 00 or 00 01)")
    if data[1] != 1:
        raise CdrLayoutError("big-endian CDR is not supported")
    buf = bytearray(data)
    try:
        end = _walk(buf, 0, _layout(cls))
    except struct.error:
        raise ValueError(f"buffer too short for a {cls.__name__} message") from None
    if 4 + end > len(buf):
        raise ValueError(f"buffer too short for a {cls.__name__} message")
    buf[2:4] = b"\x00\x00"
    return bytes(buf[:4 + end])


def serialize(msg) -> bytes:
    """The CDR bytes of a ROS message object, exactly as they travel on the wire."""
    from rclpy.serialization import serialize_message

    return exact_cdr(serialize_message(msg), type(msg))
