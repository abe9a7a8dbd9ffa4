"""The recording thread: the loop hands each frame's messages to a bounded queue, a writer thread serializes them
into the MCAP file, so recording never runs on the control loop's time.

The queue is bounded in frames and in bytes (images). Every processed frame is recorded: when the queue is full
the loop waits for room (counted as ``blocked`` time, and it shows as frame drops in real time) rather than losing
a frame. How far the writer fell behind is measured: the queue depth each frame found, the lag between handing a
frame over and the writer starting on it, the blocked time, and the time to drain the queue at the end.

Python threads share one interpreter lock: while the writer runs Python, the loop waits for it each time it comes
back from native code (detection, rendering), which shows as latency. Given the loop's :class:`IdleWindow`, a job
that yields between its messages is run cooperatively: each message starts only while the loop is idle (waiting for
its next frame) with time to spare, unless the writer is behind (more than one frame queued), when it writes at once.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any, Callable, Protocol

log = logging.getLogger(__name__)

Job = Callable[[], "Iterator[None] | None"]

# A message starts only when the loop's idle window has this much left (s); waits are re-checked this often (s).
_MIN_WINDOW_S = 3e-4
_WINDOW_POLL_S = 2e-3


class IdleWindow(Protocol):
    def wait(self, min_left_s: float, timeout_s: float) -> bool: ...


class RecorderError(RuntimeError):
    """The writer thread failed (e.g. disk full); the message says why."""


@dataclass
class WriterStats:
    """How the writer kept up. Times in milliseconds, sizes in frames and megabytes.

    Attributes
    ----------
    frames:
        Frames handed to the writer.
    max_queue_frames, max_queue_mb:
        Deepest the queue got, in frames and image megabytes, when a frame was handed over.
    max_lag_ms, mean_lag_ms:
        Time from handing a frame over to the writer starting on it.
    blocked_count, blocked_ms:
        How often / how long the loop waited for room in a full queue.
    drain_ms:
        Time to write what was still queued when the run ended.
    busy_ms:
        Total time the writer spent writing (wall clock on its thread, without its waits for the loop to be idle).
    capacity_frames, capacity_mb:
        The queue's bounds.
    """

    frames: int = 0
    max_queue_frames: int = 0
    max_queue_mb: float = 0.0
    max_lag_ms: float = 0.0
    mean_lag_ms: float = 0.0
    blocked_count: int = 0
    blocked_ms: float = 0.0
    drain_ms: float = 0.0
    busy_ms: float = 0.0
    capacity_frames: int = 0
    capacity_mb: float = 0.0

    @property
    def fell_behind(self) -> bool:
        """True when the loop had to wait for the writer at least once."""
        return self.blocked_count > 0

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d["fell_behind"] = self.fell_behind
        return d


class BackgroundWriter:
    """Runs recording jobs on one thread, in order, behind a bounded queue.

    Parameters
    ----------
    max_frames:
        At most this many frames waiting.
    max_bytes:
        At most this many image bytes waiting (a frame larger than this alone is still accepted).
    idle:
        The loop's idle window (real time); None: write as soon as a job is queued.
    """

    def __init__(self, max_frames: int = 256, max_bytes: int = 256 << 20, idle: IdleWindow | None = None) -> None:
        if max_frames < 1 or max_bytes < 1:
            raise ValueError("the recording queue needs room for at least one frame")
        self.max_frames = int(max_frames)
        self.max_bytes = int(max_bytes)
        self.stats = WriterStats(capacity_frames=self.max_frames, capacity_mb=self.max_bytes / 1e6)
        self._queue: collections.deque[tuple[Job, int, bool, float]] = collections.deque()
        self._cond = threading.Condition()
        self._frames = 0
        self._bytes = 0
        self._closing = False
        self._error: BaseException | None = None
        self._lag_sum = 0.0
        self._lag_n = 0
        self.last_lag_ms = 0.0  # lag of the last frame the writer started on (read by the frame's later jobs)
        self.last_job_ms = 0.0  # time the last frame job took
        self.idle = idle
        self._waited_s = 0.0
        self._thread = threading.Thread(target=self._run, name="vsp-recorder", daemon=True)
        self._thread.start()

    # -- loop side -------------------------------------------------------------------------------------------------
    def queued_frames(self) -> int:
        """Frames waiting now."""
        return self._frames

    def submit(self, job: Job, nbytes: int = 0, frame: bool = False) -> None:
        """Queue ``job`` (a callable run on the writer thread); ``frame``: it starts a new frame (counted and
        bounded); ``nbytes``: image bytes it holds. Waits for room when the queue is full."""
        with self._cond:
            self._raise_if_failed()
            if self._closing:
                raise RecorderError("the recorder is closed")
            if frame:
                if self._full(nbytes):
                    t0 = time.perf_counter()
                    self.stats.blocked_count += 1
                    while self._full(nbytes) and self._error is None:
                        self._cond.wait(0.1)
                    self.stats.blocked_ms += (time.perf_counter() - t0) * 1e3
                    self._raise_if_failed()
                self._frames += 1
                self.stats.frames += 1
                self.stats.max_queue_frames = max(self.stats.max_queue_frames, self._frames)
            self._bytes += nbytes
            if frame:
                self.stats.max_queue_mb = max(self.stats.max_queue_mb, self._bytes / 1e6)
            self._queue.append((job, nbytes, frame, time.perf_counter()))
            self._cond.notify_all()

    def _full(self, nbytes: int) -> bool:
        if self._frames == 0:
            return False
        return self._frames >= self.max_frames or self._bytes + nbytes > self.max_bytes

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise RecorderError(f"recording failed: {self._error}") from self._error

    def close(self, raise_errors: bool = True) -> None:
        """Write everything still queued, stop the thread. Safe to call twice."""
        t0 = time.perf_counter()
        with self._cond:
            already = self._closing
            self._closing = True
            self._cond.notify_all()
        self._thread.join()
        if not already:
            self.stats.drain_ms = (time.perf_counter() - t0) * 1e3
            if self._lag_n:
                self.stats.mean_lag_ms = self._lag_sum / self._lag_n
        if raise_errors:
            self._raise_if_failed()

    @property
    def error(self) -> BaseException | None:
        return self._error

    # -- writer side -----------------------------------------------------------------------------------------------
    def _wait_for_idle_loop(self) -> None:
        """Before the next message: wait while the loop is busy, unless behind or closing."""
        if self.idle is None:
            return
        t0 = time.perf_counter()
        while self._frames <= 1 and not self._closing:
            if self.idle.wait(_MIN_WINDOW_S, _WINDOW_POLL_S):
                break
        self._waited_s += time.perf_counter() - t0

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._queue and not self._closing:
                    self._cond.wait()
                if not self._queue:
                    return
                job, nbytes, frame, t_submit = self._queue.popleft()
            t_start = time.perf_counter()
            self._waited_s = 0.0
            if frame:
                lag_ms = (t_start - t_submit) * 1e3
                self.last_lag_ms = lag_ms
                self.stats.max_lag_ms = max(self.stats.max_lag_ms, lag_ms)
                self._lag_sum += lag_ms
                self._lag_n += 1
            if self._error is None:
                try:
                    steps = job()
                    if steps is not None:
                        for _ in steps:
                            self._wait_for_idle_loop()
                except BaseException as e:  # kept; the loop sees it on its next submit or at close
                    log.error("recording failed: %s", e)
                    self._error = e
            job_ms = (time.perf_counter() - t_start - self._waited_s) * 1e3  # writing, not waiting for the loop
            self.stats.busy_ms += job_ms
            if frame:
                self.last_job_ms = job_ms
            with self._cond:
                self._bytes -= nbytes
                if frame:
                    self._frames -= 1
                self._cond.notify_all()
