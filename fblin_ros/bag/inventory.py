"""What an MCAP file holds — schemas, channels, message counts and times per channel, chunks and
their compression — from its summary, or, for a file without one (a recorder killed mid-run), from
a walk over its records up to the last complete one.

:func:`file_inventory` is what ``fblin bag info`` and ``fblin bag reindex``
(:mod:`fblin_ros.bag.reindex`) are built on. A complete file is described by its summary section
(constant time, what ``ros2 bag info`` reports); a file cut off is walked record by record with the
offset of each (every chunk decompressed and checked against its size and CRC, its messages
counted per channel), so the inventory says where the readable part ends and what was lost after
it: the bytes, and the log-time span of the chunk cut off when its header survived. The walk also
keeps what :func:`fblin_ros.bag.reindex.repair` needs to give the file a summary and a footer: each
chunk's message-index records, and the (log time, offset) of every message of the last chunk.
"""
from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
import zstandard
from mcap.exceptions import McapError

from fblin_ros.bag.decode import Schema
from fblin_ros.bag.records import (_MAGIC, _MSG, _OP_CHANNEL, _OP_CHUNK, _OP_FOOTER,
                                   _OP_MESSAGE, _OP_SCHEMA, _REC, _U16, _U32, CHANNEL, BagError,
                                   _parse, _string, open_chunk, string_map)

_OP_HEADER, _OP_MESSAGE_INDEX, _OP_METADATA, _OP_DATA_END = 0x01, 0x07, 0x0C, 0x0F
_OP_ATTACHMENT = 0x09
FOOTER_BYTES = 37  # footer record (9 + 20) + closing magic (8)


@dataclass(frozen=True)
class ChannelRecord:
    """One MCAP channel: ``id``, ``topic``, ``message_encoding`` (``cdr``), ``metadata``
    (``offered_qos_profiles``, ``topic_type_hash``) and its ``schema`` (None: schemaless)."""

    id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]
    schema_id: int
    schema: Schema | None

    @property
    def type(self) -> str:
        return self.schema.name if self.schema is not None else ""

    @property
    def qos(self) -> list[dict[str, Any]]:
        """The ``offered_qos_profiles`` YAML string as a list of dicts, values unchanged
        (``rosbags`` matches a channel to its metadata.yaml topic only if both hold the same)."""
        text = self.metadata.get("offered_qos_profiles", "")
        if not text.strip():
            return []
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            return []
        if isinstance(value, dict):
            value = [value]
        return [dict(v) for v in value if isinstance(v, dict)] if isinstance(value, list) else []


@dataclass
class ChunkRecord:
    """A complete chunk met by the walk: where it is, what it holds, and the message-index
    records that follow it (``index_counts``: channel → entries, ``index_offsets``: channel →
    byte offset, ``index_length``: bytes of the group)."""

    offset: int
    length: int  # the whole record, 9 + body
    start: int
    end: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    counts: dict[int, int] = field(default_factory=dict)
    index_offsets: dict[int, int] = field(default_factory=dict)
    index_counts: dict[int, int] = field(default_factory=dict)
    index_length: int = 0

    @property
    def indexed(self) -> bool:
        """Its message-index records follow it and list every message."""
        return self.index_counts == self.counts


@dataclass
class Lost:
    """What a file cut off lost after its readable part: ``bytes``, a description, and the
    log-time span [ns] of the chunk cut off (None when its header was cut too)."""

    bytes: int
    what: str
    start: int | None = None
    end: int | None = None


@dataclass
class FileInventory:
    """What one ``.mcap`` holds. ``source`` is ``summary`` (read from the summary section) or
    ``scan`` (a walk over the records). ``complete``: the footer is there; otherwise ``error``
    says why the walk stopped, ``readable_end`` where the last complete record ends and ``lost``
    what comes after it. ``counts``: messages per channel id; ``start``/``end``: first and last
    log time [ns] (None without messages)."""

    path: Path
    size: int
    source: str
    profile: str = ""
    library: str = ""
    has_header: bool = False
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, ChannelRecord] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start: int | None = None
    end: int | None = None
    compression: set[str] = field(default_factory=set)
    complete: bool = False
    error: str | None = None
    readable_end: int = 0
    lost: Lost | None = None
    chunks: list[ChunkRecord] = field(default_factory=list)
    loose_messages: int = 0
    metadata_records: int = 0
    attachments: int = 0
    rosbag2: dict[str, Any] | None = None  # the "rosbag2" metadata record, parsed
    last_chunk_index: dict[int, list[tuple[int, int]]] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def topic_counts(self) -> dict[str, int]:
        """Messages per topic (a topic on several channels summed)."""
        out: dict[str, int] = {}
        for cid, ch in self.channels.items():
            out[ch.topic] = out.get(ch.topic, 0) + self.counts.get(cid, 0)
        return out

    def summary(self) -> str:
        if self.complete:
            return f"{self.path.name}: {self.message_count} messages, complete"
        return (f"{self.path.name}: {self.message_count} messages readable up to byte "
                f"{self.readable_end} of {self.size} ({self.error})")

    # -- the walk's bookkeeping -------------------------------------------------------------------
    def _on_record(self, kind: int, rec: tuple) -> None:
        if kind == CHANNEL:
            cid, sid, topic, encoding, meta = rec
            self.channels[cid] = ChannelRecord(cid, topic, encoding, meta, sid,
                                               self.schemas.get(sid))
        else:
            sid, name, encoding, data = rec
            self.schemas[sid] = Schema(name, encoding, data)

    def _message(self, cid: int, t: int) -> None:
        self.counts[cid] = self.counts.get(cid, 0) + 1
        if self.start is None or t < self.start:
            self.start = t
        if self.end is None or t > self.end:
            self.end = t


def file_inventory(path: str | os.PathLike, *, scan: bool = False) -> FileInventory:
    """The inventory of one ``.mcap``: from its summary when it has a footer, a summary and
    statistics (unless ``scan``), else from a walk over its records (:func:`scan_file`)."""
    path = Path(path)
    if not scan:
        found = _from_summary(path)
        if found is not None:
            return found
    return scan_file(path)


def _from_summary(path: Path) -> FileInventory | None:
    from mcap.reader import SeekingReader

    size = path.stat().st_size
    try:
        with open(path, "rb") as fh:
            if fh.read(8) != _MAGIC:
                raise BagError(f"{path}: not an MCAP file")
            fh.seek(0)
            reader = SeekingReader(fh)
            header = reader.get_header()
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            rosbag2 = None
            for m in reader.iter_metadata() if summary.metadata_indexes else ():
                if m.name == "rosbag2":
                    rosbag2 = _parse_rosbag2(m.metadata)
    except (McapError, struct.error, ValueError, OSError, EOFError, KeyError) as exc:
        if isinstance(exc, BagError):
            raise
        return None
    inv = FileInventory(path, size, "summary", header.profile, header.library, True,
                        complete=True, readable_end=size, rosbag2=rosbag2)
    for sid, s in summary.schemas.items():
        inv.schemas[sid] = Schema(s.name, s.encoding, bytes(s.data))
    for cid, ch in summary.channels.items():
        inv.channels[cid] = ChannelRecord(cid, ch.topic, ch.message_encoding, dict(ch.metadata),
                                          ch.schema_id, inv.schemas.get(ch.schema_id))
    stats = summary.statistics
    inv.counts = {cid: int(n) for cid, n in stats.channel_message_counts.items()}
    if stats.message_count:
        inv.start, inv.end = int(stats.message_start_time), int(stats.message_end_time)
    inv.compression = {c.compression or "none" for c in summary.chunk_indexes}
    inv.metadata_records = stats.metadata_count
    inv.attachments = stats.attachment_count
    return inv


def _parse_rosbag2(meta: dict[str, str]) -> dict[str, Any] | None:
    try:
        info = yaml.safe_load(meta.get("serialized_metadata", ""))
    except yaml.YAMLError:
        return None
    if isinstance(info, dict) and "rosbag2_bagfile_information" in info:
        info = info["rosbag2_bagfile_information"]
    return info if isinstance(info, dict) else None


def scan_file(path: str | os.PathLike) -> FileInventory:
    """Walk every record of an MCAP file (chunks decompressed, sizes and CRCs checked) up to the
    footer or to the first record that is cut off or corrupt."""
    path = Path(path)
    size = path.stat().st_size
    inv = FileInventory(path, size, "scan")
    msg_unpack, rec_unpack = _MSG.unpack_from, _REC.unpack_from
    with open(path, "rb") as fh:
        if fh.read(8) != _MAGIC:
            raise BagError(f"{path}: not an MCAP file")
        offset = inv.readable_end = 8
        while True:
            head = fh.read(9)
            if len(head) < 9:
                inv.error = ("file ends before the MCAP footer" if not head else
                             "file ends inside a record header")
                if head:
                    inv.lost = Lost(len(head), "a record header cut off")
                break
            op, length = _REC.unpack(head)
            present = size - offset - 9
            if length > present:
                inv.error = (f"file ends inside a record (opcode 0x{op:02x} at byte {offset}, "
                             f"{max(present, 0)} of {length} bytes present)")
                inv.lost = _lost_record(op, fh.read(min(present, 64)), size - offset, length)
                break
            body = fh.read(length)
            try:
                if op == _OP_CHUNK:
                    _chunk(inv, body, offset, length, msg_unpack, rec_unpack)
                elif op == _OP_MESSAGE_INDEX:
                    _message_index(inv, body, offset, length)
                elif op == _OP_MESSAGE:
                    cid, _seq, t, _pt = msg_unpack(body, 0)
                    inv._message(cid, t)
                    inv.loose_messages += 1
                elif op == _OP_SCHEMA or op == _OP_CHANNEL:
                    inv._on_record(*_parse(op, body, 0, length))
                elif op == _OP_HEADER:
                    inv.has_header = True
                    inv.profile, o = _string(body, 0)
                    inv.library, _ = _string(body, o)
                elif op == _OP_METADATA:
                    inv.metadata_records += 1
                    name, meta = _metadata_record(body)
                    if name == "rosbag2":
                        inv.rosbag2 = _parse_rosbag2(meta)
                elif op == _OP_ATTACHMENT:
                    inv.attachments += 1
                elif op == _OP_DATA_END or op == _OP_FOOTER:
                    inv.complete = _has_footer(fh, size)
                    if not inv.complete:  # the summary section is cut off: the data is whole
                        inv.error = "the summary section or the footer is cut off"
                    inv.readable_end = size if inv.complete else offset
                    break
            except (struct.error, UnicodeDecodeError, BagError, ValueError, RuntimeError,
                    zstandard.ZstdError) as exc:
                inv.error = f"record at byte {offset} is corrupt ({type(exc).__name__}: {exc})"
                inv.lost = Lost(size - offset, f"a corrupt record (opcode 0x{op:02x}) and all "
                                "after it")
                if op == _OP_CHUNK and length >= 16:
                    inv.lost.start, inv.lost.end = struct.unpack_from("<QQ", body, 0)
                break
            offset += 9 + length
            inv.readable_end = offset
    # channels met before their schema record (allowed inside chunks) get it now
    for cid, ch in list(inv.channels.items()):
        if ch.schema is None and ch.schema_id in inv.schemas:
            inv.channels[cid] = ChannelRecord(cid, ch.topic, ch.message_encoding, ch.metadata,
                                              ch.schema_id, inv.schemas[ch.schema_id])
    return inv


def _chunk(inv: FileInventory, body: bytes, offset: int, length: int, msg_unpack,
           rec_unpack) -> None:
    start, end, compression, n, data = open_chunk(body, offset)
    usize = len(data)
    chunk = ChunkRecord(offset, 9 + length, start, end, compression, n, usize)
    index: dict[int, list[tuple[int, int]]] = {}
    view = memoryview(data)
    pos = 0
    counts = chunk.counts
    while pos < usize:
        iop, ilen = rec_unpack(view, pos)
        rec_start = pos
        pos += 9
        rec_end = pos + ilen
        if rec_end > usize:
            raise BagError(f"record overruns the chunk at byte {offset}")
        if iop == _OP_MESSAGE:
            cid, _seq, t, _pt = msg_unpack(view, pos)
            counts[cid] = counts.get(cid, 0) + 1
            entries = index.get(cid)
            if entries is None:
                entries = index[cid] = []
            entries.append((t, rec_start))
        elif iop == _OP_SCHEMA or iop == _OP_CHANNEL:
            inv._on_record(*_parse(iop, view, pos, rec_end))
        pos = rec_end
    for cid, entries in index.items():
        inv.counts[cid] = inv.counts.get(cid, 0) + len(entries)
        lo = min(t for t, _ in entries)
        hi = max(t for t, _ in entries)
        if inv.start is None or lo < inv.start:
            inv.start = lo
        if inv.end is None or hi > inv.end:
            inv.end = hi
    inv.compression.add(compression or "none")
    inv.chunks.append(chunk)
    inv.last_chunk_index = index


def _message_index(inv: FileInventory, body: bytes, offset: int, length: int) -> None:
    """A message-index record: part of the group of the chunk it directly follows."""
    if not inv.chunks:
        return
    chunk = inv.chunks[-1]
    if offset != chunk.offset + chunk.length + chunk.index_length:
        return  # not contiguous with its chunk: not usable as that chunk's index
    (cid,) = _U16.unpack_from(body, 0)
    (n,) = _U32.unpack_from(body, 2)
    chunk.index_offsets[cid] = offset
    chunk.index_counts[cid] = n // 16
    chunk.index_length += 9 + length


def _metadata_record(body: bytes) -> tuple[str, dict[str, str]]:
    name, o = _string(body, 0)
    return name, string_map(body, o)[0]


def _has_footer(fh, size: int) -> bool:
    if size < 8 + FOOTER_BYTES:
        return False
    fh.seek(size - FOOTER_BYTES)
    tail = fh.read(FOOTER_BYTES)
    return tail[:9] == bytes([_OP_FOOTER]) + struct.pack("<Q", 20) and tail[-8:] == _MAGIC


def _lost_record(op: int, head: bytes, present: int, length: int) -> Lost:
    """What a record cut off held (a chunk's header gives its log-time span)."""
    names = {_OP_CHUNK: "chunk", _OP_MESSAGE: "message", _OP_MESSAGE_INDEX: "message index",
             _OP_SCHEMA: "schema", _OP_CHANNEL: "channel", _OP_METADATA: "metadata"}
    what = f"a {names.get(op, f'opcode 0x{op:02x}')} record cut off ({present} of " \
           f"{9 + length} bytes present)"
    lost = Lost(present, what)
    if op == _OP_CHUNK and len(head) >= 16:
        lost.start, lost.end = struct.unpack_from("<QQ", head, 0)
    elif op == _OP_MESSAGE and len(head) >= 14:
        lost.start = lost.end = struct.unpack_from("<Q", head, 6)[0]
    return lost
