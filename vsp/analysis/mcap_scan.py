"""A lean linear pass over an MCAP file's records (MCAP spec, https://mcap.dev/spec), for reading recordings fast
and reading damaged ones as far as they are intact.

mcap's own :class:`~mcap.stream_reader.StreamReader` parses every record field by field through small reads (and
copies every message, images included); a 1,000-frame recording then spends most of its reading time in Python
calls. Here the file is memory-mapped, records are located with ``struct.unpack_from``, chunks are decompressed
and CRC-checked whole, and only the messages the caller wants are copied out. The records handed out are mcap's
own dataclasses (:class:`~mcap.records.Schema`, :class:`~mcap.records.Channel`, :class:`~mcap.records.Message`,
:class:`~mcap.records.Metadata`).

Damage is reported, never raised from the middle of the file: :class:`Damage` says whether the file is cut short
(``truncated``) or wrong (``corrupted``), at which byte, and why; everything before it has been handed out.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from mcap.opcode import Opcode
from mcap.records import Channel, Message, Schema

try:  # ISA-L's crc32 is the same CRC-32 as zlib's, about 60x faster: chunk checks cost next to nothing then
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a declared dependency; zlib is the fallback
    from zlib import crc32

MAGIC = b"\x89MCAP0\r\n"

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed CRC
_KNOWN_OPCODES = {int(op) for op in Opcode}


@dataclass
class Damage:
    """Where and why a pass stopped: ``kind`` is ``"truncated"`` or ``"corrupted"``; ``offset`` the byte where the
    damaged record starts."""

    kind: str
    offset: int
    reason: str

    def __str__(self) -> str:
        return f"{self.kind}: {self.reason}"


class _Bad(Exception):
    """A record's content does not parse (inside one record: its offset is the caller's)."""


@dataclass
class ScanState:
    """Filled while scanning.

    Attributes
    ----------
    bytes_read:
        End offset of the last record read intact.
    chunks:
        Chunks read intact.
    data_end:
        True once the DataEnd record was reached (every message of the file has been handed out).
    damage:
        What stopped the pass before the end of the data section (None: nothing).
    warning:
        Damage past the data section, or a data-section CRC mismatch while every chunk passed its own CRC.
    """

    bytes_read: int = 0
    chunks: int = 0
    data_end: bool = False
    damage: Damage | None = None
    warning: str = ""


def _string(buf: Any, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise _Bad("string length runs past the record")
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > end:
        raise _Bad("string runs past the record")
    try:
        return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n
    except UnicodeDecodeError as e:
        raise _Bad(f"string is not UTF-8 ({e})") from None


def _string_map(buf: Any, pos: int, end: int) -> tuple[dict[str, str], int]:
    if pos + 4 > end:
        raise _Bad("map length runs past the record")
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    stop = pos + n
    if stop > end:
        raise _Bad("map runs past the record")
    out: dict[str, str] = {}
    while pos < stop:
        k, pos = _string(buf, pos, stop)
        v, pos = _string(buf, pos, stop)
        out[k] = v
    return out, pos


def _schema(buf: Any, pos: int, end: int) -> Schema:
    if pos + 2 > end:
        raise _Bad("schema record too short")
    (sid,) = _U16.unpack_from(buf, pos)
    name, pos = _string(buf, pos + 2, end)
    encoding, pos = _string(buf, pos, end)
    if pos + 4 > end:
        raise _Bad("schema data length runs past the record")
    (n,) = _U32.unpack_from(buf, pos)
    if pos + 4 + n > end:
        raise _Bad("schema data runs past the record")
    return Schema(id=sid, name=name, encoding=encoding, data=bytes(buf[pos + 4 : pos + 4 + n]))


def _channel(buf: Any, pos: int, end: int) -> Channel:
    if pos + 4 > end:
        raise _Bad("channel record too short")
    cid, sid = struct.unpack_from("<HH", buf, pos)
    topic, pos = _string(buf, pos + 4, end)
    encoding, pos = _string(buf, pos, end)
    metadata, pos = _string_map(buf, pos, end)
    return Channel(id=cid, schema_id=sid, topic=topic, message_encoding=encoding, metadata=metadata)


Wanted = Callable[[Channel], bool]


class _Records:
    """Schema/Channel/Message records of one buffer (the file, or one decompressed chunk)."""

    def __init__(self, schemas: dict[int, Schema], channels: dict[int, Channel], counts: dict[str, int],
                 wanted: Wanted) -> None:
        self.schemas = schemas
        self.channels = channels
        self.counts = counts
        self.wanted = wanted

    def record(self, opcode: int, buf: Any, pos: int, end: int) -> tuple[Schema | None, Channel, Message] | None:
        if opcode == Opcode.MESSAGE:
            if pos + _MESSAGE_HEAD.size > end:
                raise _Bad("message record too short")
            cid, seq, log_time, publish_time = _MESSAGE_HEAD.unpack_from(buf, pos)
            channel = self.channels.get(cid)
            if channel is None:
                raise _Bad(f"message on channel {cid}, which no Channel record declared")
            self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1
            if not self.wanted(channel):
                return None
            data = bytes(buf[pos + _MESSAGE_HEAD.size : end])
            msg = Message(channel_id=cid, sequence=seq, log_time=log_time, publish_time=publish_time, data=data)
            return self.schemas.get(channel.schema_id), channel, msg
        if opcode == Opcode.SCHEMA:
            s = _schema(buf, pos, end)
            self.schemas[s.id] = s
        elif opcode == Opcode.CHANNEL:
            c = _channel(buf, pos, end)
            self.channels[c.id] = c
        return None


def _decompress(compression: str, data: Any, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise _Bad(f"unsupported chunk compression {compression!r}")


def scan(
    path: str,
    state: ScanState,
    counts: dict[str, int],
    wanted: Wanted = lambda channel: True,
    metadata: dict[str, dict[str, str]] | None = None,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """Every intact message of the MCAP file at ``path``, in file order, as (schema, channel, message).

    ``counts`` gets the number of messages per topic (all topics, wanted or not); ``metadata`` the Metadata
    records; ``state`` where the pass stopped and why. The caller checks the magic first.
    """
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size == 0:
            state.damage = Damage("truncated", 0, "the file is empty")
            return
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            yield from _scan(mm, size, state, counts, wanted, metadata)


def _scan(
    mm: mmap.mmap,
    size: int,
    state: ScanState,
    counts: dict[str, int],
    wanted: Wanted,
    metadata: dict[str, dict[str, str]] | None,
) -> Iterator[tuple[Schema | None, Channel, Message]]:
    records = _Records({}, {}, counts, wanted)
    pos = len(MAGIC)
    state.bytes_read = pos
    crc = crc32(mm[:pos])
    while True:
        if pos >= size:
            state.damage = Damage("truncated", pos, f"the file ends at byte {size}, before the end of its data section")
            return
        if pos + _RECORD_HEAD.size > size:
            state.damage = Damage("truncated", pos, f"the file ends inside the record that starts at byte {pos}")
            return
        opcode, length = _RECORD_HEAD.unpack_from(mm, pos)
        body, end = pos + _RECORD_HEAD.size, pos + _RECORD_HEAD.size + length
        if opcode not in _KNOWN_OPCODES and opcode < 0x80:
            state.damage = Damage("corrupted", pos, f"unknown record opcode 0x{opcode:02x} at byte {pos}")
            return
        if end > size:
            name = Opcode(opcode).name if opcode in _KNOWN_OPCODES else f"0x{opcode:02x}"
            if length > 4 * 2**30:  # no vsp record comes near this: the length field is garbage
                state.damage = Damage("corrupted", pos, f"the {name} record at byte {pos} claims {length} bytes")
            else:
                state.damage = Damage(
                    "truncated", pos,
                    f"the {name} record at byte {pos} holds {length} bytes, but the file ends "
                    f"{size - body} bytes after its header",
                )
            return
        try:
            if opcode == Opcode.CHUNK:
                if body + _CHUNK_HEAD.size > end:
                    raise _Bad("chunk record too short")
                _, _, usize, ucrc = _CHUNK_HEAD.unpack_from(mm, body)
                compression, p = _string(mm, body + _CHUNK_HEAD.size, end)
                if p + 8 > end:
                    raise _Bad("chunk records length runs past the record")
                (n,) = _U64.unpack_from(mm, p)
                if p + 8 + n > end:
                    raise _Bad("chunk records run past the record")
                with memoryview(mm) as view, view[p + 8 : p + 8 + n] as compressed:
                    try:
                        raw = _decompress(compression, compressed, usize)
                    except _Bad:
                        raise
                    except Exception as e:  # noqa: BLE001  (zstd/lz4 errors have no common base class)
                        raise _Bad(f"chunk does not decompress ({type(e).__name__}: {e})") from None
                if len(raw) != usize:
                    raise _Bad(f"chunk decompresses to {len(raw)} bytes, its header says {usize}")
                if ucrc != 0 and crc32(raw) != ucrc:
                    raise _Bad("chunk CRC mismatch (its content is damaged)")
                out = []
                q = 0
                while q < len(raw):
                    if q + _RECORD_HEAD.size > len(raw):
                        raise _Bad("a record inside the chunk is cut")
                    op, ln = _RECORD_HEAD.unpack_from(raw, q)
                    qb, qe = q + _RECORD_HEAD.size, q + _RECORD_HEAD.size + ln
                    if qe > len(raw):
                        raise _Bad("a record inside the chunk runs past it")
                    m = records.record(op, raw, qb, qe)
                    if m is not None:
                        out.append(m)
                    q = qe
                state.chunks += 1
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                m = records.record(opcode, mm, body, end)
                out = [m] if m is not None else []
            elif opcode == Opcode.METADATA:
                name, p = _string(mm, body, end)
                values, _ = _string_map(mm, p, end)
                if metadata is not None:
                    metadata[name] = values
                out = []
            elif opcode == Opcode.DATA_END:
                (expected,) = _U32.unpack_from(mm, body) if body + 4 <= end else (0,)
                state.data_end = True
                state.bytes_read = end
                if expected != 0 and expected != crc:
                    state.warning = (
                        "the data section's CRC does not match, but every chunk passed its own CRC: no message is "
                        "damaged (the damage is in a record outside the chunks: header, metadata or an index)"
                    )
                _check_tail(mm, end, size, state)
                return
            else:
                out = []  # Header, MessageIndex, ChunkIndex, attachments, statistics...: not needed to read
        except _Bad as e:
            state.damage = Damage("corrupted", pos, f"{Opcode(opcode).name} record at byte {pos}: {e}")
            return
        with memoryview(mm) as view, view[pos:end] as part:
            crc = crc32(part, crc)
        pos = end
        state.bytes_read = end
        yield from out


def _check_tail(mm: mmap.mmap, pos: int, size: int, state: ScanState) -> None:
    """The summary section and footer: only an index of what was read; damage there loses no message."""
    while pos < size:
        if pos + _RECORD_HEAD.size > size:
            break
        opcode, length = _RECORD_HEAD.unpack_from(mm, pos)
        end = pos + _RECORD_HEAD.size + length
        if end > size or (opcode not in _KNOWN_OPCODES and opcode < 0x80):
            break
        if opcode == Opcode.FOOTER:
            if mm[end : end + len(MAGIC)] != MAGIC:
                break
            return
        pos = end
    msg = f"the summary section (an index, no messages) is damaged or cut at byte {pos}"
    state.warning = f"{state.warning}; {msg}" if state.warning else msg
