"""The interface of the recording tap: where the driver hands what a run records, frame by frame.

The driver (:mod:`vsp.pipeline.driver`) calls :meth:`RecordingTap.start` before the first frame,
:meth:`~RecordingTap.frame` once per processed frame (off the latency path: the tap queues the work), then
:meth:`~RecordingTap.drain` and :meth:`~RecordingTap.finish` once the run has ended, whatever ended it. The tap of
:mod:`vsp.pipeline.tap` writes an MCAP file through a background thread; a recorder in another process is a tap
of the same kind.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from vsp.recorder.writer import WriterStats
from vsp.source.base import IdleWindow

if TYPE_CHECKING:
    from vsp.pipeline.step import StepResult
    from vsp.pipeline.summary import RunSummary


@runtime_checkable
class RecordingTap(Protocol):
    """Where a run's records go."""

    @property
    def path(self) -> Path | None:
        """The file being written, when there is one (the summary names it)."""
        ...

    def start(self, simulated_source: bool, t0_ns: int, metadata: dict[str, str], idle: IdleWindow | None) -> None:
        """Before the first frame: what the run records (``simulated_source``: ground-truth poses too), its time
        base, the run's metadata, and the window in which the loop waits for frames (None: not paced)."""
        ...

    def frame(
        self,
        t_ns: int,
        step: StepResult,
        wMc: NDArray[np.float64] | None,
        dropped_before: int,
        dropped_total: int,
        latency_ms: float,
        stages: dict[str, float],
    ) -> float:
        """One processed frame (its step, the camera pose at capture, drops, latency, stage times); returns the
        milliseconds the hand-over took (the ``record`` stage)."""
        ...

    def drain(self) -> tuple[WriterStats | None, BaseException | None]:
        """After the last frame: wait until everything queued is written; the writer's statistics and what made
        it fail (None when it did not)."""
        ...

    def finish(self, t_ns: int, summary: RunSummary, writer_stats: WriterStats | None, failing: bool = False) -> None:
        """The run's summary (after :meth:`drain`, when the writer did not fail). ``failing``: the run ends with an
        exception (re-raised after this): a recording that holds no frame yet is not kept (an existing file stays as
        it was), as a run refused before its first frame leaves nothing."""
        ...
