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

Decoding (:mod:`fblin_ros.bag.decode`) uses the installed Python class of a type when the caller
hands over the ROS install's types (``BagReader(path, installed=fblin_ros.ros.bag_io.ROS_TYPES)``:
rclpy's typesupport, which put the bytes on the wire) and the class can be imported, and otherwise
the bag's own ``ros2msg`` schema (mcap-ros2-support's decoder), so a bag of types not installed
here decodes fully. A schema that is missing or unparsable is an error naming the topic.

Only ``cdr`` is read. A topic in another serialization format (metadata.yaml's
``serialization_format`` or the channel's ``message_encoding``) is an error when nothing else was
asked for; asked for together with cdr topics, it is skipped with a :class:`BagWarning` naming it
and its message count (also in :attr:`ReadReport.skipped`) — never zero messages in silence.

Split bags (rosbag2's ``max_bag_size``/``max_bag_duration``): the files of metadata.yaml's
``relative_file_paths``, or, without metadata.yaml, every ``.mcap`` of the directory ordered by
the index rosbag2 puts before ``.mcap`` (``run_2.mcap`` before ``run_10.mcap``); topic counts are
summed over the files.
"""
from __future__ import annotations

import os
import re
import struct
import warnings
from collections.abc import Callable, Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import yaml
from mcap.exceptions import McapError

from fblin_ros.bag import decode as decoding
from fblin_ros.bag.records import CHANNEL, SCHEMA, BagError, iter_records

CDR = "cdr"


class BagWarning(UserWarning):
    """Something of the bag was left out of a read (topics in a serialization format other than
    cdr, asked for together with cdr topics)."""


@dataclass(frozen=True)
class TopicInfo:
    """One recorded topic: ``name``, ``type`` (``pkg/msg/Type``, or ``pkg/Type`` as some bags
    spell it), message ``count``, ``serialization_format`` (``cdr``).

    ``count`` comes from metadata.yaml (or the MCAP summaries, summed over the files); ``None``
    when neither exists.
    """

    name: str
    type: str
    count: int | None = None
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list, compare=False)
    type_hash: str = ""
    serialization_format: str = CDR


class BagMessage(NamedTuple):
    """One message: ``topic``, ``type``, ``log_time`` [ns] (receive), ``publish_time`` [ns], CDR
    ``data``; ``msg`` is the decoded object when the reader decodes. (A named tuple: built in a
    third of a frozen dataclass's time, which a raw read of a large bag feels.)"""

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
    the earliest and the latest). ``skipped``: topics left out because their serialization
    format is not cdr, with their format and the messages skipped.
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
    skipped: dict[str, tuple[str, int]] = field(default_factory=dict)  # topic: (format, count)

    def summary(self) -> str:
        state = "complete" if self.complete else (
            f"TRUNCATED: readable up to byte {self.offset} of {self.file_size} ({self.error})")
        return f"{self.path.name}: {self.messages} messages, {state}"


_INDEX = re.compile(r"_(\d+)\.mcap$")


def split_order(paths) -> list[Path]:
    """``.mcap`` files in the order rosbag2 wrote them: by the index before ``.mcap``
    (``run_2.mcap`` before ``run_10.mcap``), then by name."""
    def key(p: Path):
        m = _INDEX.search(p.name)
        return (0, int(m.group(1)), p.name) if m else (1, 0, p.name)

    return sorted((Path(p) for p in paths), key=key)


def read_metadata(path: Path) -> dict:
    """metadata.yaml's ``rosbag2_bagfile_information`` (BagError when it is not that)."""
    try:
        meta = yaml.safe_load(path.read_text())["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise BagError(f"{path}: not rosbag2 metadata ({exc})") from None
    if not isinstance(meta, dict):
        raise BagError(f"{path}: not rosbag2 metadata (rosbag2_bagfile_information is not a map)")
    return meta


def find_mcap(path: Path) -> tuple[list[Path], dict | None]:
    """(mcap files in order, parsed metadata.yaml or None) for a bag directory or a bare file.

    A split bag (rosbag2's ``max_bag_size``/``max_bag_duration``) lists several files in
    ``relative_file_paths``; without metadata.yaml they are ordered by :func:`split_order`.
    """
    if path.is_dir():
        meta_path = path / "metadata.yaml"
        meta = None
        if meta_path.is_file():
            meta = read_metadata(meta_path)
            if meta.get("storage_identifier") != "mcap":
                raise BagError(f"{path}: storage {meta.get('storage_identifier')!r} is not "
                               "supported (only mcap)")
            mode = meta.get("compression_mode") or ""
            if mode and mode.lower() != "none":
                raise BagError(
                    f"{path}: rosbag2 {mode} compression ({meta.get('compression_format')}) is "
                    "not supported; decompress the bag first (ros2 bag convert, or zstd -d on "
                    "each file and fblin bag reindex)")
            files = [path / Path(f).name for f in meta.get("relative_file_paths", []) or []]
            missing = [f.name for f in files if not f.exists()]
            if missing and len(missing) == len(files):
                files = []
            elif missing:
                raise BagError(f"{path}: metadata.yaml lists files that are not there: {missing}")
            if files:
                return files, meta
        found = split_order(path.glob("*.mcap"))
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
    """A bag opened for streaming. ``BagReader(path)`` with a run directory or an ``.mcap``;
    ``installed`` the ROS install's types (:data:`fblin_ros.ros.bag_io.ROS_TYPES`) for ROS message
    objects, else messages are decoded from the bag's own schemas.

    :attr:`topics` lists what metadata.yaml (or, for a bare file, the MCAP summary) declares; for
    a bare file cut off before its summary, topics appear as channels are met while streaming.
    """

    def __init__(self, path: str | os.PathLike, *,
                 installed: decoding.InstalledTypes | None = None) -> None:
        self.path = Path(path)
        self.installed = installed
        self.mcap_paths, self._meta = find_mcap(self.path)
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
                    tm.get("type_description_hash", ""),
                    str(tm.get("serialization_format") or CDR))
        else:
            self.topics = self._summary_topics()
        self.report: ReadReport | None = None
        self.decoders: dict[str, decoding.TopicDecoder] = {}  # topic → how it was decoded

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
        """Topics from the MCAP summaries of the files, counts summed over them ({} when the
        first file has none; a later file without one leaves the counts unknown, None)."""
        from mcap.reader import SeekingReader

        found: dict[str, TopicInfo] = {}
        counts: dict[str, int] = {}
        all_counted = True
        for k, path in enumerate(self.mcap_paths):
            try:
                with open(path, "rb") as fh:
                    summary = SeekingReader(fh).get_summary()
            except (McapError, struct.error, ValueError, OSError, EOFError):
                summary = None
            if summary is None or summary.statistics is None:
                if k == 0 and summary is None:
                    return {}
                all_counted = False
            stats = summary.statistics.channel_message_counts if summary and \
                summary.statistics else {}
            for cid, ch in (summary.channels.items() if summary else ()):
                schema = summary.schemas.get(ch.schema_id)
                counts[ch.topic] = counts.get(ch.topic, 0) + int(stats.get(cid, 0))
                if ch.topic not in found:
                    found[ch.topic] = TopicInfo(
                        ch.topic, schema.name if schema else "", None,
                        _decode_qos(ch.metadata.get("offered_qos_profiles", "")),
                        ch.metadata.get("topic_type_hash", ""), ch.message_encoding)
        return {t: TopicInfo(i.name, i.type, counts[t] if all_counted else None,
                             i.offered_qos_profiles, i.type_hash, i.serialization_format)
                for t, i in found.items()}

    def _check_formats(self, wanted: Collection[str] | None) -> None:
        """Refuse a read whose every declared topic asked for is in a format other than cdr."""
        bad = {t: i for t, i in self.topics.items() if i.serialization_format != CDR}
        asked_bad = [t for t in bad if wanted is None or t in wanted]
        if not asked_bad:
            return
        if wanted is None:
            asked_good = any(t not in bad for t in self.topics)
        else:
            asked_good = any(t not in bad for t in wanted)
        if not asked_good:
            raise BagError(f"{self.path}: {_describe(bad, asked_bad)}: only cdr can be read")

    def _finish_skipped(self, report: ReadReport) -> None:
        """At the end of a read: topics skipped for their format → an error when nothing was
        read, else a warning naming them and their counts."""
        if not report.skipped:
            return
        what = ", ".join(f"{t} [{fmt}, {n} messages]" for t, (fmt, n) in report.skipped.items())
        if report.messages == 0:
            raise BagError(f"{self.path}: topic(s) {what} are in a serialization format other "
                           "than cdr: only cdr can be read")
        warnings.warn(f"{self.path}: skipped topic(s) {what}: serialization format other than "
                      "cdr", BagWarning, stacklevel=3)

    def missing(self, required: Collection[str]) -> list[str]:
        """The topics of ``required`` the bag does not declare."""
        return [t for t in required if t not in self.topics]

    def messages(self, topics: Collection[str] | None = None, *, decode: bool = True,
                 start_ns: int | None = None, stop_ns: int | None = None,
                 decoder: str = "auto") -> Iterator[BagMessage]:
        """Yield the messages of ``topics`` (all when None) with ``start_ns <= log_time < stop_ns``.

        With ``decode`` each :class:`BagMessage` carries ``msg``, the decoded object: the
        installed ROS class when the reader has ``installed`` types and the class is importable,
        else built from the bag's schema (``decoder="schema"`` always uses the schema;
        :attr:`decoders` says which path each topic took). A truncated or corrupt file ends the
        iteration at the last complete chunk; the outcome is in :attr:`report` once the iterator
        is exhausted (or closed).

        Raises :class:`BagError` for a topic whose schema is missing or unparsable (decoding a
        type not installed) or whose message does not decode, and when every topic asked for is
        in a serialization format other than cdr (asked for with cdr topics: a
        :class:`BagWarning`, and :attr:`ReadReport.skipped`).
        """
        if decoder not in decoding.DECODERS:
            raise ValueError(f"decoder must be one of {', '.join(decoding.DECODERS)}, "
                             f"got {decoder!r}")
        wanted = None if topics is None else set(topics)
        self._check_formats(wanted)
        report = ReadReport(self.mcap_path, self.file_size)
        self.report = report
        lo = -1 if start_ns is None else start_ns
        hi = 1 << 64 if stop_ns is None else stop_ns
        per_topic = report.per_topic
        n = 0  # the report is written at the end of each file (and if the caller stops early)
        first = last = None
        for file_report in self._files(report):
            chans = _Channels(self, wanted, report)
            keep, skip, channels = chans.keep, chans.skip, chans.channels
            decoders: dict[int, Callable[[bytes], Any]] = {}
            counts: dict[int, int] = {}
            try:
                for cid, t, pt, data in iter_records(file_report.path, file_report, chans, keep):
                    if cid not in keep:
                        if cid in skip:
                            skip[cid] += 1
                        continue
                    if t < lo or t >= hi:
                        continue
                    topic, msg_type = channels[cid]
                    msg = None
                    if decode:
                        dec = decoders.get(cid)
                        if dec is None:
                            dec = decoders[cid] = self._decoder(chans, cid, decoder)
                        try:
                            msg = dec(data)
                        except Exception as exc:  # the typesupport's or the schema decoder's
                            raise BagError(f"topic {topic}: the message logged at {t} ns does "
                                           f"not decode as {msg_type} ({type(exc).__name__}: "
                                           f"{exc})") from None
                    if n == 0:
                        first = t
                    n += 1
                    counts[cid] = counts.get(cid, 0) + 1
                    last = t
                    yield BagMessage(topic, msg_type, t, pt, data, msg)
            finally:
                report.messages, report.first_time, report.last_time = n, first, last
                for cid, k in counts.items():
                    topic = channels[cid][0]
                    per_topic[topic] = per_topic.get(topic, 0) + k
            chans.count_skipped()
        self._finish_skipped(report)

    def _decoder(self, chans: _Channels, cid: int, prefer: str) -> Callable[[bytes], Any]:
        topic, msg_type = chans.channels[cid]
        schema, type_hash = chans.meta[cid]
        found = decoding.topic_decoder(topic, msg_type, schema, type_hash, prefer,
                                       self.installed)
        self.decoders[topic] = found
        return found.decode

    def iter_raw(self, data_topics: Collection[str] | None = None
                 ) -> Iterator[tuple[str, int, bytes | None]]:
        """``(topic, log_time, data)`` of every CDR message, the fast path for whole-bag passes.

        ``data`` is the CDR bytes for topics in ``data_topics`` (all when None), else None — a
        pass that only needs the timing of a topic skips copying its payloads. Topics of
        ``data_topics`` in another serialization format than cdr are skipped as in
        :meth:`messages`.
        """
        wanted = None if data_topics is None else set(data_topics)
        self._check_formats(wanted)
        report = ReadReport(self.mcap_path, self.file_size)
        self.report = report
        count = 0
        last = None
        for file_report in self._files(report):
            chans = _Channels(self, wanted, report, keep_all=True)
            keep, channels, skip = chans.keep, chans.channels, chans.skip
            with_data = chans.with_data
            topic_of: dict[int, str] = {}
            for cid, t, _pt, data in iter_records(file_report.path, file_report, chans,
                                                  with_data):
                topic = topic_of.get(cid)
                if topic is None:
                    if cid not in keep:
                        if cid in skip:
                            skip[cid] += 1
                        continue
                    topic = topic_of[cid] = channels[cid][0]
                count += 1
                if count == 1:
                    report.first_time = t
                last = t
                yield topic, t, data
            report.messages = count
            chans.count_skipped()
        report.last_time = last
        self._finish_skipped(report)

    def scan(self, data_topics: Collection[str], on_times: Callable[[str, list[int]], None]
             ) -> Iterator[tuple[str, int, int, bytes]]:
        """``(topic, log_time, publish_time, data)`` of the messages of ``data_topics`` only, in
        file order; the log times [ns] of every message, of every topic, go to
        ``on_times(topic, times)`` once per chunk (``times`` in file order, a list reused
        afterwards: copy it to keep it).

        The fastest whole-bag pass: a topic whose timing is all that is needed is never handled
        message by message. A topic taken out of ``data_topics`` (a set) while scanning is not
        yielded any more from the next chunk on. :attr:`report` counts every message
        (``per_topic`` too), whatever its serialization format; the payloads of a topic of
        ``data_topics`` in another format than cdr are skipped as in :meth:`messages`.
        """
        self._check_formats(data_topics)
        report = ReadReport(self.mcap_path, self.file_size)
        self.report = report
        wanted = data_topics
        per_topic = report.per_topic
        for file_report in self._files(report):
            chans = _Channels(self, None, report, every_format=True)
            channels = chans.channels
            times: dict[int, list[int]] = {}  # channel id → log times of the current chunk
            appenders: dict[int, Callable[[int], None]] = {}
            with_data: dict[int, str] = {}  # channel id → topic, for the topics of data_topics
            skipped: dict[int, str] = {}  # channel id → topic, data topics not in cdr

            def on_record(kind, rec, chans=chans, times=times, appenders=appenders,
                          with_data=with_data, skipped=skipped):
                chans(kind, rec)
                cid = rec[0]
                if kind == CHANNEL and cid not in times:
                    times[cid] = []
                    appenders[cid] = times[cid].append
                    if rec[2] in wanted:
                        if cid in chans.cdr:
                            with_data[cid] = rec[2]
                        else:
                            skipped[cid] = rec[2]
                            report.skipped.setdefault(rec[2], (chans.formats[cid], 0))

            def hand_over(times=times, channels=channels, with_data=with_data,
                          skipped=skipped):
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
                        if cid in skipped:
                            fmt, n = report.skipped[topic]
                            report.skipped[topic] = (fmt, n + len(block))
                        on_times(topic, block)
                        block.clear()

            yield from iter_records(file_report.path, file_report, on_record, with_data,
                                    appenders, hand_over)
            hand_over()
        if report.skipped:
            what = ", ".join(f"{t} [{fmt}, {n} messages]"
                             for t, (fmt, n) in report.skipped.items())
            warnings.warn(f"{self.path}: the payloads of topic(s) {what} were not read: "
                          "serialization format other than cdr", BagWarning, stacklevel=2)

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


def _describe(topics: dict[str, TopicInfo], names: Collection[str]) -> str:
    """``topic(s) /a [wrong_format, 4 messages], …``."""
    parts = []
    for t in names:
        info = topics[t]
        count = "" if info.count is None else f", {info.count} messages"
        parts.append(f"{t} [{info.serialization_format}{count}]")
    return "topic(s) " + ", ".join(parts) + " in a serialization format other than cdr"


class _Channels:
    """The schema and channel records of one file, as :func:`iter_records` meets them (channel
    ids are per file): ``channels`` (id → topic, type), ``meta`` (id → schema, type hash),
    ``formats`` (id → serialization format), ``cdr`` (the ids in cdr); ``keep``: the ids of the
    topics asked for (``wanted``, all when None) in cdr — with ``keep_all`` every cdr id, the
    ones asked for in ``with_data``; with ``every_format`` every id. ``skip``: id → messages
    skipped, for the topics asked for in another format. Topics the reader did not know yet are
    added to its :attr:`BagReader.topics`."""

    def __init__(self, reader: BagReader, wanted: set[str] | None, report: ReadReport, *,
                 keep_all: bool = False, every_format: bool = False) -> None:
        self.reader, self.wanted, self.report = reader, wanted, report
        self.keep_all, self.every_format = keep_all, every_format
        self.schemas: dict[int, decoding.Schema] = {}
        self.channels: dict[int, tuple[str, str]] = {}
        self.meta: dict[int, tuple[decoding.Schema | None, str]] = {}
        self.formats: dict[int, str] = {}
        self.cdr: set[int] = set()
        self.keep: set[int] = set()
        self.with_data: set[int] = set()
        self.skip: dict[int, int] = {}

    def __call__(self, kind: int, rec: tuple) -> None:
        if kind == SCHEMA:
            sid, name, encoding, data = rec
            self.schemas[sid] = decoding.Schema(name, encoding, data)
            return
        cid, schema_id, topic, encoding, meta = rec
        schema = self.schemas.get(schema_id)
        msg_type = schema.name if schema is not None else ""
        type_hash = meta.get("topic_type_hash", "")
        self.channels[cid] = (topic, msg_type)
        self.meta[cid] = (schema, type_hash)
        declared = self.reader.topics.get(topic)
        fmt = encoding if encoding != CDR or declared is None else declared.serialization_format
        self.formats[cid] = fmt
        if declared is None:
            self.reader.topics[topic] = TopicInfo(
                topic, msg_type, None, _decode_qos(meta.get("offered_qos_profiles", "")),
                type_hash, encoding)
        asked = self.wanted is None or topic in self.wanted
        if fmt == CDR:
            self.cdr.add(cid)
            if asked or self.keep_all or self.every_format:
                self.keep.add(cid)
            if asked:
                self.with_data.add(cid)
        else:
            if self.every_format:
                self.keep.add(cid)
            elif asked:
                self.skip.setdefault(cid, 0)  # the summary repeats the channel records
                self.report.skipped.setdefault(topic, (fmt, 0))

    def count_skipped(self) -> None:
        """Add this file's skipped messages to the report."""
        for cid, n in self.skip.items():
            topic = self.channels[cid][0]
            fmt, before = self.report.skipped[topic]
            self.report.skipped[topic] = (fmt, before + n)
