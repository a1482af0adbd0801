"""Stream messages out of a rosbag2 MCAP bag (a run directory or a bare ``.mcap``).

Reading is sequential, one chunk in memory at a time (``mcap``'s :class:`StreamReader`), so a bag
larger than memory works and a file cut off mid-write (a recorder killed with SIGKILL) is read up
to its last complete chunk: :attr:`BagReader.report` then says where the file ended and how many
messages were readable, instead of raising.

Messages come in file order, which for a recorder (ours or rosbag2's) is receive order; a split
bag's files are read one after the other. :meth:`BagReader.messages` yields :class:`BagMessage`
objects (optionally decoded); :meth:`BagReader.iter_raw` is the fast path for whole-bag passes
(``(topic, log_time, data)`` tuples, payloads copied only for the topics asked for).

Decoding CDR to Python message objects uses ``rclpy.serialization.deserialize_message`` with the
generated message class: it is the same typesupport that put the bytes on the wire, so every
installed type round-trips exactly, and it adds no dependency beyond the ROS wheels the package
already uses (``mcap-ros2-support`` would parse the schema text in pure Python, ~10× slower, and is
not installed). Without rclpy, :meth:`BagReader.messages` still yields the raw CDR bytes.
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
import zstandard
from mcap.exceptions import McapError

from fblin_ros.bag import msgdefs


class BagError(ValueError):
    """The path is not a bag (no metadata.yaml / .mcap, not MCAP, unreadable metadata)."""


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
    the read and ``offset`` the byte at which the last complete record ended.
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
                if kind == _CHANNEL and rec[0] in keep and (wanted is None or rec[2] in wanted):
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
            if kind == _SCHEMA:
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


# -- a lean MCAP record walker ------------------------------------------------------------------
# mcap's StreamReader would parse a chunk cut off by a crash into garbage records when the chunk
# has no CRC (rosbag2 writes uncompressed chunks without CRCs); this walker checks each record's
# declared length against the bytes present before parsing it, and is ~3x faster.
_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
_SCHEMA, _CHANNEL = 1, 2
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")


def _string(buf, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    return bytes(buf[off:off + n]).decode("utf-8"), off + n


def _parse(op: int, body, off: int, end: int):
    """(kind, fields) of a schema or channel record in ``body[off:end]``."""
    if op == _OP_CHANNEL:
        (cid,) = _U16.unpack_from(body, off)
        (sid,) = _U16.unpack_from(body, off + 2)
        topic, o = _string(body, off + 4)
        encoding, o = _string(body, o)
        (mlen,) = _U32.unpack_from(body, o)
        o += 4
        meta_end = o + mlen
        meta = {}
        while o < meta_end:
            k, o = _string(body, o)
            v, o = _string(body, o)
            meta[k] = v
        return _CHANNEL, (cid, sid, topic, encoding, meta)
    if op == _OP_SCHEMA:
        (sid,) = _U16.unpack_from(body, off)
        name, o = _string(body, off + 2)
        return _SCHEMA, (sid, name)
    return None


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise BagError(f"chunk compression {compression!r} is not supported")


def iter_records(path: Path, report: ReadReport, on_record, with_data: set[int] | None = None
                 ) -> Iterator[tuple[int, int, int, bytes | None]]:
    """``(channel_id, log_time, publish_time, data)`` of every message of an MCAP file, in file
    order (chunks expanded); schema and channel records go to ``on_record(kind, fields)`` as they
    are met. ``data`` is None for channels not in ``with_data`` (all channels when None).

    Stops at the footer (``report.complete``) or at the first record that is cut off or corrupt
    (``report.error``, ``report.offset`` = end of the last good record); a chunk is checked
    whole (length, size, CRC when present) before any of its messages is yielded.
    """
    msg_unpack = _MSG.unpack_from
    rec_unpack = _REC.unpack_from
    with open(path, "rb", buffering=0) as raw:
        fh = io.BufferedReader(raw, buffer_size=1 << 20)
        if fh.read(8) != _MAGIC:
            report.error = "not an MCAP file (bad magic)"
            return
        offset = 8
        while True:
            head = fh.read(9)
            if len(head) < 9:
                report.error = ("file ends before the MCAP footer" if not head else
                                "file ends inside a record header")
                break
            op, length = _REC.unpack(head)
            if length > report.file_size:
                report.error = f"record at byte {offset} declares {length} bytes (corrupt)"
                break
            body = fh.read(length)
            if len(body) < length:
                report.error = (f"file ends inside a record (opcode 0x{op:02x} at byte {offset}, "
                                f"{len(body)} of {length} bytes present)")
                break
            try:
                if op == _OP_CHUNK:
                    _start, _end, size, crc = _CHUNK.unpack_from(body, 0)
                    compression, o = _string(body, 28)
                    (n,) = _U64.unpack_from(body, o)
                    data = _decompress(compression, body[o + 8:o + 8 + n], size)
                    if len(data) != size or (crc and zlib.crc32(data) != crc):
                        raise BagError(f"chunk at byte {offset} fails its size/CRC check")
                    view = memoryview(data)
                    pos = 0
                    while pos < size:
                        iop, ilen = rec_unpack(view, pos)
                        pos += 9
                        end = pos + ilen
                        if end > size:
                            raise BagError(f"record overruns the chunk at byte {offset}")
                        if iop == _OP_MESSAGE:
                            cid, _seq, t, pt = msg_unpack(view, pos)
                            yield cid, t, pt, (bytes(view[pos + 22:end])
                                               if with_data is None or cid in with_data else None)
                        elif iop == _OP_SCHEMA or iop == _OP_CHANNEL:
                            on_record(*_parse(iop, view, pos, end))
                        pos = end
                elif op == _OP_MESSAGE:
                    cid, _seq, t, pt = msg_unpack(body, 0)
                    yield cid, t, pt, (body[22:] if with_data is None or cid in with_data
                                       else None)
                elif op == _OP_SCHEMA or op == _OP_CHANNEL:
                    on_record(*_parse(op, body, 0, length))
            except (struct.error, UnicodeDecodeError, BagError, ValueError, RuntimeError) as exc:
                report.error = f"{type(exc).__name__}: {exc}"
                break
            except zstandard.ZstdError as exc:
                report.error = f"chunk at byte {offset} does not decompress ({exc})"
                break
            offset += 9 + length
            report.offset = offset
            if op == _OP_FOOTER:
                report.complete = True
                break


def read_messages(path: str | os.PathLike, topics: Collection[str] | None = None, *,
                  decode: bool = True) -> Iterator[BagMessage]:
    """Shorthand for ``BagReader(path).messages(topics, decode=decode)``."""
    yield from BagReader(path).messages(topics, decode=decode)
