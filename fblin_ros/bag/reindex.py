"""``fblin bag reindex``: rebuild a bag's metadata.yaml from its MCAP files, as ``ros2 bag
reindex`` does — after a recorder crash, or for a folder of bare ``.mcap`` files.

Every ``.mcap`` of the directory is taken, in the order rosbag2 wrote them
(:func:`fblin_ros.bag.reader.split_order`), and described by :func:`~fblin_ros.bag.inventory.
file_inventory`. metadata.yaml (version 9) then lists the files, their spans and counts, and every
topic with the type, serialization format, offered QoS and type hash its MCAP channel carries —
taken verbatim, since ``rosbags`` matches a channel to its metadata.yaml topic on all of them and
reads nothing for a mismatch. ``custom_data`` and ``ros_distro`` are kept from the metadata.yaml
being replaced (or from the file's ``rosbag2`` metadata record).

A file cut off (a recorder killed with SIGKILL: no summary, no footer, maybe half a chunk) is
repaired in place unless ``repair=False``: the bytes after its last complete chunk are cut, the
message index of that chunk is written anew, and a summary (schemas, channels, statistics, chunk
indexes) and a footer are appended — the file is then complete for every MCAP reader (``rosbags``
needs the footer; mcap's ``SeekingReader`` uses the summary). The report says what was lost: the
bytes cut and the log-time span of the chunk that was being written.
"""
from __future__ import annotations

import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fblin_ros.bag.inventory import (_MAGIC, ChunkRecord, FileInventory, file_inventory,
                                     scan_file)
from fblin_ros.bag.reader import read_metadata, split_order
from fblin_ros.bag.records import BagError
from fblin_ros.bag.writer import ROS_DISTRO, FileEntry, bag_metadata, topic_entry, write_metadata


@dataclass
class FileRepair:
    """What reindex did to one file: ``action`` (``none``: complete already; ``repaired``;
    ``would repair`` in a dry run; ``left truncated`` with ``repair=False``), the bytes cut and
    the inventory after."""

    path: Path
    action: str
    messages: int
    cut_bytes: int = 0
    lost: str = ""
    indexed: bool = True  # the repaired summary carries chunk indexes


@dataclass
class ReindexReport:
    """The outcome of :func:`reindex`: the files in order, the metadata written (its message
    count and per-topic counts) and, when there was one, the replaced metadata's counts."""

    bag: Path
    files: list[FileRepair] = field(default_factory=list)
    message_count: int = 0
    topics: dict[str, int] = field(default_factory=dict)
    previous_count: int | None = None
    previous_topics: dict[str, int] | None = None
    written: bool = False
    notes: list[str] = field(default_factory=list)

    def text(self) -> str:
        lines = []
        for f in self.files:
            line = f"{f.path.name}: {f.messages} messages, {f.action}"
            if f.cut_bytes:
                line += f"; {f.cut_bytes} bytes after the last complete record cut"
            if f.lost:
                line += f" ({f.lost})"
            if not f.indexed:
                line += "; no chunk index (unindexed chunks or messages outside chunks)"
            lines.append(line)
        verb = "wrote" if self.written else "would write"
        lines.append(f"{verb} {self.bag / 'metadata.yaml'}: {self.message_count} messages on "
                     f"{len(self.topics)} topics")
        if self.previous_count is not None:
            delta = self.message_count - self.previous_count
            lines.append(f"the metadata.yaml replaced counted {self.previous_count} messages "
                         f"({delta:+d})")
            for t in sorted(set(self.topics) | set(self.previous_topics or {})):
                before = (self.previous_topics or {}).get(t)
                now = self.topics.get(t, 0)
                if before != now:
                    lines.append(f"  {t}: {before if before is not None else '—'} → {now}")
        lines += [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"


def reindex(bag: str | os.PathLike, *, repair: bool = True, dry_run: bool = False
            ) -> ReindexReport:
    """Rebuild ``bag/metadata.yaml`` from the ``.mcap`` files of the directory ``bag`` (repair
    the files cut off unless ``repair=False``; change nothing with ``dry_run``)."""
    bag = Path(bag)
    if bag.is_file():
        raise BagError(f"{bag} is a file; reindex takes a bag directory (put the .mcap files in "
                       "one and pass the directory)")
    if not bag.is_dir():
        raise FileNotFoundError(f"no bag directory at {bag}")
    paths = split_order(bag.glob("*.mcap"))
    if not paths:
        raise BagError(f"{bag}: no .mcap file to index")
    report = ReindexReport(bag)
    previous = None
    if (bag / "metadata.yaml").is_file():
        try:
            previous = read_metadata(bag / "metadata.yaml")
            report.previous_count = int(previous.get("message_count", 0))
            report.previous_topics = {
                e["topic_metadata"]["name"]: int(e.get("message_count", 0))
                for e in previous.get("topics_with_message_count", []) or []}
        except (BagError, KeyError, TypeError, ValueError) as exc:
            report.notes.append(f"the metadata.yaml replaced did not parse ({exc})")
            previous = None
    inventories = []
    for path in paths:
        inv = file_inventory(path)
        if inv.profile and inv.profile != "ros2":
            report.notes.append(f"{path.name}: MCAP profile {inv.profile!r}, not ros2")
        fix = FileRepair(path, "none", inv.message_count)
        if not inv.complete:
            fix.cut_bytes = inv.size - _cut_offset(inv)
            fix.lost = _lost_text(inv)
            fix.indexed = _indexable(inv)
            if dry_run:
                fix.action = "would repair" if repair else "left truncated"
            elif repair:
                repair_file(inv)
                inv = file_inventory(path)
                if not inv.complete:
                    raise BagError(f"{path}: the repair did not give a complete file "
                                   f"({inv.error}); please report this")
                fix.action = "repaired"
            else:
                fix.action = "left truncated (rosbags cannot read it without a footer)"
        fix.messages = inv.message_count
        report.files.append(fix)
        inventories.append(inv)
    meta = metadata_from(inventories, previous)
    info = meta["rosbag2_bagfile_information"]
    report.message_count = info["message_count"]
    report.topics = {e["topic_metadata"]["name"]: e["message_count"]
                     for e in info["topics_with_message_count"]}
    if not dry_run:
        write_metadata(bag / "metadata.yaml", meta)
        report.written = True
    return report


def metadata_from(inventories: list[FileInventory], previous: dict | None = None
                  ) -> dict[str, Any]:
    """metadata.yaml for files described by ``inventories`` (in reading order): topics by name,
    counts summed over files, each topic's type, format, QoS and hash from its first channel."""
    topics: dict[str, dict[str, Any]] = {}
    files = []
    for inv in inventories:
        for cid, ch in inv.channels.items():
            n = inv.counts.get(cid, 0)
            if ch.topic in topics:
                topics[ch.topic]["message_count"] += n
                continue
            topics[ch.topic] = topic_entry(
                ch.topic, ch.type, ch.qos, ch.metadata.get("topic_type_hash", ""), n,
                ch.message_encoding)
        files.append(FileEntry(inv.path.name, inv.start or 0, inv.end or 0, inv.message_count))
    source = previous
    if source is None:
        source = next((inv.rosbag2 for inv in inventories if inv.rosbag2), None)
    custom = (source or {}).get("custom_data") or None
    distro = (source or {}).get("ros_distro") or ROS_DISTRO
    return bag_metadata(list(topics.values()), files, custom if isinstance(custom, dict) else None,
                        str(distro))


# -- repairing a file cut off -----------------------------------------------------------------
def _regenerate_last(inv: FileInventory) -> bool:
    """Whether the last chunk's message index is rewritten: it is incomplete (the file was cut
    inside it, or before it) and nothing but that index follows the chunk."""
    if not inv.chunks:
        return False
    last = inv.chunks[-1]
    return not last.indexed and inv.readable_end == last.offset + last.length + last.index_length


def _cut_offset(inv: FileInventory) -> int:
    """Where the repaired file's data section ends before the appended records."""
    if _regenerate_last(inv):
        last = inv.chunks[-1]
        return last.offset + last.length
    return inv.readable_end


def _indexable(inv: FileInventory) -> bool:
    """Whether the repaired file can carry chunk indexes: every chunk's message index is in the
    file (the last one's rewritten if need be) and no message lies outside the chunks."""
    if inv.loose_messages or not inv.chunks:
        return False
    regen = _regenerate_last(inv)
    return all(c.indexed for c in (inv.chunks[:-1] if regen else inv.chunks))


def _lost_text(inv: FileInventory) -> str:
    lost = inv.lost
    if lost is None:
        return "nothing lost but the summary and footer"
    span = ""
    if lost.start is not None and lost.end is not None:
        span = (f", log times {lost.start} – {lost.end} ns "
                f"({(lost.end - lost.start) * 1e-9:.3f} s of messages)")
    return f"lost: {lost.what}{span}"


def repair_file(inv: FileInventory) -> None:
    """Make the file of ``inv`` (a :func:`~fblin_ros.bag.inventory.scan_file` of a file without
    footer) complete in place: cut after its last complete record, rewrite the last chunk's
    message index when it is incomplete, append DataEnd, a summary and the footer."""
    from mcap.data_stream import RecordBuilder
    from mcap.opcode import Opcode
    from mcap.records import (Channel, ChunkIndex, DataEnd, Footer, Header, MessageIndex,
                              Schema, Statistics, SummaryOffset)

    if inv.complete:
        return
    if inv.source != "scan":
        inv = scan_file(inv.path)
    cut = _cut_offset(inv)
    indexable = _indexable(inv)
    tail = RecordBuilder()
    if not inv.has_header:  # cut inside the header record: the file starts anew
        from fblin_ros import __version__

        Header(profile="ros2", library=f"fblin_ros {__version__} (reindex)").write(tail)
    if _regenerate_last(inv):
        last: ChunkRecord = inv.chunks[-1]
        last.index_offsets, last.index_counts, last.index_length = {}, {}, 0
        for cid, entries in sorted(inv.last_chunk_index.items()):
            start = tail.count
            MessageIndex(channel_id=cid, records=entries).write(tail)
            last.index_offsets[cid] = cut + start
            last.index_counts[cid] = len(entries)
        last.index_length = tail.count
    DataEnd(data_section_crc=0).write(tail)
    summary_start = cut + tail.count
    summary = RecordBuilder()
    groups = []

    def group(opcode, records) -> None:
        start = summary.count
        for r in records:
            r.write(summary)
        if summary.count > start:
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                        group_length=summary.count - start))

    group(Opcode.SCHEMA, [Schema(id=sid, name=s.name, encoding=s.encoding, data=s.data)
                          for sid, s in sorted(inv.schemas.items())])
    group(Opcode.CHANNEL, [Channel(id=cid, schema_id=ch.schema_id, topic=ch.topic,
                                   message_encoding=ch.message_encoding, metadata=ch.metadata)
                           for cid, ch in sorted(inv.channels.items())])
    group(Opcode.STATISTICS, [Statistics(
        attachment_count=inv.attachments, channel_count=len(inv.channels),
        channel_message_counts=dict(sorted(inv.counts.items())),
        chunk_count=len(inv.chunks), message_count=inv.message_count,
        message_end_time=inv.end or 0, message_start_time=inv.start or 0,
        metadata_count=inv.metadata_records, schema_count=len(inv.schemas))])
    if indexable:
        group(Opcode.CHUNK_INDEX, [ChunkIndex(
            chunk_length=c.length, chunk_start_offset=c.offset,
            compression=c.compression, compressed_size=c.compressed_size,
            message_end_time=c.end, message_index_length=c.index_length,
            message_index_offsets=dict(c.index_offsets), message_start_time=c.start,
            uncompressed_size=c.uncompressed_size) for c in inv.chunks])
    summary_offset_start = summary_start + summary.count
    for g in groups:
        g.write(summary)
    body = summary.end()
    footer = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=0).write(footer)
    footer_bytes = footer.end()
    # the summary CRC covers the summary section and the footer up to summary_crc
    crc = zlib.crc32(body + footer_bytes[:-4])
    footer_bytes = footer_bytes[:-4] + crc.to_bytes(4, "little")
    with open(inv.path, "r+b") as fh:
        fh.truncate(cut)
        fh.seek(cut)
        fh.write(tail.end() + body + footer_bytes + _MAGIC)
        fh.flush()
        os.fsync(fh.fileno())
