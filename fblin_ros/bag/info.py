"""``fblin bag info BAG``: what a bag holds, as ``ros2 bag info`` prints it — files, size,
duration, start and end, compression, and per topic its type, message count, serialization format
and offered QoS.

The figures come from the MCAP files themselves (their summaries, or a walk over the records of
a file cut off: :mod:`fblin_ros.bag.inventory`), not from metadata.yaml alone; where metadata.yaml
disagrees with the files, or a file is cut off, a note says so and names ``fblin bag reindex``.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fblin_ros.bag.inventory import FileInventory, file_inventory
from fblin_ros.bag.reader import find_mcap


@dataclass
class TopicRow:
    """One topic: ``name``, ``type``, ``count``, ``serialization_format``, ``qos`` (the offered
    profiles), ``type_hash``."""

    name: str
    type: str
    count: int
    serialization_format: str
    qos: list[dict[str, Any]] = field(default_factory=list)
    type_hash: str = ""


@dataclass
class BagInfo:
    """The summary of a bag: its ``files`` (inventories, in reading order), ``topics``, the log
    times of the first and last message [ns], ``metadata`` (metadata.yaml or None) and ``notes``
    (files cut off, metadata.yaml disagreeing with the files)."""

    path: Path
    files: list[FileInventory]
    topics: list[TopicRow]
    start: int | None
    end: int | None
    metadata: dict | None
    notes: list[str] = field(default_factory=list)

    @property
    def size(self) -> int:
        return sum(f.size for f in self.files)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def duration(self) -> float:
        """First to last log time [s] (0 without messages)."""
        return 0.0 if self.start is None else (self.end - self.start) * 1e-9

    def to_dict(self) -> dict[str, Any]:
        return {
            "bag": str(self.path), "storage": "mcap",
            "ros_distro": (self.metadata or {}).get("ros_distro"),
            "files": [{"path": f.path.name, "size": f.size, "messages": f.message_count,
                       "start_ns": f.start, "end_ns": f.end, "complete": f.complete,
                       "error": f.error, "readable_bytes": f.readable_end,
                       "chunk_compression": sorted(f.compression)} for f in self.files],
            "size": self.size, "messages": self.message_count, "duration_s": self.duration,
            "start_ns": self.start, "end_ns": self.end,
            "compression": self.compression(),
            "topics": [vars(t) for t in self.topics], "notes": self.notes,
        }

    def compression(self) -> str:
        chunks = sorted(set().union(*(f.compression for f in self.files))) or ["none"]
        text = f"{'/'.join(chunks)} chunks"
        meta = self.metadata or {}
        if meta.get("compression_mode"):
            text += f", rosbag2 {meta['compression_mode']} compression " \
                    f"{meta.get('compression_format', '')}"
        return text

    def text(self) -> str:
        """The ``ros2 bag info`` layout."""
        lines = [_kv("Files", ", ".join(f.path.name for f in self.files) if len(self.files) < 4
                     else f"{self.files[0].path.name} … {self.files[-1].path.name} "
                     f"({len(self.files)} files)"),
                 _kv("Bag size", _size(self.size)),
                 _kv("Storage id", "mcap"),
                 _kv("ROS Distro", (self.metadata or {}).get("ros_distro") or "—"),
                 _kv("Duration", f"{self.duration:.9f}s"),
                 _kv("Start", _stamp(self.start)),
                 _kv("End", _stamp(self.end)),
                 _kv("Messages", str(self.message_count)),
                 _kv("Compression", self.compression())]
        width = max((len(t.name) for t in self.topics), default=0)
        rows = []
        for t in self.topics:
            rows.append(f"Topic: {t.name:<{width}} | Type: {t.type} | Count: {t.count} | "
                        f"Serialization Format: {t.serialization_format} | "
                        f"QoS: {_qos_text(t.qos)}")
        lines.append(_kv("Topic information", rows[0] if rows else ""))
        lines += [" " * 19 + r for r in rows[1:]]
        if len(self.files) > 1:
            lines.append("Files:")
            for f in self.files:
                lines.append(f"  {f.path.name}: {_size(f.size)}, {f.message_count} messages"
                             + ("" if f.complete else f", CUT OFF at byte {f.readable_end}"))
        lines += [f"- {n}" for n in self.notes]
        return "\n".join(lines) + "\n"


def _kv(key: str, value: str) -> str:
    return f"{key + ':':<19}{value}"


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "—"
    sec, nsec = divmod(ns, 1_000_000_000)
    local = time.strftime("%b %d %Y %H:%M:%S", time.localtime(sec))
    return f"{local}.{nsec:09d} ({sec}.{nsec:09d})"


def _qos_text(profiles: list[dict[str, Any]]) -> str:
    if not profiles:
        return "—"
    parts = []
    for p in profiles:
        history = p.get("history", "?")
        depth = f" {p['depth']}" if history in ("keep_last", 1) and "depth" in p else ""
        parts.append(f"{p.get('reliability', '?')}, {p.get('durability', '?')}, "
                     f"{history}{depth}")
    counts: dict[str, int] = {}
    for part in parts:
        counts[part] = counts.get(part, 0) + 1
    return "; ".join(f"{k} (×{n})" if n > 1 else k for k, n in counts.items())


def bag_info(path: str | os.PathLike) -> BagInfo:
    """The :class:`BagInfo` of a bag directory or a bare ``.mcap``."""
    path = Path(path)
    paths, meta = find_mcap(path)
    files = [file_inventory(p) for p in paths]
    topics: dict[str, TopicRow] = {}
    declared = {}
    for entry in (meta or {}).get("topics_with_message_count", []) or []:
        tm = entry.get("topic_metadata", {})
        declared[tm.get("name")] = (tm, int(entry.get("message_count", 0)))
    for inv in files:
        for cid, ch in inv.channels.items():
            n = inv.counts.get(cid, 0)
            row = topics.get(ch.topic)
            if row is None:
                fmt = ch.message_encoding
                tm = declared.get(ch.topic, ({}, 0))[0]
                if fmt == "cdr" and tm.get("serialization_format", "cdr") != "cdr":
                    fmt = tm["serialization_format"]  # metadata.yaml's, as rosbag2 reads it
                topics[ch.topic] = TopicRow(ch.topic, ch.type, n, fmt, ch.qos,
                                            ch.metadata.get("topic_type_hash", ""))
            else:
                row.count += n
    starts = [f.start for f in files if f.start is not None]
    ends = [f.end for f in files if f.end is not None]
    info = BagInfo(path, files, sorted(topics.values(), key=lambda t: t.name),
                   min(starts) if starts else None, max(ends) if ends else None, meta)
    for f in files:
        if not f.complete:
            what = f"; {f.lost.what}" if f.lost else ""
            info.notes.append(f"{f.path.name} is cut off: {f.message_count} messages readable "
                              f"up to byte {f.readable_end} of {f.size} ({f.error}{what}); "
                              "fblin bag reindex repairs it")
    if path.is_dir() and meta is None:
        info.notes.append("no metadata.yaml: figures from the MCAP files (fblin bag reindex "
                          "writes one)")
    if meta is not None:
        said = int(meta.get("message_count", 0))
        if said != info.message_count:
            info.notes.append(f"metadata.yaml counts {said} messages, the files hold "
                              f"{info.message_count}: fblin bag reindex rewrites it")
        for name, (_tm, n) in declared.items():
            row = topics.get(name)
            if row is None:
                info.notes.append(f"metadata.yaml lists {name} ({n} messages), no file has it")
            elif row.count != n and said == info.message_count:
                info.notes.append(f"{name}: metadata.yaml counts {n}, the files {row.count}")
    return info
