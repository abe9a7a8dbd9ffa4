"""Reading a recording back record by record, to describe it (``vsp info``) and to validate it (``vsp check``).

The file is walked from its first byte, record after record (MCAP: opcode, length, body), so that a truncated or
corrupted file is described up to the damage and the damage is located (byte offset). Checked:

- framing: magic at both ends, every record within the file, a footer;
- CRCs: every chunk's (of its uncompressed records), the data section's (DataEnd), the summary section's (Footer);
- every message decodes with its channel's schema (JSON messages validate against their JSON schema, protobuf
  messages parse with their descriptor set);
- per topic, log times never go back and sequence numbers have no gaps (vsp numbers each topic from 0);
- counts: the summary section's statistics and chunk indexes against what the data section holds; for vsp
  recordings, every per-frame topic holds one message per processed frame, as the run summary says.
"""

from __future__ import annotations

import io
import json
import logging
import mmap
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import jsonschema
import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
    Statistics,
)
from mcap_protobuf.decoder import DecoderFactory

from vsp.recorder import topics

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_OPCODE_NAMES = {
    0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message", 0x06: "Chunk",
    0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment", 0x0A: "AttachmentIndex", 0x0B: "Statistics",
    0x0C: "Metadata", 0x0D: "MetadataIndex", 0x0E: "SummaryOffset", 0x0F: "DataEnd",
}
_MAX_PROBLEMS_PER_KIND = 10


@dataclass
class ChannelInfo:
    """One channel and what the file holds on it."""

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_id: int = 0
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    last_sequence: int | None = None

    @property
    def rate_hz(self) -> float | None:
        """Messages per second between the first and the last one."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class McapReport:
    """What walking a file found.

    Attributes
    ----------
    problems:
        One line per problem found (empty: the file is valid).
    truncated:
        The file ends before its footer (an unfinished recording, or a cut copy).
    finished:
        Footer and closing magic found.
    """

    path: str
    size_bytes: int
    is_mcap: bool = True
    library: str = ""
    profile: str = ""
    finished: bool = False
    truncated: bool = False
    truncated_at: int | None = None
    problems: list[str] = field(default_factory=list)
    channels: dict[int, ChannelInfo] = field(default_factory=dict)
    schemas: dict[int, Schema] = field(default_factory=dict)
    chunks: int = 0
    compressions: set[str] = field(default_factory=set)
    messages: int = 0
    decoded: int = 0
    start_ns: int | None = None
    end_ns: int | None = None
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    statistics: Statistics | None = None
    scenario: dict[str, Any] | None = None
    summary: dict[str, Any] | None = None
    readable_bytes: int = 0
    _kind_counts: dict[str, int] = field(default_factory=dict, repr=False)

    @property
    def ok(self) -> bool:
        return not self.problems

    def problem(self, kind: str, text: str) -> None:
        """Record a problem; beyond a few of one kind only their number is kept."""
        n = self._kind_counts.get(kind, 0) + 1
        self._kind_counts[kind] = n
        if n <= _MAX_PROBLEMS_PER_KIND:
            self.problems.append(text)
        elif n == _MAX_PROBLEMS_PER_KIND + 1:
            self.problems.append(f"(more {kind} problems follow; only their number is reported)")

    def problem_counts(self) -> dict[str, int]:
        return dict(self._kind_counts)

    @property
    def duration_s(self) -> float | None:
        if self.start_ns is None or self.end_ns is None:
            return None
        return (self.end_ns - self.start_ns) * 1e-9

    def topic(self, name: str) -> ChannelInfo | None:
        for c in self.channels.values():
            if c.topic == name:
                return c
        return None


class _Decoders:
    """Per-schema message decoders, built once."""

    def __init__(self) -> None:
        self._protobuf = DecoderFactory()
        self._cache: dict[int, Callable[[bytes], Any]] = {}

    def get(self, schema: Schema | None, message_encoding: str) -> Callable[[bytes], Any]:
        key = -1 if schema is None else schema.id
        cached = self._cache.get(key)
        if cached is not None:
            return cached
        fn: Callable[[bytes], Any]
        if message_encoding == "json":
            if schema is not None and schema.encoding == "jsonschema":
                validator_cls = jsonschema.validators.validator_for(json.loads(schema.data))
                validator = validator_cls(json.loads(schema.data))

                def fn(data: bytes) -> Any:
                    obj = json.loads(data)
                    validator.validate(obj)
                    return obj
            else:
                fn = json.loads
        elif message_encoding == "protobuf":
            if schema is None:
                raise ValueError("protobuf channel without a schema")
            decoder = self._protobuf.decoder_for("protobuf", schema)
            if decoder is None:
                raise ValueError(f"no protobuf decoder for schema {schema.name}")
            fn = decoder
        else:
            fn = bytes  # an encoding vsp does not write: only framing is checked
        self._cache[key] = fn
        return fn


def _parse(opcode: int, body: bytes) -> Any:
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == 0x01:
        return Header.read(stream)
    if opcode == 0x02:
        return Footer.read(stream)
    if opcode == 0x03:
        return Schema.read(stream)
    if opcode == 0x04:
        return Channel.read(stream)
    if opcode == 0x05:
        return Message.read(stream, len(body))
    if opcode == 0x06:
        return Chunk.read(stream)
    if opcode == 0x08:
        return ChunkIndex.read(stream)
    if opcode == 0x0B:
        return Statistics.read(stream)
    if opcode == 0x0C:
        return Metadata.read(stream)
    if opcode == 0x0F:
        return DataEnd.read(stream)
    return None  # index and offset records: framing only


def scan(path: str | Path, decode: bool = True) -> McapReport:
    """Walk ``path`` and report what it holds and what is wrong with it.

    Parameters
    ----------
    decode:
        Decode every message with its schema (``vsp check``); False only counts (``vsp info``).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a directory, not a recording")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    size = path.stat().st_size
    report = McapReport(path=str(path), size_bytes=size)
    if size == 0:
        report.is_mcap = False
        report.problem("framing", "the file is empty")
        return report
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
        _Walker(data, report, decode).walk()
    if report.is_mcap:
        _check_vsp_counts(report)
    return report


class _Walker:
    def __init__(self, data: mmap.mmap, report: McapReport, decode: bool) -> None:
        self.data = data
        self.r = report
        self.decode = decode
        self.decoders = _Decoders()
        self.chunk_offsets: dict[int, Chunk] = {}
        self.data_end_offset: int | None = None
        self.data_end: DataEnd | None = None
        self.footer_offset: int | None = None
        self.summary_chunk_indexes: list[ChunkIndex] = []
        self.in_summary = False
        self.summary_schemas: dict[int, Schema] = {}
        self.summary_channels: dict[int, Channel] = {}

    # -- framing ---------------------------------------------------------------------------------------------------
    def walk(self) -> None:
        data, r = self.data, self.r
        n = len(data)
        if data[:8] != MAGIC:
            r.is_mcap = False
            r.problem("framing", "not an MCAP file: the first 8 bytes are not the MCAP magic")
            return
        pos = 8
        first = True
        while pos < n:
            if n - pos < 9:
                self._truncated(pos, f"the file ends at byte {n} inside a record header (byte {pos})")
                return
            opcode = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            name = _OPCODE_NAMES.get(opcode, f"0x{opcode:02x}")
            body_start = pos + 9
            if length > n - body_start:
                self._truncated(
                    pos,
                    f"the {name} record at byte {pos} needs {length} bytes, the file has {n - body_start} left",
                )
                return
            if 0x10 <= opcode < 0x80 or opcode == 0x00:
                r.problem("framing", f"byte {pos}: unknown record opcode 0x{opcode:02x}: the file is corrupted")
                return
            if first and opcode != 0x01:
                r.problem("framing", "the first record is not a Header")
            first = False
            body = bytes(data[body_start:body_start + length])
            try:
                record = _parse(opcode, body)
            except Exception as e:
                r.problem("framing", f"byte {pos}: malformed {name} record ({type(e).__name__}: {e})")
                record = None
            end = body_start + length
            if record is not None:
                self._record(pos, opcode, record)
            if opcode == 0x02:
                r.readable_bytes = end
                self._finish(end)
                return
            pos = end
            r.readable_bytes = pos
        self._truncated(pos, "no footer: the recording was not finished")

    def _truncated(self, pos: int, why: str) -> None:
        r = self.r
        r.truncated = True
        r.truncated_at = pos
        readable = f"{r.messages} messages readable"
        if r.start_ns is not None and r.end_ns is not None:
            readable += f" (log time {r.start_ns * 1e-9:.3f} .. {r.end_ns * 1e-9:.3f} s)"
        r.problem("framing", f"truncated: {why}; {readable} before byte {pos} of {len(self.data)}")

    def _finish(self, end: int) -> None:
        data, r = self.data, self.r
        if bytes(data[end:end + 8]) != MAGIC:
            r.problem("framing", f"no closing magic after the footer (byte {end})")
        elif end + 8 != len(data):
            r.problem("framing", f"{len(data) - end - 8} bytes after the closing magic")
        else:
            r.finished = True
        self._check_summary()

    # -- records ---------------------------------------------------------------------------------------------------
    def _record(self, pos: int, opcode: int, record: Any) -> None:
        r = self.r
        if isinstance(record, Header):
            r.library, r.profile = record.library, record.profile
        elif isinstance(record, Schema):
            self._schema(record)
        elif isinstance(record, Channel):
            self._channel(record)
        elif isinstance(record, Message):
            if self.in_summary:
                r.problem("framing", f"byte {pos}: a Message after the data section")
            self._message(record, f"byte {pos}")
        elif isinstance(record, Chunk):
            self._chunk(pos, record)
        elif isinstance(record, Metadata):
            r.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, DataEnd):
            self.data_end_offset, self.data_end = pos, record
            self.in_summary = True
            if record.data_section_crc != 0:
                crc = zlib.crc32(self.data[:pos])
                if crc != record.data_section_crc:
                    r.problem(
                        "crc",
                        f"data section CRC mismatch (stored 0x{record.data_section_crc:08x}, computed "
                        f"0x{crc:08x}): bytes before {pos} are corrupted",
                    )
        elif isinstance(record, ChunkIndex):
            self.summary_chunk_indexes.append(record)
        elif isinstance(record, Statistics):
            r.statistics = record
        elif isinstance(record, Footer):
            self.footer_offset = pos
            self.footer = record

    def _schema(self, schema: Schema) -> None:
        known = self.r.schemas.get(schema.id)
        if self.in_summary:
            self.summary_schemas[schema.id] = schema
            if known is not None and (known.name, known.data) != (schema.name, schema.data):
                self.r.problem("summary", f"schema {schema.id}: the summary's copy differs from the data section's")
            return
        self.r.schemas[schema.id] = schema

    def _channel(self, ch: Channel) -> None:
        r = self.r
        if self.in_summary:
            self.summary_channels[ch.id] = ch
            known = r.channels.get(ch.id)
            if known is not None and known.topic != ch.topic:
                r.problem("summary", f"channel {ch.id}: the summary names it {ch.topic}, the data {known.topic}")
            return
        if ch.id in r.channels:
            return
        schema = r.schemas.get(ch.schema_id)
        if ch.schema_id != 0 and schema is None:
            r.problem("schema", f"channel {ch.topic}: schema {ch.schema_id} is not defined before it")
        r.channels[ch.id] = ChannelInfo(
            ch.id, ch.topic, ch.message_encoding, schema.name if schema else "", schema.encoding if schema else "",
            ch.schema_id,
        )

    def _chunk(self, pos: int, chunk: Chunk) -> None:
        r = self.r
        r.chunks += 1
        r.compressions.add(chunk.compression or "none")
        self.chunk_offsets[pos] = chunk
        try:
            if chunk.compression == "zstd":
                raw = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
            elif chunk.compression == "lz4":
                raw = lz4.frame.decompress(chunk.data)
            elif chunk.compression == "":
                raw = chunk.data
            else:
                r.problem("chunk", f"byte {pos}: chunk compression {chunk.compression!r} is not supported")
                return
        except Exception as e:
            r.problem("chunk", f"byte {pos}: the chunk does not decompress ({chunk.compression}: {e}): corrupted")
            return
        if len(raw) != chunk.uncompressed_size:
            r.problem(
                "chunk", f"byte {pos}: the chunk holds {len(raw)} bytes decompressed, its header says "
                f"{chunk.uncompressed_size}: corrupted",
            )
        if chunk.uncompressed_crc != 0:
            crc = zlib.crc32(raw)
            if crc != chunk.uncompressed_crc:
                r.problem(
                    "crc", f"byte {pos}: chunk CRC mismatch (stored 0x{chunk.uncompressed_crc:08x}, computed "
                    f"0x{crc:08x}): the chunk is corrupted",
                )
                return
        i, n = 0, len(raw)
        while i < n:
            if n - i < 9:
                r.problem("chunk", f"byte {pos}: the chunk ends inside a record header")
                return
            opcode = raw[i]
            (length,) = struct.unpack_from("<Q", raw, i + 1)
            if length > n - i - 9:
                r.problem("chunk", f"byte {pos}: a record inside the chunk runs past its end")
                return
            body = raw[i + 9:i + 9 + length]
            where = f"chunk at byte {pos}"
            try:
                record = _parse(opcode, body)
            except Exception as e:
                r.problem("chunk", f"{where}: malformed {_OPCODE_NAMES.get(opcode, hex(opcode))} record ({e})")
                record = None
            if isinstance(record, Schema):
                self._schema(record)
            elif isinstance(record, Channel):
                self._channel(record)
            elif isinstance(record, Message):
                self._message(record, where)
                if not chunk.message_start_time <= record.log_time <= chunk.message_end_time:
                    r.problem("chunk", f"{where}: a message's log time is outside the chunk's time range")
            i += 9 + length

    def _message(self, msg: Message, where: str) -> None:
        r = self.r
        ch = r.channels.get(msg.channel_id)
        if ch is None:
            r.problem("schema", f"{where}: a message on channel {msg.channel_id}, which is not defined before it")
            return
        r.messages += 1
        ch.count += 1
        r.start_ns = msg.log_time if r.start_ns is None else min(r.start_ns, msg.log_time)
        r.end_ns = msg.log_time if r.end_ns is None else max(r.end_ns, msg.log_time)
        if ch.last_ns is not None and msg.log_time < ch.last_ns:
            r.problem(
                "time", f"{ch.topic} message #{ch.count - 1}: log time {msg.log_time} ns is before the previous "
                f"one ({ch.last_ns} ns)",
            )
        if ch.first_ns is None:
            ch.first_ns = msg.log_time
        ch.last_ns = msg.log_time if ch.last_ns is None else max(ch.last_ns, msg.log_time)
        if r.library.startswith("vsp"):
            expected = 0 if ch.last_sequence is None else ch.last_sequence + 1
            if msg.sequence != expected:
                r.problem(
                    "sequence", f"{ch.topic}: sequence {msg.sequence} where {expected} was due "
                    f"({msg.sequence - expected:+d} messages)",
                )
        ch.last_sequence = msg.sequence
        if ch.topic in (topics.SCENARIO, topics.SUMMARY) or self.decode:
            schema = r.schemas.get(ch.schema_id)
            try:
                decoded = self.decoders.get(schema, ch.message_encoding)(msg.data)
            except Exception as e:
                text = str(e).splitlines()[0] if str(e) else type(e).__name__
                r.problem(
                    "decode", f"{ch.topic} message #{ch.count - 1} (log time {msg.log_time} ns) does not decode "
                    f"with schema {ch.schema_name or '(none)'}: {text}",
                )
                return
            r.decoded += 1
            if ch.topic == topics.SCENARIO and isinstance(decoded, dict):
                r.scenario = decoded
            elif ch.topic == topics.SUMMARY and isinstance(decoded, dict):
                r.summary = decoded

    # -- summary section ------------------------------------------------------------------------------------------
    def _check_summary(self) -> None:
        r = self.r
        footer: Footer = self.footer
        assert self.footer_offset is not None
        if footer.summary_crc != 0:
            start = footer.summary_start if footer.summary_start else self.footer_offset
            crc = zlib.crc32(self.data[start:self.footer_offset + 9 + 16])
            if crc != footer.summary_crc:
                r.problem(
                    "crc", f"summary CRC mismatch (stored 0x{footer.summary_crc:08x}, computed 0x{crc:08x}): the "
                    "summary section or the footer is corrupted",
                )
        if self.data_end is None:
            r.problem("framing", "no DataEnd record before the footer")
        stats = r.statistics
        if stats is not None:
            if stats.message_count != r.messages:
                r.problem("count", f"the statistics say {stats.message_count} messages, the file holds {r.messages}")
            for cid, n in stats.channel_message_counts.items():
                ch = r.channels.get(cid)
                held = ch.count if ch else 0
                if n != held:
                    r.problem("count", f"{ch.topic if ch else f'channel {cid}'}: the statistics say {n} messages, "
                              f"the file holds {held}")
            if stats.chunk_count != r.chunks:
                r.problem("count", f"the statistics say {stats.chunk_count} chunks, the file holds {r.chunks}")
            if stats.channel_count != len(r.channels):
                r.problem("count", f"the statistics say {stats.channel_count} channels, the file has {len(r.channels)}")
            if r.messages and (stats.message_start_time, stats.message_end_time) != (r.start_ns, r.end_ns):
                r.problem("count", "the statistics' time range differs from the messages'")
        for index in self.summary_chunk_indexes:
            chunk = self.chunk_offsets.get(index.chunk_start_offset)
            if chunk is None:
                r.problem("index", f"a chunk index points to byte {index.chunk_start_offset}, where no chunk starts")
            elif (index.message_start_time, index.message_end_time) != (chunk.message_start_time,
                                                                        chunk.message_end_time):
                r.problem("index", f"the chunk index of byte {index.chunk_start_offset} has another time range")
        if self.summary_chunk_indexes and len(self.summary_chunk_indexes) != r.chunks:
            r.problem("index", f"{len(self.summary_chunk_indexes)} chunk indexes for {r.chunks} chunks")


def _vsp_schemas() -> dict[str, tuple[str, str, str]]:
    """Topic -> (schema name, schema encoding, message encoding) of what vsp's recorder writes."""
    from vsp.recorder.mcap_recorder import _JSON_TOPICS, _PROTO_TOPICS

    out = {t: (name, "jsonschema", "json") for t, name in _JSON_TOPICS.items()}
    out.update({t: (cls.DESCRIPTOR.full_name, "protobuf", "protobuf") for t, cls in _PROTO_TOPICS.items()})
    return out


def _check_vsp_counts(r: McapReport) -> None:
    """A vsp recording: one scenario, one summary, one message per processed frame on every per-frame topic."""
    if not r.library.startswith("vsp"):
        return
    expected = _vsp_schemas()
    for c in r.channels.values():
        want = expected.get(c.topic)
        if want is not None and (c.schema_name, c.schema_encoding, c.message_encoding) != want:
            r.problem(
                "schema",
                f"{c.topic}: schema {c.schema_name or '(none)'} ({c.schema_encoding or 'no schema encoding'}, "
                f"{c.message_encoding or 'no'} messages), where vsp writes {want[0]} ({want[1]}, {want[2]} messages)",
            )
    scen, summ = r.topic(topics.SCENARIO), r.topic(topics.SUMMARY)
    if scen is None or scen.count != 1:
        r.problem("vsp", f"{topics.SCENARIO}: {0 if scen is None else scen.count} messages, a run writes exactly one")
    if summ is None or summ.count == 0:
        r.problem("vsp", f"no {topics.SUMMARY}: the run did not finish (killed, or the file was cut)")
    elif summ.count != 1:
        r.problem("vsp", f"{topics.SUMMARY}: {summ.count} messages, a run writes exactly one")
    counts = {t: (c.count if (c := r.topic(t)) else None) for t in topics.PER_FRAME}
    present = {t: n for t, n in counts.items() if n is not None}
    if r.summary is not None:
        frames = r.summary.get("frames", r.summary.get("iterations"))
        for t, n in present.items():
            if n != frames:
                r.problem("vsp", f"{t}: {n} messages for {frames} processed frames (the run summary)")
        for t in topics.PER_FRAME:
            if t != topics.IMAGE and t not in present and frames:
                r.problem("vsp", f"no {t} although the run processed {frames} frames")
        image = r.topic(topics.IMAGE)
        if image is None and frames:
            # Ideal-feature runs have no image; any other run must.
            scenario = (r.scenario or {}).get("scenario", {})
            if scenario.get("features", "rendered") == "rendered":
                r.problem("vsp", f"no {topics.IMAGE} although the run processed {frames} rendered frames")
    elif len(set(present.values())) > 1:
        r.problem("vsp", "per-frame topics hold different numbers of messages: "
                  + ", ".join(f"{t} {n}" for t, n in present.items()))


def describe(report: McapReport) -> dict[str, Any]:
    """Plain-data form of a report (``vsp info --json``, ``vsp check --json``)."""
    scenario = (report.scenario or {}).get("scenario")
    return {
        "path": report.path,
        "size_bytes": report.size_bytes,
        "library": report.library,
        "finished": report.finished,
        "truncated": report.truncated,
        "ok": report.ok,
        "problems": list(report.problems),
        "messages": report.messages,
        "chunks": report.chunks,
        "compression": sorted(report.compressions),
        "start_ns": report.start_ns,
        "end_ns": report.end_ns,
        "duration_s": report.duration_s,
        "channels": [
            {
                "topic": c.topic,
                "schema": c.schema_name,
                "encoding": c.message_encoding,
                "messages": c.count,
                "rate_hz": c.rate_hz,
            }
            for c in sorted(report.channels.values(), key=lambda c: c.topic)
        ],
        "metadata": report.metadata,
        "scenario": scenario,
        "summary": report.summary,
    }
