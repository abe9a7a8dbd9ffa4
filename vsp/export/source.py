"""The recording an export reads: every message in file order, and the checks that make an export refuse its input
(not MCAP, damaged, not a vsp recording), so that a bad input never yields a silently partial output."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from vsp.analysis.recording import RawMessage, ReadReport, RecordingError, iter_messages
from vsp.layout import topics
from vsp.layout.version import check_layout

#: Message encodings a vsp recording uses.
VSP_ENCODINGS = frozenset({"json", "protobuf"})


class SourceRecording:
    """One pass over a vsp recording.

    Iterate :meth:`messages`, then call :meth:`check` (raises when the file was damaged or is not a vsp recording;
    the exporter then discards what it wrote).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.report = ReadReport(str(self.path), 0)
        self.metadata: dict[str, dict[str, str]] = {}

    def messages(self, skip: tuple[str, ...] = ()) -> Iterator[RawMessage]:
        """Every intact message (``skip``: topics not even copied out). Stops at the first channel a vsp recording
        never has (another encoding), with :class:`RecordingError`."""
        for raw in iter_messages(self.path, self.report, metadata=self.metadata, topics_skipped=skip or None):
            if raw.channel.message_encoding not in VSP_ENCODINGS:
                raise RecordingError(
                    f"{self.path}: not a vsp recording (channel {raw.topic} is {raw.channel.message_encoding!r}-"
                    f"encoded; vsp records {' and '.join(sorted(VSP_ENCODINGS))})"
                )
            yield raw

    def probe(self) -> None:
        """Read up to the first message: raises :class:`RecordingError` early for a file that is not MCAP or whose
        first channel is not a vsp one (the full checks come with :meth:`check`)."""
        probe = SourceRecording(self.path)
        for _ in probe.messages():
            break

    def check(self) -> None:
        """Raise :class:`RecordingError` when the pass did not read the whole file, or found no vsp frames;
        :class:`~vsp.layout.version.LayoutVersionError` for a recording of another major layout version."""
        if not self.report.complete:
            raise RecordingError(f"damaged recording, not exported: {self.report.describe()}")
        if not self.report.messages.get(topics.FEATURES):
            raise RecordingError(
                f"{self.path}: not a vsp recording (no {topics.FEATURES} messages; topics: "
                f"{', '.join(sorted(self.report.messages)) or 'none'})"
            )
        check_layout(self.metadata, str(self.path))
