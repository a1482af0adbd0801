"""ROS 2 message definitions for MCAP schemas, found on disk the way rosbag2 finds them.

rosbag2 stores, as each channel's schema, the ``.msg`` text of the topic type followed by the text
of every type it depends on, recursively: for each dependency one line of 80 ``=``, one line
``MSG: pkg/Type`` and the dependency's text (``docs/message_definition_encoding.md`` of rosbag2,
encoding ``ros2msg``). Readers without the message packages (Foxglove, ``rosbags``) decode from
that text alone, so it must be complete.

The ``.msg`` files live in ``<prefix>/share/<pkg>/msg/<Type>.msg``. ``<prefix>`` comes from
``AMENT_PREFIX_PATH`` (a sourced ROS install), else from the Python prefix (the venv that holds the
ROS wheels), else from the location of the ``<pkg>`` Python package. No rclpy import here.
"""
from __future__ import annotations

import importlib.util
import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

DELIMITER = "=" * 80

PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
    "uint32", "int64", "uint64", "string", "wstring",
})

# First token of a non-comment line: the field type, possibly with an array suffix ("pkg/T[] x",
# "float64[3] x", "int32[<=5] x"). Bounded strings ("string<=10 x") and constants keep their
# base type.
_FIELD_TYPE = re.compile(r"(?:^|\n)[ \t]*([A-Za-z0-9_/]+)(?:\[[^\]]*\])?(?:<=\d+)?[ \t]+")
_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")


class MessageDefinitionError(LookupError):
    """A message type name is malformed or its ``.msg`` file cannot be found."""


def normalize_type(msg_type: str) -> str:
    """``pkg/msg/Type`` for ``pkg/msg/Type`` or ``pkg/Type``; raise for anything else.

    >>> normalize_type("sensor_msgs/JointState")
    'sensor_msgs/msg/JointState'
    """
    parts = msg_type.strip().split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or parts[1] != "msg" or not all(_NAME.match(p) for p in parts):
        raise MessageDefinitionError(
            f"message type {msg_type!r} is not of the form 'pkg/msg/Type' (or 'pkg/Type'), "
            "e.g. 'sensor_msgs/msg/JointState'")
    return "/".join(parts)


def canonical_type(msg_type: str) -> str:
    """``pkg/msg/Type`` for a well-formed type name (``pkg/Type`` too), else the name unchanged
    (a bag may spell a type any way; comparisons use this form)."""
    try:
        return normalize_type(msg_type)
    except MessageDefinitionError:
        return msg_type


def _candidate_prefixes(package: str) -> list[Path]:
    prefixes: list[Path] = []
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if entry:
            prefixes.append(Path(entry))
    prefixes.append(Path(sys.prefix))
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<package>/__init__.py
        origin = Path(spec.origin).resolve()
        if len(origin.parents) > 4:
            prefixes.append(origin.parents[4])
    return prefixes


@lru_cache(maxsize=None)
def msg_path(msg_type: str) -> Path:
    """The ``.msg`` file of ``msg_type`` (``pkg/msg/Type``)."""
    package, _, name = normalize_type(msg_type).split("/")
    tried = []
    for prefix in _candidate_prefixes(package):
        path = prefix / "share" / package / "msg" / f"{name}.msg"
        if path.is_file():
            return path
        tried.append(str(path))
    raise MessageDefinitionError(
        f"no .msg file for {msg_type}; looked at {', '.join(dict.fromkeys(tried))}. Install the "
        f"package that defines it or source its workspace (AMENT_PREFIX_PATH)")


@lru_cache(maxsize=None)
def msg_text(msg_type: str) -> str:
    """The text of the ``.msg`` file of ``msg_type``, exactly as on disk."""
    return msg_path(msg_type).read_text(encoding="utf-8")


def dependencies(text: str, package: str) -> list[str]:
    """Sorted non-primitive field types of a ``.msg`` text, as ``pkg/Type``.

    A type without a package (``Point`` inside geometry_msgs) belongs to ``package``, as in
    rosidl. ``Header`` alone means ``std_msgs/Header`` (a ROS 1 leftover that rosidl accepts).
    """
    found: set[str] = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        if "/" not in field_type:
            field_type = "std_msgs/Header" if field_type == "Header" else f"{package}/{field_type}"
        elif field_type.count("/") == 2:
            pkg, _, name = field_type.split("/")
            field_type = f"{pkg}/{name}"
        found.add(field_type)
    return sorted(found)


@lru_cache(maxsize=None)
def full_definition(msg_type: str) -> str:
    """The ``ros2msg`` schema text of ``msg_type``: its ``.msg`` plus all dependencies.

    Depth first, each dependency once, dependencies of one type in sorted order — the order
    rosbag2's ``LocalMessageDefinitionSource`` produces, so our schemas equal a Jazzy recording's.
    """
    root = normalize_type(msg_type)
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f"message definition of {root} nests too deeply (cycle?)")
        package = normalize_type(type_name).split("/")[0]
        text = msg_text(normalize_type(type_name))
        out = text
        for dep in dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                out += f"\n{DELIMITER}\nMSG: {dep}\n" + append(dep, depth - 1)
        return out

    return append(root, 50)


@lru_cache(maxsize=None)
def type_hash(msg_type: str) -> str:
    """The ``RIHS01_…`` type description hash of ``msg_type`` ('' when not installed).

    rosidl writes it to ``share/<pkg>/msg/<Type>.json`` next to the ``.msg``; it is what Jazzy
    puts in ``type_description_hash`` (metadata.yaml) and ``topic_type_hash`` (MCAP channel).
    """
    root = normalize_type(msg_type)
    try:
        path = msg_path(root).with_suffix(".json")
        data = json.loads(path.read_text(encoding="utf-8"))
    except (MessageDefinitionError, OSError, ValueError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == root:
            return str(entry.get("hash_string", ""))
    return ""


def type_name_of(msg) -> str:
    """``pkg/msg/Type`` of a generated ROS message object or class."""
    cls = msg if isinstance(msg, type) else type(msg)
    package = cls.__module__.split(".")[0]
    return f"{package}/msg/{cls.__name__}"
