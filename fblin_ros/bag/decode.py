"""CDR → message objects, from the installed Python class or from the bag's own schema.

Two paths, chosen per topic:

* **installed** — the caller hands over the ROS install's types (:class:`InstalledTypes`:
  :data:`fblin_ros.ros.bag_io.ROS_TYPES`), the generated Python class of the type is importable
  (the package is installed or sourced) and, when the bag records a type hash, its installed hash
  is the same: rclpy's ``deserialize_message`` gives the ROS message object, exactly as a
  subscriber would.
* **schema** — otherwise (no ROS types handed over, a package not installed here, or a type whose
  definition changed since the recording): the ``ros2msg`` schema the MCAP channel carries (the
  type's ``.msg`` text with every dependency appended) is parsed by mcap-ros2-support's decoder
  (``mcap_ros2``), which returns plain objects with the same field names (numeric arrays as lists,
  ``uint8[]`` as bytes).

A schema that is missing or does not parse is a :class:`~fblin_ros.bag.records.BagError` naming
the topic, never an empty read. ROS-free: what needs rclpy comes in as an
:class:`InstalledTypes`.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

from fblin_ros.bag import msgdefs
from fblin_ros.bag.records import BagError

INSTALLED, SCHEMA = "installed", "schema"  # the two decoding paths
# what a caller may ask for: auto = installed when possible; installed = the ROS message objects
# a node's callback takes (an error for a type not installed); schema = always the bag's
DECODERS = ("auto", INSTALLED, SCHEMA)


@dataclass(frozen=True)
class Schema:
    """A channel's schema record: ``name`` (``pkg/msg/Type`` or ``pkg/Type``), ``encoding``
    (``ros2msg``, ``ros2idl``, …, or '' when the channel has none) and the definition ``data``."""

    name: str
    encoding: str
    data: bytes


@dataclass(frozen=True)
class InstalledTypes:
    """The message types of a ROS install, as the installed path needs them:
    ``message_class(msg_type)`` → the generated class, or None when it cannot be imported here;
    ``deserialize(data, cls)`` → the ``cls`` object of the CDR bytes (rclpy's typesupport).
    :data:`fblin_ros.ros.bag_io.ROS_TYPES` is the one of this machine."""

    message_class: Callable[[str], Any]
    deserialize: Callable[[bytes, Any], Any]


@lru_cache(maxsize=None)
def _schema_decoder(name: str, encoding: str, data: bytes) -> Callable[[bytes], Any]:
    from mcap.records import Schema as McapSchema
    from mcap_ros2.decoder import DecoderFactory

    decoder = DecoderFactory().decoder_for("cdr", McapSchema(id=1, name=name, encoding=encoding,
                                                             data=data))
    if decoder is None:
        raise ValueError(f"no decoder for schema encoding {encoding!r}")
    return decoder


def schema_decoder(topic: str, msg_type: str, schema: Schema | None) -> Callable[[bytes], Any]:
    """The decoder built from ``schema`` alone; raises :class:`BagError` naming ``topic`` when
    the schema is missing, in an encoding other than ``ros2msg``, or does not parse."""
    if schema is None or not schema.data.strip():
        raise BagError(f"topic {topic}: type {msg_type} is not installed here and the bag "
                       "carries no schema for it; install or source the package that defines it")
    if schema.encoding != "ros2msg":
        raise BagError(f"topic {topic}: type {msg_type} is not installed here and its schema "
                       f"is in {schema.encoding or 'no'} encoding (only ros2msg schemas are "
                       "decoded without the package); install or source the package")
    try:
        return _schema_decoder(schema.name, schema.encoding, schema.data)
    except Exception as exc:  # mcap_ros2 raises its own parser errors
        raise BagError(f"topic {topic}: the bag's schema of {msg_type} does not parse "
                       f"({type(exc).__name__}: {exc})") from None


@dataclass(frozen=True)
class TopicDecoder:
    """How one topic is decoded: ``path`` (:data:`INSTALLED` or :data:`SCHEMA`), ``reason`` (why
    the schema path, '' for installed) and ``decode(data) -> message``."""

    topic: str
    msg_type: str
    path: str
    reason: str
    decode: Callable[[bytes], Any]


def _installed(topic: str, msg_type: str, cls, deserialize: Callable[[bytes, Any], Any]
               ) -> TopicDecoder:
    return TopicDecoder(topic, msg_type, INSTALLED, "", lambda data: deserialize(data, cls))


def topic_decoder(topic: str, msg_type: str, schema: Schema | None, type_hash: str = "",
                  prefer: str = "auto", installed: InstalledTypes | None = None) -> TopicDecoder:
    """The decoder of one topic (``prefer``: ``auto`` = the class of ``installed`` when it has one
    of the recorded type hash, else the schema; ``installed`` = the class of ``installed``
    whatever the hash, a :class:`BagError` when there is none; ``schema`` = always the bag's
    schema). ``installed`` None (no ROS install handed over) leaves only the schema."""
    if prefer not in DECODERS:
        raise ValueError(f"decoder must be one of {', '.join(DECODERS)}, got {prefer!r}")
    cls = None if installed is None else installed.message_class(msg_type)
    if prefer == INSTALLED:
        if installed is None:
            raise BagError(f"topic {topic}: ROS message objects of {msg_type} need the ROS "
                           "install's types: BagReader(path, installed=fblin_ros.ros.bag_io."
                           "ROS_TYPES)")
        if cls is None:
            raise BagError(f"topic {topic}: no installed Python class of {msg_type} (needed to "
                           "hand its messages to a node); install or source the package")
        return _installed(topic, msg_type, cls, installed.deserialize)
    reason = "asked for"
    if prefer == "auto":
        if installed is None:
            reason = "no ROS install handed over"
        elif cls is None:
            reason = "type not installed"
        else:
            installed_hash = msgdefs.type_hash(msgdefs.normalize_type(msg_type))
            if type_hash and installed_hash and type_hash != installed_hash:
                reason = (f"the installed {msg_type} has another type hash "
                          f"({installed_hash[:18]}…) than the recorded one ({type_hash[:18]}…)")
            else:
                return _installed(topic, msg_type, cls, installed.deserialize)
    return TopicDecoder(topic, msg_type, SCHEMA, reason, schema_decoder(topic, msg_type, schema))
