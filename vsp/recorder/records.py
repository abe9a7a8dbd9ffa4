"""MCAP records at the byte level (MCAP spec, https://mcap.dev/spec): framing constants, the parsers of the records
vsp reads, chunk decompression, and what a reading found (:class:`Damage`, :class:`ChunkInfo`,
:class:`SummarySection`). The walk over a file is :mod:`vsp.recorder.reader`'s.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, ChunkIndex, Footer, Message, Schema, Statistics

try:  # ISA-L's crc32 is the same CRC-32 as zlib's, about 60x faster: chunk checks cost next to nothing then
    from isal.isal_zlib import crc32
except ImportError:  # pragma: no cover - isal is a declared dependency; zlib is the fallback
    from zlib import crc32

__all__ = ["crc32"]

MAGIC = b"\x89MCAP0\r\n"

U16 = struct.Struct("<H")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")
RECORD_HEAD = struct.Struct("<BQ")  # opcode, record length
MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
CHUNK_HEAD = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed CRC
FOOTER_SIZE = 1 + 8 + 20  # opcode, length, summary start, summary offset start, summary CRC
DATA_END_SIZE = 1 + 8 + 4
KNOWN_OPCODES = {int(op) for op in Opcode}
COMPRESSIONS = ("", "zstd", "lz4")
#: No record vsp writes comes near this: a longer length field is garbage, not a cut file.
MAX_PLAUSIBLE_RECORD = 4 << 30

Wanted = Callable[[Channel], bool]
Item = tuple[Schema | None, Channel, Message]


def opcode_name(opcode: int) -> str:
    return Opcode(opcode).name if opcode in KNOWN_OPCODES else f"0x{opcode:02x}"


@dataclass
class Damage:
    """One damaged region: ``kind`` is ``"truncated"`` or ``"corrupted"``; ``offset`` the byte where the damaged
    record starts; ``resumed_at`` where reading went on (None: it could not, the rest of the file is lost)."""

    kind: str
    offset: int
    reason: str
    resumed_at: int | None = None

    def __str__(self) -> str:
        return f"{self.kind}: {self.reason}"


@dataclass
class ChunkInfo:
    """A chunk read intact."""

    offset: int
    start_ns: int
    end_ns: int
    compression: str
    messages: int = 0


@dataclass
class SummarySection:
    """What the summary section (after DataEnd) holds, and whether its CRC holds."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    statistics: Statistics | None = None
    footer: Footer | None = None
    footer_offset: int | None = None
    crc_ok: bool | None = None  # None: no CRC stored


class BadRecord(Exception):
    """A record's content does not parse (inside one record: its offset is the caller's)."""


def read_string(buf: Any, pos: int, end: int) -> tuple[str, int]:
    if pos + 4 > end:
        raise BadRecord("string length runs past the record")
    (n,) = U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > end:
        raise BadRecord("string runs past the record")
    try:
        return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n
    except UnicodeDecodeError as e:
        raise BadRecord(f"string is not UTF-8 ({e})") from None


def read_string_map(buf: Any, pos: int, end: int) -> tuple[dict[str, str], int]:
    if pos + 4 > end:
        raise BadRecord("map length runs past the record")
    (n,) = U32.unpack_from(buf, pos)
    pos += 4
    stop = pos + n
    if stop > end:
        raise BadRecord("map runs past the record")
    out: dict[str, str] = {}
    while pos < stop:
        k, pos = read_string(buf, pos, stop)
        v, pos = read_string(buf, pos, stop)
        out[k] = v
    return out, pos


def parse_schema(buf: Any, pos: int, end: int) -> Schema:
    if pos + 2 > end:
        raise BadRecord("schema record too short")
    (sid,) = U16.unpack_from(buf, pos)
    name, pos = read_string(buf, pos + 2, end)
    encoding, pos = read_string(buf, pos, end)
    if pos + 4 > end:
        raise BadRecord("schema data length runs past the record")
    (n,) = U32.unpack_from(buf, pos)
    if pos + 4 + n > end:
        raise BadRecord("schema data runs past the record")
    return Schema(id=sid, name=name, encoding=encoding, data=bytes(buf[pos + 4 : pos + 4 + n]))


def parse_channel(buf: Any, pos: int, end: int) -> Channel:
    if pos + 4 > end:
        raise BadRecord("channel record too short")
    cid, sid = struct.unpack_from("<HH", buf, pos)
    topic, pos = read_string(buf, pos + 4, end)
    encoding, pos = read_string(buf, pos, end)
    metadata, pos = read_string_map(buf, pos, end)
    return Channel(id=cid, schema_id=sid, topic=topic, message_encoding=encoding, metadata=metadata)


def parse_mcap(cls: Any, buf: Any, pos: int, end: int) -> Any:
    """A rare record (footer, statistics, chunk index) through mcap's own parser."""
    try:
        return cls.read(ReadDataStream(io.BytesIO(bytes(buf[pos:end]))))
    except Exception as e:  # noqa: BLE001  (mcap raises struct.error, EndOfFile, UnicodeDecodeError...)
        raise BadRecord(f"does not parse ({type(e).__name__}: {e})") from None


def decompress(compression: str, data: Any, size: int) -> bytes:
    """A chunk's records, decompressed (``size``: what its header says)."""
    if compression == "":
        return bytes(data)
    try:
        if compression == "zstd":
            import zstandard

            return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
        if compression == "lz4":
            import lz4.frame

            return lz4.frame.decompress(data)
    except Exception as e:  # noqa: BLE001  (zstd/lz4 errors have no common base class)
        raise BadRecord(f"chunk does not decompress ({compression}: {type(e).__name__}: {e})") from None
    raise BadRecord(f"unsupported chunk compression {compression!r}")



def summary_entry(opcode: int, mm: Any, body: int, end: int, s: SummarySection) -> bool:
    """A summary-section record that indexes the data (schema, channel, chunk index, statistics) into ``s``."""
    if opcode == Opcode.SCHEMA:
        schema = parse_schema(mm, body, end)
        s.schemas[schema.id] = schema
    elif opcode == Opcode.CHANNEL:
        ch = parse_channel(mm, body, end)
        s.channels[ch.id] = ch
    elif opcode == Opcode.CHUNK_INDEX:
        s.chunk_indexes.append(parse_mcap(ChunkIndex, mm, body, end))
    elif opcode == Opcode.STATISTICS:
        s.statistics = parse_mcap(Statistics, mm, body, end)
    else:
        return False
    return True
