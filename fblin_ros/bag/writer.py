"""Write rosbag2-compatible bags: a run directory with ``metadata.yaml`` and one MCAP file.

Layout (what ``ros2 bag record -s mcap`` on Jazzy writes, docs/architecture.md "Bags")::

    bags/<run>/metadata.yaml      rosbag2_bagfile_information, version 9
    bags/<run>/<run>_0.mcap       profile "ros2", schemas "ros2msg", messages "cdr", zstd chunks

Each MCAP channel carries ``offered_qos_profiles`` (a YAML string) and ``topic_type_hash`` in its
metadata. ``rosbags`` matches a channel to the metadata.yaml topic by topic, type *and* parsed QoS,
and silently yields nothing for a mismatch, so both are produced from one list of profiles here.
metadata.yaml holds that list as a YAML sequence (version 9, as Jazzy and ``rosbags`` write it);
the channel holds the same list dumped as a string, exactly as rosbag2's MCAP plugin does.

Crash safety: metadata.yaml is written when the bag opens and rewritten (atomically) every time a
chunk is flushed, with the counts of the messages flushed so far; chunks are flushed when full and
at least every ``flush_period`` seconds. A recorder killed mid-run therefore leaves a bag whose
metadata matches its complete chunks, readable with :mod:`fblin_ros.bag.reader` up to the last one.

ROS-free: serialized CDR bytes come in (a ROS message object's from
:func:`fblin_ros.ros.bag_io.serialize`).
"""
from __future__ import annotations

import os
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from fblin_ros import __version__
from fblin_ros.bag import msgdefs

METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
PROFILE = "ros2"

# rmw's "infinite" duration (RMW_DURATION_INFINITE = INT64_MAX ns), as rosbag2 writes it.
INFINITE = {"sec": 9223372036, "nsec": 854775807}

_HISTORY = ("keep_last", "keep_all", "system_default", "unknown")
_RELIABILITY = ("reliable", "best_effort", "system_default", "best_available", "unknown")
_DURABILITY = ("volatile", "transient_local", "system_default", "best_available", "unknown")
_LIVELINESS = ("automatic", "manual_by_topic", "system_default", "best_available", "unknown")
_TOPIC = re.compile(r"^/?[A-Za-z_~{][A-Za-z0-9_/{}~]*$")


def qos_profile(*, history: str = "keep_last", depth: int = 10, reliability: str = "reliable",
                durability: str = "volatile", deadline: Mapping[str, int] = INFINITE,
                lifespan: Mapping[str, int] = INFINITE, liveliness: str = "automatic",
                liveliness_lease_duration: Mapping[str, int] = INFINITE,
                avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One offered QoS profile in rosbag2's version-9 form (policy names, ``{sec, nsec}``).

    The defaults are rclpy's default publisher (keep_last 10, reliable, volatile).
    """
    for name, value, allowed in (("history", history, _HISTORY),
                                 ("reliability", reliability, _RELIABILITY),
                                 ("durability", durability, _DURABILITY),
                                 ("liveliness", liveliness, _LIVELINESS)):
        if value not in allowed:
            raise ValueError(f"QoS {name} {value!r} is not one of {', '.join(allowed)}")
    if int(depth) < 0:
        raise ValueError(f"QoS depth must be >= 0, got {depth}")

    def dur(d: Mapping[str, int]) -> dict[str, int]:
        return {"sec": int(d["sec"]), "nsec": int(d["nsec"])}

    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dur(deadline),
        "lifespan": dur(lifespan),
        "liveliness": liveliness,
        "liveliness_lease_duration": dur(liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(avoid_ros_namespace_conventions),
    }


def dump_qos(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The channel-metadata string of a list of QoS profiles (block YAML, keys in rosbag2 order)."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False,
                          default_flow_style=False).strip()


def parse_qos(qos: str | Sequence[Mapping[str, Any]] | None) -> list[dict[str, Any]]:
    """Profiles from a YAML string, a list of dicts or ``None`` (rclpy's default publisher)."""
    if qos is None:
        return [qos_profile()]
    if isinstance(qos, str):
        if not qos.strip():
            return []
        try:
            loaded = yaml.safe_load(qos)
        except yaml.YAMLError as exc:
            raise ValueError(f"offered QoS is not valid YAML: {exc}") from None
        qos = loaded if isinstance(loaded, list) else [loaded]
    return [qos_profile(**dict(p)) for p in qos]


@dataclass
class _Topic:
    name: str
    msg_type: str
    channel_id: int
    qos: list[dict[str, Any]]
    qos_text: str
    type_hash: str
    count: int = 0
    flushed_count: int = 0


@dataclass
class _Span:
    """Message count and log-time span [ns]."""

    count: int = 0
    start: int = 0
    end: int = 0

    def add(self, t: int) -> None:
        if self.count == 0:
            self.start = self.end = t
        else:
            if t < self.start:
                self.start = t
            if t > self.end:
                self.end = t
        self.count += 1


class BagWriter:
    """A rosbag2 (Jazzy, MCAP) bag being written to ``run_dir``.

    Parameters
    ----------
    run_dir:
        Directory to create, e.g. ``bags/2026-12-13_12-00-00``. Its name names the MCAP file
        (``<name>_0.mcap``). An existing bag there is refused unless ``overwrite``.
    chunk_size:
        Uncompressed chunk size [bytes] at which a chunk is compressed and written.
    flush_period:
        A chunk holding messages is written at least this often [s] (bounds what a crash loses).
    compression:
        ``"zstd"`` (default), ``"lz4"`` or ``"none"``, per chunk.
    custom_data:
        Free-form string pairs stored in metadata.yaml's ``custom_data``.

    Use as a context manager, or call :meth:`close` (idempotent).
    """

    def __init__(self, run_dir: str | os.PathLike, *, chunk_size: int = 1 << 20,
                 flush_period: float = 1.0, compression: str = "zstd", overwrite: bool = False,
                 custom_data: Mapping[str, str] | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.chunk_size = int(chunk_size)
        self.flush_period = float(flush_period)
        self.compression = compression
        self.overwrite = overwrite
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._span = _Span()
        self._flushed = _Span()
        self._closed = False
        if self.chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0 bytes, got {self.chunk_size}")
        if not self.flush_period > 0:
            raise ValueError(f"flush_period must be > 0 s, got {self.flush_period}")
        kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                 "none": CompressionType.NONE}
        if self.compression not in kinds:
            raise ValueError(f"compression must be one of {', '.join(kinds)}, "
                             f"got {self.compression!r}")
        self.name = self.run_dir.name
        if not self.name:
            raise ValueError(f"bag directory {str(self.run_dir)!r} has no name")
        meta = self.run_dir / "metadata.yaml"
        if meta.exists() and not self.overwrite:
            raise FileExistsError(f"a bag already exists in {self.run_dir} (metadata.yaml); "
                                  "choose another directory or pass overwrite=True")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.mcap_name = f"{self.name}_0.mcap"
        self.path = self.run_dir / self.mcap_name
        self.metadata_path = meta
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=self.chunk_size,
                              compression=kinds[self.compression])
        self._writer.start(profile=PROFILE, library=f"fblin_ros {__version__} (python mcap)")
        self._stream.flush()
        self._by_channel: dict[int, _Topic] = {}
        self._last_flush = time.monotonic()
        self._write_metadata(final=False)

    # -- topics ---------------------------------------------------------------------------------
    def add_topic(self, name: str, msg_type: str,
                  qos_yaml: str | Sequence[Mapping[str, Any]] | None = None,
                  type_hash: str | None = None, definition: str | None = None) -> int:
        """Register a topic; returns its MCAP channel id (re-adding the same topic returns it).

        ``msg_type`` is ``pkg/msg/Type``; ``qos_yaml`` the publishers' offered QoS profiles (a
        YAML string or list of dicts; ``None`` = rclpy's default publisher); ``type_hash`` the
        ``RIHS01_…`` hash (looked up in the installed ``.json`` when ``None``); ``definition``
        the ``ros2msg`` schema text (the ``.msg`` with its dependencies appended) of a type not
        installed here — by default it is built from the installed ``.msg`` files.
        """
        self._check_open()
        if not isinstance(name, str) or not _TOPIC.match(name):
            raise ValueError(f"topic name {name!r} is not a valid ROS topic name")
        msg_type = msgdefs.normalize_type(msg_type)
        if name in self._topics:
            known = self._topics[name]
            if known.msg_type != msg_type:
                raise ValueError(f"topic {name} already recorded as {known.msg_type}, "
                                 f"not {msg_type}")
            return known.channel_id
        qos = parse_qos(qos_yaml)
        qos_text = dump_qos(qos)
        if type_hash is None:
            type_hash = msgdefs.type_hash(msg_type) if definition is None else ""
        schema_id = self._schemas.get(msg_type)
        if schema_id is None:
            text = msgdefs.full_definition(msg_type) if definition is None else definition
            schema_id = self._writer.register_schema(name=msg_type, encoding="ros2msg",
                                                     data=text.encode("utf-8"))
            self._schemas[msg_type] = schema_id
        channel_id = self._writer.register_channel(
            topic=name, message_encoding="cdr", schema_id=schema_id,
            metadata={"offered_qos_profiles": qos_text, "topic_type_hash": type_hash})
        topic = _Topic(name, msg_type, channel_id, qos, qos_text, type_hash)
        self._topics[name] = topic
        self._by_channel[channel_id] = topic
        self._write_metadata(final=False)
        return channel_id

    @property
    def topics(self) -> dict[str, str]:
        """Recorded topics: name -> ``pkg/msg/Type``."""
        return {t.name: t.msg_type for t in self._topics.values()}

    @property
    def counts(self) -> dict[str, int]:
        """Messages written so far per topic."""
        return {t.name: t.count for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return self._span.count

    # -- messages -------------------------------------------------------------------------------
    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None,
              sequence: int = 0) -> None:
        """Append one serialized (CDR) message; ``log_time_ns`` is the receive time [ns]."""
        try:
            info = self._topics[topic]
        except KeyError:
            self._check_open()
            raise KeyError(f"topic {topic!r} was not added to the bag (add_topic first)") from None
        if self._closed:
            self._check_open()
        t = int(log_time_ns)
        if t < 0:
            raise ValueError(f"log time must be >= 0 ns, got {t}")
        pt = t if publish_time_ns is None else int(publish_time_ns)
        self._writer.add_message(channel_id=info.channel_id, log_time=t, data=data,
                                 publish_time=pt, sequence=sequence)
        info.count += 1
        self._span.add(t)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_period:
            self.flush()

    def flush(self) -> None:
        """Write the open chunk (if it holds messages) and refresh metadata.yaml."""
        self._check_open()
        self._writer.flush()
        for t in self._topics.values():
            t.flushed_count = t.count
        self._flushed = _Span(self._span.count, self._span.start, self._span.end)
        self._last_flush = time.monotonic()
        self._write_metadata(final=False)

    def maybe_flush(self) -> bool:
        """Flush if ``flush_period`` has passed since the last flush (call from an idle timer)."""
        if self._closed or time.monotonic() - self._last_flush < self.flush_period:
            return False
        if self._span.count != self._flushed.count:
            self.flush()
        else:
            self._last_flush = time.monotonic()
        return True

    # -- closing --------------------------------------------------------------------------------
    def close(self) -> None:
        """Finish the MCAP file (summary, indexes) and write the final metadata.yaml."""
        if self._closed:
            return
        self._closed = True
        try:
            self._writer.add_metadata("rosbag2", {
                "serialized_metadata": yaml.safe_dump(self._metadata(final=True)[
                    "rosbag2_bagfile_information"], sort_keys=False),
            })
            self._writer.finish()
        finally:
            self._stream.flush()
            os.fsync(self._stream.fileno())
            self._stream.close()
            self._write_metadata(final=True)

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"bag {self.run_dir} is closed")

    # -- metadata.yaml ----------------------------------------------------------------------------
    def _metadata(self, final: bool) -> dict[str, Any]:
        span = self._span if final else self._flushed
        topics = [topic_entry(t.name, t.msg_type, t.qos, t.type_hash,
                              t.count if final else t.flushed_count)
                  for t in self._topics.values()]
        files = [FileEntry(self.mcap_name, span.start, span.end, span.count)]
        return bag_metadata(topics, files, self.custom_data)

    def _write_metadata(self, final: bool) -> None:
        write_metadata(self.metadata_path, self._metadata(final))


@dataclass(frozen=True)
class FileEntry:
    """One MCAP file of a bag for metadata.yaml: name, first and last log time [ns], count."""

    path: str
    start: int
    end: int
    message_count: int


def topic_entry(name: str, msg_type: str, qos: Sequence[Mapping[str, Any]], type_hash: str,
                count: int, serialization_format: str = "cdr") -> dict[str, Any]:
    """One ``topics_with_message_count`` entry of metadata.yaml (version 9)."""
    return {
        "topic_metadata": {
            "name": name,
            "type": msg_type,
            "serialization_format": serialization_format,
            "offered_qos_profiles": [dict(p) for p in qos],
            "type_description_hash": type_hash,
        },
        "message_count": int(count),
    }


def bag_metadata(topics: Sequence[Mapping[str, Any]], files: Sequence[FileEntry],
                 custom_data: Mapping[str, str] | None = None,
                 ros_distro: str = ROS_DISTRO) -> dict[str, Any]:
    """metadata.yaml of a bag (``rosbag2_bagfile_information``, version 9, storage mcap): the
    ``topics`` (:func:`topic_entry`) and the ``files`` in reading order. The bag starts at the
    earliest file start and lasts to the latest file end; a file without messages spans 0."""
    counted = [f for f in files if f.message_count]
    start = min((f.start for f in counted), default=0)
    end = max((f.end for f in counted), default=0)
    return {"rosbag2_bagfile_information": {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": list(topics),
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [{
            "path": f.path,
            "starting_time": {"nanoseconds_since_epoch": f.start if f.message_count else 0},
            "duration": {"nanoseconds": f.end - f.start if f.message_count else 0},
            "message_count": f.message_count,
        } for f in files],
        "custom_data": dict(custom_data) if custom_data else None,
        "ros_distro": ros_distro,
    }}


def write_metadata(path: str | os.PathLike, metadata: Mapping[str, Any]) -> None:
    """Write metadata.yaml atomically (a temporary file renamed over it)."""
    path = Path(path)
    text = yaml.safe_dump(dict(metadata), sort_keys=False, default_flow_style=False)
    tmp = path.with_name(".metadata.yaml.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
