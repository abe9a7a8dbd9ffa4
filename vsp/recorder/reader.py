"""The one MCAP record reader (MCAP spec, https://mcap.dev/spec): every record of a file, CRC-checked, damage-tolerant.

``vsp check``, ``vsp info``, ``vsp recover``, the analysis (``vsp trajectories``) and replay all read through
:class:`McapReader`. The file is memory-mapped and walked from its first byte, record after record (opcode, length,
body); chunks are decompressed and CRC-checked whole, and only the messages the caller wants are copied out. The
records handed out are mcap's own dataclasses (:class:`~mcap.records.Schema`, :class:`~mcap.records.Channel`,
:class:`~mcap.records.Message`).

Damage never stops the reading at the first bad byte. A damaged record is skipped: reading resumes at the next
chunk the summary's chunk index names (when the summary section is intact), else at the next position where a chunk
record parses, decompresses and passes its CRC (a forward scan). Each damaged region is one :class:`Damage`: cut
short (``truncated``: the file ends inside a plausible record and nothing valid follows) or wrong (``corrupted``),
from which byte, to which byte, and why. Problems that lose no message (a data-section CRC mismatch while every
chunk passed its own CRC, a message outside its chunk's time range) are kept as notes.
"""

from __future__ import annotations

import mmap
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.opcode import Opcode
from mcap.records import Channel, Message, Schema

from vsp.recorder.records import (
    CHUNK_HEAD,
    COMPRESSIONS,
    DATA_END_SIZE,
    FOOTER_SIZE,
    KNOWN_OPCODES,
    MAGIC,
    MAX_PLAUSIBLE_RECORD,
    MESSAGE_HEAD,
    RECORD_HEAD,
    U32,
    U64,
    BadRecord,
    ChunkInfo,
    Damage,
    Footer,
    Item,
    SummarySection,
    Wanted,
    crc32,
    decompress,
    opcode_name,
    parse_channel,
    parse_mcap,
    parse_schema,
    read_string,
    read_string_map,
    summary_entry,
)

__all__ = ["MAGIC", "ChunkInfo", "Damage", "McapReader", "SummarySection"]


class McapReader:
    """Reads one MCAP file; use as a context manager, then iterate :meth:`messages` once.

    Attributes (filled while reading)
    ---------------------------------
    size, is_mcap, library, profile:
        File size; whether it starts with the MCAP magic; the Header's fields.
    schemas, channels, metadata:
        What the data section declares (ids as in the file) and its Metadata records.
    counts:
        Messages read, per topic (wanted or not).
    chunks:
        The chunks read intact.
    damages:
        The damaged regions, in file order.
    notes:
        (kind, text) problems that lose no message.
    data_end, finished:
        The DataEnd record was reached; footer and closing magic found where the file ends.
    summary:
        The summary section as read after DataEnd (None if not reached).
    data_crc_ok:
        The data section's CRC (None: not stored, or not checkable after damage).
    bytes_read:
        End of the intact part of the file read without interruption from its start.
    """

    def __init__(self, path: str | Path) -> None:
        p = Path(path)
        if p.is_dir():
            raise IsADirectoryError(f"{p}: is a directory, not a recording")
        if not p.is_file():
            raise FileNotFoundError(f"{p}: no such file")
        self.path = p
        self._file = open(p, "rb")
        self.size = self._file.seek(0, 2)
        self._mm: mmap.mmap | None = None
        if self.size:
            self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        self.is_mcap = self.size >= len(MAGIC) and self._mm is not None and self._mm[: len(MAGIC)] == MAGIC
        self.library = ""
        self.profile = ""
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        self.counts: dict[str, int] = {}
        self.chunks: list[ChunkInfo] = []
        self.damages: list[Damage] = []
        self.notes: list[tuple[str, str]] = []
        self.data_end = False
        self.finished = False
        self.summary: SummarySection | None = None
        self.data_crc_ok: bool | None = None
        self.bytes_read = min(self.size, len(MAGIC))
        self.orphan_messages = 0  # messages on a channel no intact record declares
        self._tail: SummarySection | None = None
        self._tail_read = False
        self._orphan_channels: set[int] = set()
        self._resume_hint: int | None = None  # where a damaged record's content says it ends

    def close(self) -> None:
        if self._mm is not None:
            self._mm.close()
            self._mm = None
        self._file.close()

    def __enter__(self) -> McapReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- what the reading found ----------------------------------------------------------------------------------
    @property
    def damaged(self) -> bool:
        return bool(self.damages)

    @property
    def truncated(self) -> bool:
        return bool(self.damages) and self.damages[-1].kind == "truncated"

    @property
    def messages_read(self) -> int:
        return sum(self.counts.values())

    def index(self) -> SummarySection | None:
        """The summary section found from the end of the file, when its CRC holds (else None)."""
        if not self._tail_read and self._mm is not None:
            self._tail_read = True
            self._tail = self._read_tail(self._mm)
        return self._tail if self._tail is not None and self._tail.crc_ok is not False else None

    def lost_messages(self) -> int | None:
        """Messages the file held that could not be read (from the summary's statistics; None: unknown)."""
        tail = self.index()
        if tail is None or tail.statistics is None:
            return None
        return max(0, tail.statistics.message_count - self.messages_read - self.orphan_messages) + self.orphan_messages

    def lost_chunks(self) -> int | None:
        """Chunks the summary's chunk index names that were not read intact (None: no valid index)."""
        tail = self.index()
        if tail is None or not tail.chunk_indexes:
            return None
        read = {c.offset for c in self.chunks}
        return sum(1 for ci in tail.chunk_indexes if ci.chunk_start_offset not in read)

    # -- the walk ------------------------------------------------------------------------------------------------
    def messages(self, wanted: Wanted | None = None) -> Iterator[Item]:
        """Every intact message of the file, in file order, as (schema, channel, message); ``wanted`` filters
        (unwanted ones are counted, not copied out)."""
        mm = self._mm
        if mm is None or not self.is_mcap:
            return
        accept: Wanted = wanted if wanted is not None else (lambda channel: True)
        size = self.size
        pos = len(MAGIC)
        crc = crc32(mm[:pos])
        contiguous = True
        in_summary = False
        summary = SummarySection()
        while True:
            if pos >= size:
                if not self.data_end:
                    self._damage("truncated", pos, "no footer: the recording was not finished")
                return
            if pos + RECORD_HEAD.size > size:
                self._damage("truncated", pos, f"the file ends at byte {size} inside a record header (byte {pos})")
                return
            opcode, length = RECORD_HEAD.unpack_from(mm, pos)
            body, end = pos + RECORD_HEAD.size, pos + RECORD_HEAD.size + length
            problem: tuple[str, str] | None = None
            if opcode not in KNOWN_OPCODES and opcode < 0x80:
                problem = ("corrupted", f"byte {pos}: unknown record opcode 0x{opcode:02x}")
            elif end > size:
                plausible = length <= MAX_PLAUSIBLE_RECORD and not (pos == len(MAGIC) and opcode != Opcode.HEADER)
                problem = (
                    "truncated" if plausible else "corrupted",
                    f"the {opcode_name(opcode)} record at byte {pos} needs {length} bytes, the file has "
                    f"{size - body} left",
                )
            elif pos == len(MAGIC) and opcode != Opcode.HEADER:
                problem = ("corrupted", f"byte {pos}: the first record is a {opcode_name(opcode)}, not a Header")
            out: list[Item] = []
            if problem is None:
                try:
                    if in_summary:
                        if self._summary_record(opcode, mm, pos, body, end, summary):
                            return
                    else:
                        out = self._data_record(opcode, mm, pos, body, end, accept, crc if contiguous else None)
                except BadRecord as e:
                    problem = ("corrupted", f"{opcode_name(opcode)} record at byte {pos}: {e}")
            if problem is not None:
                if in_summary:  # the summary is an index: nothing is lost, the file is not intact though
                    self.notes.append(("summary", f"the summary section is damaged at byte {pos}: {problem[1]}"))
                    self.summary = summary
                    return
                resume = self._resync(mm, pos)
                kind = "corrupted" if resume is not None else problem[0]
                self._damage(kind, pos, problem[1], resume)
                if resume is None:
                    return
                contiguous = False
                pos = resume
                continue
            if opcode == Opcode.DATA_END:
                in_summary = True
                self.summary = summary
            if contiguous:
                with memoryview(mm) as view, view[pos:end] as part:
                    crc = crc32(part, crc)
                self.bytes_read = end
            pos = end
            yield from out

    def _damage(self, kind: str, pos: int, reason: str, resume: int | None = None) -> None:
        if resume is not None:
            reason += f"; reading resumed at byte {resume} ({resume - pos} bytes skipped)"
        self.damages.append(Damage(kind, pos, reason, resume))

    def _data_record(
        self, opcode: int, mm: Any, pos: int, body: int, end: int, accept: Wanted, crc: int | None
    ) -> list[Item]:
        if opcode == Opcode.CHUNK:
            head, raw = self._chunk(mm, body, end)
            info = ChunkInfo(pos, head[0], head[1], head[4])
            out = self._chunk_records(raw, info, accept)
            self.chunks.append(info)
            return out
        if opcode == Opcode.MESSAGE:
            m = self._message(mm, body, end, accept, f"byte {pos}")
            return [m] if m is not None else []
        if opcode == Opcode.SCHEMA:
            s = parse_schema(mm, body, end)
            self.schemas[s.id] = s
        elif opcode == Opcode.CHANNEL:
            self._channel(parse_channel(mm, body, end))
        elif opcode == Opcode.HEADER:
            profile, p = read_string(mm, body, end)
            library, p = read_string(mm, p, end)
            if p != end:  # a damaged length field that still lands inside the file
                self._resume_hint = p
                raise BadRecord(f"its length says {end - body} bytes, its two strings take {p - body}")
            self.profile, self.library = profile, library
        elif opcode == Opcode.METADATA:
            name, p = read_string(mm, body, end)
            values, _ = read_string_map(mm, p, end)
            self.metadata[name] = values
        elif opcode == Opcode.DATA_END:
            (expected,) = U32.unpack_from(mm, body) if body + 4 <= end else (0,)
            self.data_end = True
            if expected != 0:
                if crc is None:  # reading skipped damaged bytes: the CRC of the whole data section, at once
                    crc = crc32(mm[:pos])
                self.data_crc_ok = expected == crc
                if not self.data_crc_ok:
                    why = (
                        f"bytes before {pos} are corrupted" if self.damages else "but every chunk passed its own "
                        "CRC: no message is damaged (the damage is in a record outside the chunks: header, metadata "
                        "or an index)"
                    )
                    self.notes.append(
                        ("crc", f"data section CRC mismatch (stored 0x{expected:08x}, computed 0x{crc:08x}): {why}")
                    )
        elif opcode == Opcode.FOOTER:
            raise BadRecord("a Footer before the DataEnd record")
        return []

    def _summary_record(self, opcode: int, mm: Any, pos: int, body: int, end: int, s: SummarySection) -> bool:
        """One record after DataEnd; True at the footer."""
        if summary_entry(opcode, mm, body, end, s):
            return False
        if opcode in (Opcode.MESSAGE, Opcode.CHUNK):
            self.notes.append(("framing", f"byte {pos}: a {opcode_name(opcode)} after the data section"))
        elif opcode == Opcode.FOOTER:
            s.footer = parse_mcap(Footer, mm, body, end)
            s.footer_offset = pos
            if s.footer.summary_crc != 0:
                start = s.footer.summary_start or pos
                crc = crc32(mm[start : pos + FOOTER_SIZE - 4])
                s.crc_ok = crc == s.footer.summary_crc
                if not s.crc_ok:
                    self.notes.append((
                        "crc",
                        f"summary CRC mismatch (stored 0x{s.footer.summary_crc:08x}, computed 0x{crc:08x}): the "
                        "summary section or the footer is corrupted (it is an index: no message is lost)",
                    ))
            if mm[end : end + len(MAGIC)] != MAGIC:
                self.notes.append(("framing", f"no closing magic after the footer (byte {end})"))
            elif end + len(MAGIC) != self.size:
                self.notes.append(("framing", f"{self.size - end - len(MAGIC)} bytes after the closing magic"))
            else:
                self.finished = True
            return True
        return False

    def _chunk(self, mm: Any, body: int, end: int) -> tuple[tuple[int, int, int, int, str], bytes]:
        """(start, end, usize, crc, compression), records of the chunk whose body spans [body, end)."""
        if body + CHUNK_HEAD.size > end:
            raise BadRecord("chunk record too short")
        t0, t1, usize, ucrc = CHUNK_HEAD.unpack_from(mm, body)
        compression, p = read_string(mm, body + CHUNK_HEAD.size, end)
        if p + 8 > end:
            raise BadRecord("chunk records length runs past the record")
        (n,) = U64.unpack_from(mm, p)
        if p + 8 + n > end:
            raise BadRecord("chunk records run past the record")
        with memoryview(mm) as view, view[p + 8 : p + 8 + n] as compressed:
            raw = decompress(compression, compressed, usize)
        if len(raw) != usize:
            raise BadRecord(f"chunk decompresses to {len(raw)} bytes, its header says {usize}")
        if ucrc != 0 and crc32(raw) != ucrc:
            raise BadRecord("chunk CRC mismatch (its content is damaged)")
        return (t0, t1, usize, ucrc, compression), raw

    def _chunk_records(self, raw: bytes, info: ChunkInfo, accept: Wanted) -> list[Item]:
        out: list[Item] = []
        q, n = 0, len(raw)
        while q < n:
            if q + RECORD_HEAD.size > n:
                raise BadRecord("a record inside the chunk is cut")
            op, ln = RECORD_HEAD.unpack_from(raw, q)
            qb, qe = q + RECORD_HEAD.size, q + RECORD_HEAD.size + ln
            if qe > n:
                raise BadRecord("a record inside the chunk runs past it")
            if op == Opcode.MESSAGE:
                m = self._message(raw, qb, qe, accept, f"chunk at byte {info.offset}")
                info.messages += 1
                if m is not None:
                    out.append(m)
                    if not info.start_ns <= m[2].log_time <= info.end_ns:
                        self.notes.append(("chunk", f"chunk at byte {info.offset}: a message's log time is outside "
                                           "the chunk's time range"))
            elif op == Opcode.SCHEMA:
                s = parse_schema(raw, qb, qe)
                self.schemas[s.id] = s
            elif op == Opcode.CHANNEL:
                self._channel(parse_channel(raw, qb, qe))
            q = qe
        return out

    def _channel(self, ch: Channel) -> None:
        if ch.schema_id != 0 and ch.schema_id not in self.schemas:
            tail = self.index()
            if tail is not None and ch.schema_id in tail.schemas:
                self.schemas[ch.schema_id] = tail.schemas[ch.schema_id]
            else:
                self.notes.append(("schema", f"channel {ch.topic}: schema {ch.schema_id} is not defined before it"))
        self.channels.setdefault(ch.id, ch)

    def _message(self, buf: Any, pos: int, end: int, accept: Wanted, where: str) -> Item | None:
        if pos + MESSAGE_HEAD.size > end:
            raise BadRecord("message record too short")
        cid, seq, log_time, publish_time = MESSAGE_HEAD.unpack_from(buf, pos)
        channel = self.channels.get(cid)
        if channel is None:  # its Channel record was in a damaged part: the summary has a copy
            tail = self.index()
            if tail is not None and cid in tail.channels:
                self._channel(tail.channels[cid])
                channel = self.channels[cid]
            else:
                self.orphan_messages += 1
                if cid not in self._orphan_channels:
                    self._orphan_channels.add(cid)
                    self.notes.append(
                        ("schema", f"{where}: a message on channel {cid}, which is not defined before it")
                    )
                return None
        self.counts[channel.topic] = self.counts.get(channel.topic, 0) + 1
        if not accept(channel):
            return None
        data = bytes(buf[pos + MESSAGE_HEAD.size : end])
        msg = Message(channel_id=cid, sequence=seq, log_time=log_time, publish_time=publish_time, data=data)
        return self.schemas.get(channel.schema_id), channel, msg

    # -- finding intact data after damage -------------------------------------------------------------------------
    def _resync(self, mm: Any, pos: int) -> int | None:
        """Where the next intact chunk (or the DataEnd record) starts after the damaged record at ``pos``."""
        hint, self._resume_hint = self._resume_hint, None
        if hint is not None and hint + RECORD_HEAD.size <= self.size and mm[hint] in KNOWN_OPCODES:
            (length,) = U64.unpack_from(mm, hint + 1)
            if hint + RECORD_HEAD.size + length <= self.size:
                return hint
        tail = self.index()
        if tail is not None:
            later = sorted(ci.chunk_start_offset for ci in tail.chunk_indexes if ci.chunk_start_offset > pos)
            for offset in later:
                if self._chunk_ok(mm, offset):
                    return offset
            footer = tail.footer
            if footer is not None and footer.summary_start:
                data_end = footer.summary_start - DATA_END_SIZE
                if data_end > pos and mm[data_end] == Opcode.DATA_END:
                    return data_end
        return self._scan_forward(mm, pos + 1)

    def _chunk_ok(self, mm: Any, pos: int) -> bool:
        if pos + RECORD_HEAD.size + CHUNK_HEAD.size + 12 > self.size or mm[pos] != Opcode.CHUNK:
            return False
        (length,) = U64.unpack_from(mm, pos + 1)
        body, end = pos + RECORD_HEAD.size, pos + RECORD_HEAD.size + length
        if end > self.size:
            return False
        (n_comp,) = U32.unpack_from(mm, body + CHUNK_HEAD.size)
        if n_comp > 4:
            return False
        p = body + CHUNK_HEAD.size + 4 + n_comp
        if bytes(mm[p - n_comp : p]).decode("ascii", "replace") not in COMPRESSIONS or p + 8 > end:
            return False
        (n,) = U64.unpack_from(mm, p)
        if p + 8 + n != end:
            return False
        try:
            self._chunk(mm, body, end)
        except BadRecord:
            return False
        return True

    def _scan_forward(self, mm: Any, start: int) -> int | None:
        size = self.size
        data_end = start
        while True:  # the DataEnd record: opcode, length 4, then the summary or the footer
            data_end = mm.find(b"\x0f\x04\x00\x00\x00\x00\x00\x00\x00", data_end)
            if data_end < 0:
                break
            nxt = data_end + DATA_END_SIZE
            if nxt + RECORD_HEAD.size <= size and mm[nxt] in KNOWN_OPCODES:
                (ln,) = U64.unpack_from(mm, nxt + 1)
                if nxt + RECORD_HEAD.size + ln <= size:
                    break
            data_end += 1
        stop = data_end if data_end >= 0 else size
        i = start
        while True:
            i = mm.find(b"\x06", i, stop)
            if i < 0:
                return data_end if data_end >= 0 else None
            if self._chunk_ok(mm, i):
                return i
            i += 1

    def _read_tail(self, mm: Any) -> SummarySection | None:
        """The footer at the end of the file and the summary section it points to, or None."""
        size = self.size
        foot = size - len(MAGIC) - FOOTER_SIZE
        if foot < len(MAGIC) or mm[size - len(MAGIC) :] != MAGIC or mm[foot] != Opcode.FOOTER:
            return None
        try:
            footer = parse_mcap(Footer, mm, foot + RECORD_HEAD.size, foot + FOOTER_SIZE)
        except BadRecord:
            return None
        s = SummarySection(footer=footer, footer_offset=foot)
        start = footer.summary_start
        if footer.summary_crc != 0:
            s.crc_ok = crc32(mm[start or foot : foot + FOOTER_SIZE - 4]) == footer.summary_crc
        if not start or start >= foot or start < len(MAGIC) or s.crc_ok is False:
            return s
        pos = start
        try:
            while pos < foot:
                opcode, length = RECORD_HEAD.unpack_from(mm, pos)
                body, end = pos + RECORD_HEAD.size, pos + RECORD_HEAD.size + length
                if end > foot:
                    raise BadRecord("runs past the footer")
                summary_entry(opcode, mm, body, end, s)
                pos = end
        except (BadRecord, struct.error):
            s.crc_ok = False
        return s

