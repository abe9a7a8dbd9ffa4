"""Validating a recording (``vsp check``) and describing it (``vsp info``), on the one record reader
(:class:`vsp.recorder.reader.McapReader`).

The reader walks the file from its first byte, record after record, and goes on past damage (the next intact chunk);
this module adds what validation needs on top:

- framing and damage: magic at both ends, every record within the file, a footer; each damaged region located
  (byte offsets) and called TRUNCATED (the file ends inside a record) or CORRUPTED (bytes are wrong);
- CRCs: every chunk's (of its uncompressed records), the data section's (DataEnd), the summary section's (Footer);
- every message decodes with its channel's schema (JSON messages validate against their JSON schema, protobuf
  messages parse with their descriptor set);
- per topic, log times never go back and sequence numbers have no gaps (vsp numbers each topic from 0);
- counts: the summary section's statistics and chunk indexes against what the data section holds; for vsp
  recordings, every per-frame topic holds one message per processed frame, as the run summary says.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import jsonschema
from mcap.records import Message, Schema, Statistics
from mcap_protobuf.decoder import DecoderFactory

from vsp.layout import foxglove, topics
from vsp.recorder.reader import MAGIC, McapReader

log = logging.getLogger(__name__)

__all__ = ["MAGIC", "ChannelInfo", "McapReport", "describe", "scan", "vsp_schemas"]

_MAX_PROBLEMS_PER_KIND = 10
#: Metadata record ``vsp recover`` writes into what it recovered: the gaps the damage left are expected there.
RECOVERED = "vsp_recovered"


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
    corrupted: bool = False
    lost_messages: int | None = None
    recovered: dict[str, str] | None = None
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


def scan(path: str | Path, decode: bool = True) -> McapReport:
    """Walk ``path`` and report what it holds and what is wrong with it.

    Parameters
    ----------
    decode:
        Decode every message with its schema (``vsp check``); False only counts (``vsp info``).
    """
    with McapReader(path) as reader:
        report = McapReport(path=str(path), size_bytes=reader.size)
        if reader.size == 0:
            report.is_mcap = False
            report.problem("framing", "the file is empty")
            return report
        if not reader.is_mcap:
            report.is_mcap = False
            report.problem("framing", "not an MCAP file: the first 8 bytes are not the MCAP magic")
            return report
        _Messages(reader, report, decode).walk()
        _check_damage(reader, report)
        _check_summary(reader, report)
    _check_vsp_counts(report)
    return report


class _Messages:
    """Per-message checks: channels, times, sequences, decoding."""

    def __init__(self, reader: McapReader, report: McapReport, decode: bool) -> None:
        self.reader = reader
        self.r = report
        self.decode = decode
        self.decoders = _Decoders()
        self.damage_seen: dict[int, int] = {}  # channel -> damaged regions found before its last message
        self.gaps: list[str] = []  # sequence gaps (expected in a recovered file)

    def walk(self) -> None:
        reader, r = self.reader, self.r
        for schema, channel, msg in reader.messages():
            ch = r.channels.get(channel.id)
            if ch is None:
                ch = r.channels[channel.id] = _info(channel.id, channel.topic, channel.message_encoding, schema)
            r.library, r.profile = reader.library, reader.profile
            self.message(ch, schema, msg)
        r.library, r.profile = reader.library, reader.profile
        for cid, channel in reader.channels.items():  # declared, but no message read
            if cid not in r.channels:
                schema = reader.schemas.get(channel.schema_id)
                r.channels[cid] = _info(cid, channel.topic, channel.message_encoding, schema)
        r.schemas = dict(reader.schemas)
        r.metadata = dict(reader.metadata)
        r.chunks = len(reader.chunks)
        r.compressions = {c.compression or "none" for c in reader.chunks}
        r.readable_bytes = reader.bytes_read
        r.finished = reader.finished
        r.recovered = r.metadata.get(RECOVERED)
        if r.recovered is None:
            for text in self.gaps:
                r.problem("sequence", text)

    def message(self, ch: ChannelInfo, schema: Schema | None, msg: Message) -> None:
        r = self.r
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
        damaged = len(self.reader.damages)
        after_damage = self.damage_seen.get(ch.id, 0) != damaged  # the gap is the damage's, already reported
        self.damage_seen[ch.id] = damaged
        if r.library.startswith("vsp") and not after_damage:
            expected = 0 if ch.last_sequence is None else ch.last_sequence + 1
            if msg.sequence != expected:
                self.gaps.append(
                    f"{ch.topic}: sequence {msg.sequence} where {expected} was due "
                    f"({msg.sequence - expected:+d} messages)"
                )
        ch.last_sequence = msg.sequence
        if ch.topic in (topics.SCENARIO, topics.SUMMARY) or self.decode:
            try:
                decoded = self.decoders.get(schema, ch.message_encoding)(msg.data)
            except Exception as e:  # noqa: BLE001  (JSON, jsonschema and protobuf errors alike)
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


def _info(cid: int, topic: str, encoding: str, schema: Schema | None) -> ChannelInfo:
    return ChannelInfo(
        cid, topic, encoding, schema.name if schema else "", schema.encoding if schema else "",
        schema.id if schema else 0,
    )


def _check_damage(reader: McapReader, r: McapReport) -> None:
    """The damaged regions and the notes of the reading, as problems."""
    for d in reader.damages:
        if d.kind == "truncated":
            r.truncated = True
            r.truncated_at = d.offset
            readable = f"{r.messages} messages readable"
            if r.start_ns is not None and r.end_ns is not None:
                readable += f" (log time {r.start_ns * 1e-9:.3f} .. {r.end_ns * 1e-9:.3f} s)"
            r.problem("framing", f"truncated: {d.reason}; {readable} before byte {d.offset} of {reader.size}")
        else:
            r.corrupted = True
            r.problem("crc" if "CRC" in d.reason else "framing", f"corrupted: {d.reason}")
    for kind, text in reader.notes:
        r.problem(kind, text)
    r.lost_messages = reader.lost_messages() if reader.damages else 0
    if reader.damages and r.lost_messages:
        r.problem("lost", f"{r.lost_messages} messages lost in the damaged part(s) (the summary's statistics)")


def _check_summary(reader: McapReader, r: McapReport) -> None:
    """The summary section (statistics, chunk indexes, copies of schemas and channels) against the data."""
    s = reader.summary
    if s is None or s.footer is None:
        return
    r.statistics = s.statistics
    for sid, schema in s.schemas.items():
        known = reader.schemas.get(sid)
        if known is not None and (known.name, known.data) != (schema.name, schema.data):
            r.problem("summary", f"schema {sid}: the summary's copy differs from the data section's")
    for cid, ch in s.channels.items():
        known_ch = reader.channels.get(cid)
        if known_ch is not None and known_ch.topic != ch.topic:
            r.problem("summary", f"channel {cid}: the summary names it {ch.topic}, the data {known_ch.topic}")
    if reader.damages:
        return  # the counts below differ by what the damage lost, reported already
    stats: Statistics | None = s.statistics
    if stats is not None:
        if stats.message_count != r.messages:
            r.problem("count", f"the statistics say {stats.message_count} messages, the file holds {r.messages}")
        for cid, n in stats.channel_message_counts.items():
            info = r.channels.get(cid)
            held = info.count if info else 0
            if n != held:
                r.problem("count", f"{info.topic if info else f'channel {cid}'}: the statistics say {n} messages, "
                          f"the file holds {held}")
        if stats.chunk_count != r.chunks:
            r.problem("count", f"the statistics say {stats.chunk_count} chunks, the file holds {r.chunks}")
        if stats.channel_count != len(r.channels):
            r.problem("count", f"the statistics say {stats.channel_count} channels, the file has {len(r.channels)}")
        if r.messages and (stats.message_start_time, stats.message_end_time) != (r.start_ns, r.end_ns):
            r.problem("count", "the statistics' time range differs from the messages'")
    chunks = {c.offset: c for c in reader.chunks}
    for index in s.chunk_indexes:
        chunk = chunks.get(index.chunk_start_offset)
        if chunk is None:
            r.problem("index", f"a chunk index points to byte {index.chunk_start_offset}, where no chunk starts")
        elif (index.message_start_time, index.message_end_time) != (chunk.start_ns, chunk.end_ns):
            r.problem("index", f"the chunk index of byte {index.chunk_start_offset} has another time range")
    if s.chunk_indexes and len(s.chunk_indexes) != r.chunks:
        r.problem("index", f"{len(s.chunk_indexes)} chunk indexes for {r.chunks} chunks")


def vsp_schemas() -> dict[str, tuple[str, str, str]]:
    """Topic -> (schema name, schema encoding, message encoding) of what vsp's recorder writes."""
    out = {t: (name, "jsonschema", "json") for t, name in topics.JSON_SCHEMA_OF.items()}
    out.update({t: (cls.DESCRIPTOR.full_name, "protobuf", "protobuf") for t, cls in foxglove.PROTO_CLASSES.items()})
    return out


def _check_vsp_counts(r: McapReport) -> None:
    """A vsp recording: one scenario, one summary, one message per processed frame on every per-frame topic."""
    if not r.library.startswith("vsp"):
        return
    expected = vsp_schemas()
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
    counts = {t: (info.count if (info := r.topic(t)) else None) for t in topics.PER_FRAME}
    present = {t: n for t, n in counts.items() if n is not None}
    if r.recovered is not None:  # recovered from a damaged file: frames are missing, as its metadata says
        return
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
