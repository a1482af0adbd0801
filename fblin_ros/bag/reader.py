"""Stream messages out of a rosbag2 MCAP bag (a run directory or a bare ``.mcap``).

Reading is sequential, one chunk in memory at a time, so a bag larger than memory works and a file
cut off mid-write (a recorder killed with SIGKILL) is read up to its last complete chunk:
:attr:`BagReader.report` then says where the file ended and how many messages were readable,
instead of raising.

The records are walked by :func:`fblin_ros.bag.records.iter_records` (a few ``struct`` calls per
message) rather than by ``mcap``'s readers, for speed: on a 100 k-message bag of this package
(mcap 1.6, zstd chunks, three runs) :meth:`BagReader.messages` ran 4–7× and
:meth:`BagReader.iter_raw` 10–19× as fast as ``make_reader(f).iter_messages()``, 2–3× and 4–6×
as fast as ``StreamReader``. Truncation is not the reason: on a file cut anywhere, mcap 1.6's
``StreamReader`` yields the same complete messages, then raises (``EndOfFile`` or
``struct.error``), whether or not its chunks carry CRCs.

Messages come in file order, which for a recorder (ours or rosbag2's) is receive order; a split
bag's files are read one after the other. :meth:`BagReader.messages` yields :class:`BagMessage`
objects (optionally decoded); :meth:`BagReader.iter_raw` is the fast path for whole-bag passes
(``(topic, log_time, data)`` tuples, payloads copied only for the topics asked for), and
:meth:`BagReader.scan` the fastest: only the messages of the topics asked for, and the receive
times of every topic handed over a chunk at a time.

Decoding CDR to Python message objects uses ``rclpy.serialization.deserialize_message`` with the
generated message class: it is the same typesupport that put the bytes on the wire, so every
installed type round-trips exactly, and it adds no dependency beyond the ROS wheels the package
already uses (``mcap-ros2-support`` would parse the schema text in pure Python, ~10× slower, and is
not installed). Without rclpy, :meth:`BagReader.messages` still yields the raw CDR bytes.
"""
from __future__ import annotations

import os
import struct
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError

from fblin_ros.bag import msgdefs
from fblin_ros.bag.records import CHANNEL, SCHEMA, BagError, iter_records


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic: ``name``, ``type`` (``pkg/msg/Type``), message ``count``.

    ``count`` comes from metadata.yaml (or the MCAP summary); ``None`` when neither exists.
    """

    name: str
    type: str
    count: int | None = None
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list, compare=False)
    type_hash: str = ""


@dataclass(frozen=True)
class BagMessage:
    """One message: ``topic``, ``type``, ``log_time`` [ns] (receive), ``publish_time`` [ns], CDR
    ``data``; ``msg`` is the decoded object when the reader decodes."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes
    msg: Any = None

    @property
    def t(self) -> float:
        """Receive time [s]."""
        return self.log_time * 1e-9


@dataclass
class ReadReport:
    """What a pass over the file found.

    ``complete`` is True when the MCAP footer was reached. Otherwise ``error`` says what stopped
    the read and ``offset`` the byte at which the last complete record ended. ``first_time`` /
    ``last_time`` [ns]: log times of the first and last message read (:meth:`BagReader.scan`:
    the earliest and the latest).
    """

    path: Path
    file_size: int
    messages: int = 0
    per_topic: dict[str, int] = field(default_factory=dict)
    complete: bool = False
    error: str | None = None
    offset: int = 0
    first_time: int | None = None
    last_time: int | None = None

    def summary(self) -> str:
        state = "complete" if self.complete else (
            f"TRUNCATED: readable up to byte {self.offset} of {self.file_size} ({self.error})")
        return f"{self.path.name}: {self.messages} messages, {state}"


def _find_mcap(path: Path) -> tuple[list[Path], dict | None]:
    """(mcap files in order, parsed metadata.yaml or None) for a bag directory or a bare file.

    A split bag (rosbag2's ``max_bag_size``/``max_bag_duration``) lists several files in
    ``relative_file_paths``; they are read one after the other.
    """
    if path.is_dir():
        meta_path = path / "metadata.yaml"
        meta = None
        if meta_path.is_file():
            try:
                meta = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
            except (yaml.YAMLError, KeyError, TypeError) as exc:
                raise BagError(f"{meta_path}: not rosbag2 metadata ({exc})") from None
            if meta.get("storage_identifier") != "mcap":
                raise BagError(f"{path}: storage {meta.get('storage_identifier')!r} is not "
                               "supported (only mcap)")
            files = [path / Path(f).name for f in meta.get("relative_file_paths", [])]
            missing = [f.name for f in files if not f.exists()]
            if missing and len(missing) == len(files):
                files = []
            elif missing:
                raise BagError(f"{path}: metadata.yaml lists files that are not there: {missing}")
            if files:
                return files, meta
        found = sorted(path.glob("*.mcap"))
        if not found:
            raise BagError(f"{path}: no .mcap file in this directory")
        return found, meta
    if path.is_file():
        return [path], None
    raise FileNotFoundError(f"no bag at {path}")


def _decode_qos(value: Any) -> list[dict[str, Any]]:
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value) if value.strip() else []
        except yaml.YAMLError:
            return []
    return list(value) if isinstance(value, list) else []


class BagReader:
    """A bag opened for streaming. ``BagReader(path)`` with a run directory or an ``.mcap``.

    :attr:`topics` lists what metadata.yaml (or, for a bare file, the MCAP summary) declares; for
    a bare file cut off before its summary, topics appear as channels are met while streaming.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.mcap_paths, self._meta = _find_mcap(self.path)
        self.mcap_path = self.mcap_paths[0]
        self.file_size = sum(p.stat().st_size for p in self.mcap_paths)
        for p in self.mcap_paths:
            with open(p, "rb") as fh:
                magic = fh.read(8)
            if magic != b"\x89MCAP0\r\n":
                raise BagError(f"{p}: not an MCAP file")
        self.topics: dict[str, TopicInfo] = {}
        if self._meta is not None:
            for entry in self._meta.get("topics_with_message_count", []) or []:
                tm = entry["topic_metadata"]
                self.topics[tm["name"]] = TopicInfo(
                    tm["name"], tm["type"], int(entry.get("message_count", 0)),
                    _decode_qos(tm.get("offered_qos_profiles", [])),
                    tm.get("type_description_hash", ""))
        else:
            self.topics = self._summary_topics()
        self.report: ReadReport | None = None
        self._classes: dict[str, Any] = {}

    @property
    def metadata(self) -> dict | None:
        """metadata.yaml's ``rosbag2_bagfile_information`` (None for a bare file)."""
        return self._meta

    @property
    def message_count(self) -> int | None:
        if self._meta is not None:
            return int(self._meta.get("message_count", 0))
        counts = [t.count for t in self.topics.values()]
        return None if any(c is None for c in counts) else sum(counts)

    def _summary_topics(self) -> dict[str, TopicInfo]:
        """Topics from the MCAP summary of a bare file ({} when it has none)."""
        from mcap.reader import SeekingReader

        try:
            with open(self.mcap_path, "rb") as fh:
                summary = SeekingReader(fh).get_summary()
        except (McapError, struct.error, ValueError, OSError, EOFError):
            return {}
        if summary is None:
            return {}
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        out = {}
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            out[ch.topic] = TopicInfo(
                ch.topic, schema.name if schema else "", int(counts.get(cid, 0)),
                _decode_qos(ch.metadata.get("offered_qos_profiles", "")),
                ch.metadata.get("topic_type_hash", ""))
        return out

    def missing(self, required: Collection[str]) -> list[str]:
        """The topics of ``required`` the bag does not declare."""
        return [t for t in required if t not in self.topics]

    def message_class(self, msg_type: str):
        cls = self._classes.get(msg_type)
        if cls is None:
            cls = self._classes[msg_type] = msgdefs.message_class(msg_type)
        return cls

    def messages(self, topics: Collection[str] | None = None, *, decode: bool = True,
                 start_ns: int | None = None, stop_ns: int | None = None
                 ) -> Iterator[BagMessage]:
        """Yield the messages of ``topics`` (all when None) with ``start_ns <= log_time < stop_ns``.

        With ``decode`` each :class:`BagMessage` carries ``msg``, the deserialized Python object.
        A truncated or corrupt file ends the iteration at the last complete chunk; the outcome is
        in :attr:`report` once the iterator is exhausted (or closed).
        """
        wanted = None if topics is None else set(topics)
        deserialize = None
        if decode:
            from rclpy.serialization import deserialize_message as deserialize
        report = ReadReport(self.mcap_path, self.file_size)
        self.report = report
        lo = -1 if start_ns is None else start_ns
        hi = 1 << 64 if stop_ns is None else stop_ns
        per_topic = report.per_topic
        for file_report in self._files(report):
            keep: set[int] = set()
            channels: dict[int, tuple[str, str]] = {}  # channel ids are per file
            on_record = self._channel_tracker(channels, keep, wanted)
            for cid, t, pt, data in iter_records(file_report.path, file_report, on_record, keep):
                if cid not in keep or t < lo or t >= hi:
                    continue
                topic, msg_type = channels[cid]
                msg = deserialize(data, self.message_class(msg_type)) if deserialize else None
                report.messages += 1
                per_topic[topic] = per_topic.get(topic, 0) + 1
                if report.first_time is None:
                    report.first_time = t
                report.last_time = t
                yield BagMessage(topic, msg_type, t, pt, data, msg)

    def iter_raw(self, data_topics: Collection[str] | None = None
                 ) -> Iterator[tuple[str, int, bytes | None]]:
        """``(topic, log_time, data)`` of every CDR message, the fast path for whole-bag passes.

        ``data`` is the CDR bytes for topics in ``data_topics`` (all when None), else None — a
        pass that only needs the timing of a topic skips copying its payloads.
        """
        report = ReadReport(self.mcap_path, self.file_size)
        self.report = report
        wanted = None if data_topics is None else set(data_topics)
        count = 0
        last = None
        for file_report in self._files(report):
            keep: set[int] = set()
            with_data: set[int] = set()
            channels: dict[int, tuple[str, str]] = {}  # channel ids are per file
            track = self._channel_tracker(channels, keep, None)

            def on_record(kind, rec, track=track, keep=keep, with_data=with_data):
                track(kind, rec)
                if kind == CHANNEL and rec[0] in keep and (wanted is None or rec[2] in wanted):
                    with_data.add(rec[0])

            topic_of: dict[int, str] = {}
            for cid, t, _pt, data in iter_records(file_report.path, file_report, on_record,
                                                  with_data):
                topic = topic_of.get(cid)
                if topic is None:
                    if cid not in keep:
                        continue
                    topic = topic_of[cid] = channels[cid][0]
                count += 1
                if count == 1:
                    report.first_time = t
                last = t
                yield topic, t, data
            report.messages = count
        report.last_time = last

    def scan(self, data_topics: Collection[str], on_times: Callable[[str, list[int]], None]
             ) -> Iterator[tuple[str, int, int, bytes]]:
        """``(topic, log_time, publish_time, data)`` of the messages of ``data_topics`` only, in
        file order; the log times [ns] of every message, of every topic, go to
        ``on_times(topic, times)`` once per chunk (``times`` in file order, a list reused
        afterwards: copy it to keep it).

        The fastest whole-bag pass: a topic whose timing is all that is needed is never handled
        message by message. A topic taken out of ``data_topics`` (a set) while scanning is not
        yielded any more from the next chunk on. :attr:`report` counts every message
        (``per_topic`` too).
        """
        report = ReadReport(self.mcap_path, self.file_size)
        self.report = report
        wanted = data_topics
        per_topic = report.per_topic
        for file_report in self._files(report):
            keep: set[int] = set()
            channels: dict[int, tuple[str, str]] = {}  # channel ids are per file
            track = self._channel_tracker(channels, keep, None)
            times: dict[int, list[int]] = {}  # channel id → log times of the current chunk
            appenders: dict[int, Callable[[int], None]] = {}
            with_data: dict[int, str] = {}  # channel id → topic, for the topics of data_topics

            def on_record(kind, rec, track=track, keep=keep, times=times,
                          appenders=appenders, with_data=with_data):
                track(kind, rec)
                if kind == CHANNEL and rec[0] in keep and rec[0] not in times:
                    times[rec[0]] = []
                    appenders[rec[0]] = times[rec[0]].append
                    if rec[2] in wanted:
                        with_data[rec[0]] = rec[2]

            def hand_over(times=times, channels=channels, with_data=with_data):
                for cid in [c for c, topic in with_data.items() if topic not in wanted]:
                    del with_data[cid]  # taken out of data_topics by the caller
                for cid, block in times.items():
                    if block:
                        topic = channels[cid][0]
                        report.messages += len(block)
                        per_topic[topic] = per_topic.get(topic, 0) + len(block)
                        lo, hi = min(block), max(block)
                        if report.first_time is None or lo < report.first_time:
                            report.first_time = lo
                        if report.last_time is None or hi > report.last_time:
                            report.last_time = hi
                        on_times(topic, block)
                        block.clear()

            yield from iter_records(file_report.path, file_report, on_record, with_data,
                                    appenders, hand_over)
            hand_over()

    def _files(self, report: ReadReport) -> Iterator[ReadReport]:
        """One ReadReport per file, merged into ``report`` as each file is finished: the bag is
        complete when every file was read to its footer; the first file that was not names the
        error and the offset (counted over the files before it)."""
        done = 0
        all_complete = True
        for path in self.mcap_paths:
            file_report = ReadReport(path, path.stat().st_size)
            yield file_report
            if not file_report.complete:
                all_complete = False
                if report.error is None:
                    report.path = path
                    report.error = file_report.error
                    report.offset = done + file_report.offset
            done += file_report.file_size
        if report.error is None:
            report.offset = done
        report.complete = all_complete

    def _channel_tracker(self, channels: dict, keep: set, wanted: set | None):
        schemas: dict[int, str] = {}

        def on_record(kind: int, rec: tuple) -> None:
            if kind == SCHEMA:
                schemas[rec[0]] = rec[1]
                return
            cid, schema_id, topic, encoding, meta = rec
            msg_type = schemas.get(schema_id, "")
            channels[cid] = (topic, msg_type)
            if (wanted is None or topic in wanted) and encoding == "cdr":
                keep.add(cid)
            if topic not in self.topics:
                self.topics[topic] = TopicInfo(
                    topic, msg_type, None, _decode_qos(meta.get("offered_qos_profiles", "")),
                    meta.get("topic_type_hash", ""))

        return on_record
