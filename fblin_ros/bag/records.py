"""A lean MCAP record walker: the messages of one ``.mcap`` file in file order, chunks expanded.

Each record's declared length is checked against the bytes present before it is parsed, and each
chunk whole (size, CRC when present) before it is walked, so a file cut off mid-write is read up
to its last complete chunk and the :class:`~fblin_ros.bag.reader.ReadReport` says where it ended.
A few ``struct`` calls per message: faster than ``mcap``'s readers (:mod:`fblin_ros.bag.reader`).
"""
from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

import zstandard


class BagError(ValueError):
    """The path is not a bag (no metadata.yaml / .mcap, not MCAP, unreadable metadata)."""


_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
SCHEMA, CHANNEL = 1, 2  # the kinds of record on_record is given
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_MSG = struct.Struct("<HIQQ")
_CHUNK = struct.Struct("<QQQI")
LOOSE_BLOCK = 4096  # messages outside chunks handed over at a time (iter_records' timing mode)


def _string(buf, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    return bytes(buf[off:off + n]).decode("utf-8"), off + n


def string_map(buf, off: int) -> tuple[dict[str, str], int]:
    """An MCAP ``Map<string, string>`` at ``buf[off:]`` (uint32 byte length, then key/value
    strings) and the offset after it."""
    (n,) = _U32.unpack_from(buf, off)
    o, end = off + 4, off + 4 + n
    out = {}
    while o < end:
        k, o = _string(buf, o)
        v, o = _string(buf, o)
        out[k] = v
    return out, end


def _parse(op: int, body, off: int, end: int):
    """(kind, fields) of a schema or channel record in ``body[off:end]``: a schema is
    ``(id, name, encoding, data)``, a channel ``(id, schema_id, topic, message_encoding,
    metadata)``."""
    if op == _OP_CHANNEL:
        (cid,) = _U16.unpack_from(body, off)
        (sid,) = _U16.unpack_from(body, off + 2)
        topic, o = _string(body, off + 4)
        encoding, o = _string(body, o)
        meta, _ = string_map(body, o)
        return CHANNEL, (cid, sid, topic, encoding, meta)
    if op == _OP_SCHEMA:
        (sid,) = _U16.unpack_from(body, off)
        name, o = _string(body, off + 2)
        encoding, o = _string(body, o)
        (n,) = _U32.unpack_from(body, o)
        if o + 4 + n > end:
            raise BagError(f"schema {name!r} overruns its record")
        return SCHEMA, (sid, name, encoding, bytes(body[o + 4:o + 4 + n]))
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


def open_chunk(body, offset: int) -> tuple[int, int, str, int, bytes]:
    """``(message_start_time, message_end_time, compression, compressed_size, records)`` of
    the chunk record ``body`` (at byte ``offset``), its records decompressed and checked against
    the declared size and CRC (:class:`BagError` when they differ)."""
    start, end, size, crc = _CHUNK.unpack_from(body, 0)
    compression, o = _string(body, 28)
    (n,) = _U64.unpack_from(body, o)
    data = _decompress(compression, body[o + 8:o + 8 + n], size)
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise BagError(f"chunk at byte {offset} fails its size/CRC check")
    return start, end, compression, n, data


def iter_records(path: Path, report, on_record,
                 with_data: Collection[int] | dict[int, Any] | None = None,
                 timing: dict[int, Callable[[int], None]] | None = None,
                 on_chunk: Callable[[], None] | None = None
                 ) -> Iterator[tuple[Any, int, int, bytes | None]]:
    """``(channel_id, log_time, publish_time, data)`` of every message of an MCAP file, in file
    order (chunks expanded); schema and channel records go to ``on_record(kind, fields)`` as they
    are met. ``data`` is None for channels not in ``with_data`` (all channels when None).

    With ``timing`` (channel id → a callable taking the log time [ns]), every message's log time
    goes to its channel's callable (channels without one are skipped), only the messages of
    ``with_data`` — then a dict channel id → key — are yielded, with the key in place of the
    channel id, and ``on_chunk()`` is called after each chunk (and every :data:`LOOSE_BLOCK`
    messages outside chunks).

    Stops at the footer (``report.complete``, ``report`` a
    :class:`~fblin_ros.bag.reader.ReadReport`) or at the first record that is cut off or corrupt
    (``report.error``, ``report.offset`` = end of the last good record); a chunk is checked
    whole (length, size, CRC when present) before any of its messages is yielded.
    """
    msg_unpack = _MSG.unpack_from
    rec_unpack = _REC.unpack_from
    loose = 0  # messages outside chunks since the last on_chunk()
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
                    data = open_chunk(body, offset)[-1]
                    size = len(data)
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
                            if timing is None:
                                yield cid, t, pt, (bytes(view[pos + 22:end]) if with_data is None
                                                   or cid in with_data else None)
                            else:
                                add = timing.get(cid)
                                if add is not None:
                                    add(t)
                                    key = with_data.get(cid)
                                    if key is not None:
                                        yield key, t, pt, bytes(view[pos + 22:end])
                        elif iop == _OP_SCHEMA or iop == _OP_CHANNEL:
                            on_record(*_parse(iop, view, pos, end))
                        pos = end
                    if on_chunk is not None:
                        on_chunk()
                elif op == _OP_MESSAGE:
                    cid, _seq, t, pt = msg_unpack(body, 0)
                    if timing is None:
                        yield cid, t, pt, (body[22:] if with_data is None or cid in with_data
                                           else None)
                    else:
                        add = timing.get(cid)
                        if add is not None:
                            add(t)
                            key = with_data.get(cid)
                            if key is not None:
                                yield key, t, pt, body[22:]
                            loose += 1
                            if loose >= LOOSE_BLOCK and on_chunk is not None:
                                on_chunk()
                                loose = 0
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

