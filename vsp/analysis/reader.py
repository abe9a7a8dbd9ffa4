"""Reading the messages of a vsp recording (MCAP): one linear pass over the file, tolerant of truncated and
corrupted files.

The file is read record by record by the one MCAP record reader (:class:`vsp.recorder.reader.McapReader`: chunks
decompressed and CRC-checked one at a time), so a file cut short by a killed run yields every message before the
cut, and a file damaged in the middle yields every intact chunk (reading resumes after the damage);
:class:`ReadReport` says what was read, what was lost and where. The same pass serves complete files (a seeking
reader would decompress every chunk anyway: every chunk holds features). A file whose vsp topics carry other
schemas is not a vsp recording (:class:`RecordingError`).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Channel, Message, Schema

from vsp.recorder.reader import MAGIC as MCAP_MAGIC
from vsp.recorder.reader import McapReader
from vsp.recorder.validate import vsp_schemas

log = logging.getLogger(__name__)


class RecordingError(ValueError):
    """A file that cannot be used as a vsp recording; the message names the file and the problem."""


class MissingChannels(RecordingError):
    """The recording lacks channels a task needs."""

    def __init__(self, path: str | Path, missing: Iterable[str], present: Iterable[str], task: str) -> None:
        self.missing = sorted(missing)
        self.present = sorted(present)
        super().__init__(
            f"{path}: {task} needs channel(s) {', '.join(self.missing)}, which the recording does not have "
            f"(present: {', '.join(self.present) or 'none'})"
        )


@dataclass
class ReadReport:
    """What one pass over a recording could read.

    Attributes
    ----------
    path:
        The file.
    file_size:
        Its size in bytes.
    complete:
        True when the whole data section was read intact, up to the footer: nothing was lost.
    bytes_read:
        Offset up to which the records were read intact without interruption.
    stopped_at:
        Offset of the first damaged record (None when complete).
    error:
        What the first damage is ("" when complete), e.g. ``"truncated: the file ends inside a Chunk record"``.
    damages:
        Every damaged region: ``{kind, offset, resumed_at, reason}`` (``resumed_at`` None: nothing after it).
    messages_lost, frames_lost:
        What the damage lost (None: unknown): messages from the summary's statistics, frames from the gaps in the
        frame numbers and the run summary's count.
    chunks:
        Chunks read intact.
    messages:
        Messages read intact, per topic.
    frames:
        Frames read (filled by the frame-level readers); ``last_frame`` / ``last_t`` the last one's index and time.
    incomplete_frames:
        Frame indices that lack some of their messages (a frame cut by the end of the readable data).
    warning:
        Damage that lost no message (e.g. a truncated summary section, which is only an index).
    """

    path: str
    file_size: int
    complete: bool = False
    bytes_read: int = 0
    stopped_at: int | None = None
    error: str = ""
    chunks: int = 0
    messages: dict[str, int] = field(default_factory=dict)
    frames: int = 0
    last_frame: int | None = None
    last_t: float | None = None
    incomplete_frames: list[int] = field(default_factory=list)
    warning: str = ""
    damages: list[dict[str, Any]] = field(default_factory=list)
    messages_lost: int | None = None
    frames_lost: int | None = None

    @property
    def lost(self) -> bool:
        """True when part of the file could not be read."""
        return not self.complete

    @property
    def intact(self) -> bool:
        """True when the file is undamaged: every message read and the index (summary section) valid too."""
        return self.complete and not self.warning

    def note(self) -> str:
        """One line on what is wrong with the file ("" when intact)."""
        if self.intact:
            return ""
        if self.complete:
            return f"recording damaged (no message lost): {self.warning}"
        lost = f"; {self.frames_lost} frame(s) lost" if self.frames_lost is not None else ""
        more = f" and {len(self.damages) - 1} more damaged region(s)" if len(self.damages) > 1 else ""
        return f"recording incomplete: {self.error}{more}{lost}"

    def describe(self) -> str:
        """One or two lines for people."""
        what = f"{self.frames} frame(s)"
        if self.last_frame is not None:
            what += f" (last: frame {self.last_frame}, t = {self.last_t:.3f} s)"
        if self.complete:
            line = f"{self.path}: read {what}, {sum(self.messages.values())} messages; the data is complete"
            return line + (f" ({self.warning})" if self.warning else "")
        unread = sum(
            ((d["resumed_at"] if d["resumed_at"] is not None else self.file_size) - d["offset"]) for d in self.damages
        ) if self.damages else self.file_size - self.bytes_read
        resumed = [d for d in self.damages if d["resumed_at"] is not None]
        verb = "damaged" if resumed else "stopped"
        line = (
            f"{self.path}: read {what}, {sum(self.messages.values())} messages in {self.chunks} chunk(s); "
            f"{verb} at byte {self.stopped_at} of {self.file_size} ({unread} bytes not read): {self.error}"
        )
        if len(self.damages) > 1:
            line += f"; {len(self.damages)} damaged regions"
        if self.frames_lost is not None:
            line += f"; {self.frames_lost} frame(s) lost"
        if self.incomplete_frames:
            line += f"; frame(s) {', '.join(map(str, self.incomplete_frames))} incomplete"
        return line

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> ReadReport:
        """The report :meth:`to_json` describes."""
        names = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in names})

    def to_json(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "file_size": self.file_size,
            "complete": self.complete,
            "bytes_read": self.bytes_read,
            "stopped_at": self.stopped_at,
            "error": self.error,
            "chunks": self.chunks,
            "messages": dict(self.messages),
            "frames": self.frames,
            "last_frame": self.last_frame,
            "last_t": self.last_t,
            "incomplete_frames": list(self.incomplete_frames),
            "warning": self.warning,
            "damages": list(self.damages),
            "messages_lost": self.messages_lost,
            "frames_lost": self.frames_lost,
        }


@dataclass(frozen=True)
class RawMessage:
    """One message as stored: its channel, schema (None if schemaless) and mcap record."""

    channel: Channel
    schema: Schema | None
    message: Message

    @property
    def topic(self) -> str:
        return self.channel.topic

    @property
    def log_time(self) -> int:
        return self.message.log_time

    @property
    def data(self) -> bytes:
        return self.message.data


def _open_checked(path: str | Path) -> tuple[Path, int]:
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such recording")
    if p.is_dir():
        raise RecordingError(f"{p}: is a directory, not a recording")
    size = p.stat().st_size
    with open(p, "rb") as f:
        head = f.read(len(MCAP_MAGIC))
    if len(head) < len(MCAP_MAGIC):
        raise RecordingError(f"{p}: not an MCAP file ({size} bytes, shorter than the MCAP magic)")
    if head != MCAP_MAGIC:
        raise RecordingError(f"{p}: not an MCAP file (it does not start with the MCAP magic)")
    return p, size


def iter_messages(
    path: str | Path,
    report: ReadReport | None = None,
    topics_wanted: Iterable[str] | None = None,
    metadata: dict[str, dict[str, str]] | None = None,
    topics_skipped: Iterable[str] | None = None,
) -> Iterator[RawMessage]:
    """Every intact message of the recording, in file order.

    Parameters
    ----------
    path:
        The MCAP file.
    report:
        Filled while reading (see :class:`ReadReport`); when the file is truncated or corrupted, iteration ends at
        the damage and ``report.error`` says why.
    topics_wanted, topics_skipped:
        Only these topics (None: all) / all but these. Chunks are decompressed anyway; unwanted messages are not
        even copied out (they are counted in ``report.messages``).
    metadata:
        Filled with the file's metadata records (name -> key/value map).

    Raises
    ------
    RecordingError
        When the file is not MCAP at all.
    """
    p, size = _open_checked(path)
    if report is None:
        report = ReadReport(str(p), size)
    report.path, report.file_size = str(p), size
    wanted = None if topics_wanted is None else frozenset(topics_wanted)
    skipped = frozenset(topics_skipped or ())

    def accept(channel: Channel) -> bool:
        return (wanted is None or channel.topic in wanted) and channel.topic not in skipped

    with McapReader(p) as reader:
        checked: set[int] = set()
        try:
            for schema, channel, message in reader.messages(accept):
                if channel.id not in checked:
                    checked.add(channel.id)
                    _check_schema(p, channel, schema)
                if len(reader.damages) != len(report.damages):  # kept current: readers skip what damage cut
                    report.damages = _damages(reader)
                if metadata is not None and len(reader.metadata) != len(metadata):  # e.g. the layout version
                    metadata.update(reader.metadata)
                yield RawMessage(channel, schema, message)
        finally:
            for topic, n in reader.counts.items():
                report.messages[topic] = n
            if metadata is not None:
                metadata.update(reader.metadata)
            report.bytes_read = reader.bytes_read
            report.chunks = len(reader.chunks)
            report.complete = reader.data_end and not reader.damages
            notes = [text for kind, text in reader.notes if kind in ("crc", "summary")]
            if reader.summary is not None and reader.summary.footer is None and not notes:
                notes.append("the summary section (an index, no messages) is damaged or cut")
            report.warning = "; ".join(dict.fromkeys(notes))
            report.damages = _damages(reader)
            report.messages_lost = reader.lost_messages() if reader.damages else 0
            if reader.damages:
                report.stopped_at = reader.damages[0].offset
                report.error = str(reader.damages[0])
            elif not reader.data_end:
                report.stopped_at = reader.bytes_read
            if report.warning:
                log.info("%s: %s", p, report.warning)


def _damages(reader: McapReader) -> list[dict[str, Any]]:
    return [
        {"kind": d.kind, "offset": d.offset, "resumed_at": d.resumed_at, "reason": d.reason} for d in reader.damages
    ]


def _check_schema(path: Path, channel: Channel, schema: Schema | None) -> None:
    """A channel on one of vsp's topics must carry vsp's schema, else the file is not a vsp recording."""
    want = vsp_schemas().get(channel.topic)
    if want is None:
        return
    have = (schema.name if schema else "", schema.encoding if schema else "", channel.message_encoding)
    if have != want:
        raise RecordingError(
            f"{path}: not a vsp recording (schema mismatch): {channel.topic} carries {have[0] or 'no schema'} "
            f"({have[1] or 'no schema encoding'}, {have[2] or 'no'} messages), vsp writes {want[0]} ({want[1]}, "
            f"{want[2]} messages)"
        )


# ----------------------------------------------------------------------------------------------------------------
# Message decoding


def decode_json(raw: RawMessage, path: str) -> dict[str, Any]:
    """The JSON payload of a vsp message, with a clear error when it is not JSON."""
    try:
        obj = json.loads(raw.data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise RecordingError(f"{path}: message on {raw.topic} at t = {raw.log_time} ns is not valid JSON ({e})") from e
    if not isinstance(obj, dict):
        raise RecordingError(f"{path}: message on {raw.topic} at t = {raw.log_time} ns is not a JSON object")
    return obj
