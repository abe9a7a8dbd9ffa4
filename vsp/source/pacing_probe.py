"""How well this machine can pace a loop at a camera rate at all, and which dropped frames are the machine's.

:func:`probe_pacing` runs an empty loop behind a real-time :class:`~vsp.source.base.FrameClock` (sleep until the
next frame is due, take the newest captured frame, nothing else) and counts what the pipeline's summary counts:
frames dropped and how late the loop got each frame. An empty loop that drops frames means the machine itself
does not run the process when a frame is due (a virtual machine whose vCPUs are stopped by the host, another
process, the kernel): the pipeline cannot do better, whatever it does per frame.

:class:`StallWatch` watches *while* the pipeline runs: a separate process (its own interpreter, so it never waits
for the loop's) sleeps 1 ms at a time, under SCHED_FIFO when allowed, and records every time it woke late; those
are the stretches in which the machine ran nothing of ours. :func:`drops_in_stalls` then counts the dropped frames
whose gap overlapped at least one frame period of such stalls. ``vsp bench`` reports both next to each real-time
configuration, so that its table separates the pipeline's drops from the machine's.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import subprocess
import sys
import time
from types import TracebackType
from typing import Any, Callable

import numpy as np

from vsp.source.base import FrameClock


@dataclasses.dataclass(frozen=True)
class PacingProbe:
    """Result of an empty paced loop.

    Attributes
    ----------
    rate_hz, seconds:
        Camera rate and duration of the probe.
    frames:
        Frames the empty loop took.
    dropped:
        Frames captured while the empty loop was not running (the loop had nothing to do: every one of them is the
        machine's).
    late_p99_ms, late_max_ms:
        How long after its capture the loop got a frame (the pipeline's latency floor), 99th percentile and maximum.
    """

    rate_hz: float
    seconds: float
    frames: int
    dropped: int
    late_p99_ms: float
    late_max_ms: float


def probe_pacing(
    rate_hz: float,
    seconds: float,
    clock: Callable[[], float] = time.perf_counter,
    sleep: Callable[[float], None] = time.sleep,
) -> PacingProbe:
    """Run an empty loop paced at ``rate_hz`` for ``seconds`` and count its dropped frames and lateness.

    Parameters
    ----------
    rate_hz:
        Camera rate in frames per second.
    seconds:
        Duration of the probe (frames captured in that time).
    clock, sleep:
        Time source and sleep function (tests pass a simulated clock).

    Raises
    ------
    ValueError
        When the rate or the duration is not a positive finite number.
    """
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"probe duration must be a positive number of seconds, got {seconds!r}")
    pacing = FrameClock(rate_hz, realtime=True, clock=clock, sleep=sleep)
    n_frames = max(1, int(round(seconds * rate_hz)))
    last: int | None = None
    first = 0
    dropped = 0
    late_s: list[float] = []
    while True:
        index, captured_at = pacing.next_frame(last)
        if last is None:
            first = index
        elif index > last + 1:
            dropped += index - last - 1
        late_s.append(clock() - captured_at)
        last = index
        if index - first + 1 >= n_frames:
            break
    late_ms = 1e3 * np.asarray(late_s)
    return PacingProbe(
        rate_hz=float(rate_hz),
        seconds=float(seconds),
        frames=len(late_s),
        dropped=dropped,
        late_p99_ms=float(np.percentile(late_ms, 99)),
        late_max_ms=float(late_ms.max()),
    )


# The watcher process: sleeps `period` at a time in select() on its stdin (EOF = stop), records each late wake-up
# (start of the stretch it did not run, its length) over `threshold`, and prints them as JSON when stopped.
_WATCHER = r"""
import json, os, select, sys, time
period, threshold, priority = float(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
realtime = False
if priority > 0:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        realtime = True
    except OSError:
        pass
gaps = []
clock = time.perf_counter
print("ready", flush=True)
while True:
    t = clock()
    readable = select.select([sys.stdin], [], [], period)[0]
    woke = clock()
    if woke - t - period > threshold:
        gaps.append((t + period, woke - t - period))
    if readable:
        break
json.dump({"realtime": realtime, "gaps": gaps}, sys.stdout)
"""


class StallWatch:
    """Record the stretches in which this machine ran nothing of ours, while the block runs.

    A child process sleeps ``period_s`` at a time and records each wake-up later than ``threshold_s`` past its due
    time as a stall ``(start, duration)`` on ``time.perf_counter``'s clock (CLOCK_MONOTONIC, shared by all
    processes). With ``fifo_priority`` it runs under SCHED_FIFO at that priority when the process may (root or
    CAP_SYS_NICE), so that no ordinary thread delays it and what it sees is the machine (the host stopping the
    virtual machine, interrupts, the kernel); ``realtime`` says whether it did. Cost: about 1,000 short wake-ups per
    second in another process.

    Examples
    --------
    >>> with StallWatch() as watch:          # doctest: +SKIP
    ...     summary = loop.run()
    >>> watch.gaps                           # doctest: +SKIP
    array([[12.3451, 0.0213], ...])
    """

    def __init__(self, period_s: float = 1e-3, threshold_s: float = 2e-3, fifo_priority: int | None = 90) -> None:
        if not (0 < period_s < 1 and 0 < threshold_s < 1):
            raise ValueError(f"stall watch: period and threshold must be in (0, 1) s, got {period_s}, {threshold_s}")
        self.period_s = float(period_s)
        self.threshold_s = float(threshold_s)
        self.fifo_priority = 0 if fifo_priority is None else int(fifo_priority)
        self.gaps = np.zeros((0, 2))
        self.realtime = False
        self._proc: subprocess.Popen[str] | None = None

    def __enter__(self) -> "StallWatch":
        self._proc = subprocess.Popen(
            [sys.executable, "-c", _WATCHER, repr(self.period_s), repr(self.threshold_s), str(self.fifo_priority)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env={**os.environ,
                                                                           "PYTHONDONTWRITEBYTECODE": "1"},
        )
        assert self._proc.stdout is not None
        line = self._proc.stdout.readline().strip()
        if line != "ready":
            self._proc.kill()
            raise RuntimeError(f"stall watch: the watcher process did not start (it said {line!r})")
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            out, _ = proc.communicate(input="", timeout=10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.communicate()
            raise RuntimeError("stall watch: the watcher process did not stop") from None
        result = json.loads(out)
        self.realtime = bool(result["realtime"])
        self.gaps = np.asarray(result["gaps"], dtype=float).reshape(-1, 2)

    @property
    def total_s(self) -> float:
        """Seconds of stalls seen."""
        return float(self.gaps[:, 1].sum())

    @property
    def longest_s(self) -> float:
        """The longest stall (s); 0 when there was none."""
        return float(self.gaps[:, 1].max()) if len(self.gaps) else 0.0


def drops_in_stalls(
    indices: np.ndarray, capture_times: np.ndarray, period_s: float, gaps: np.ndarray
) -> int:
    """How many dropped frames are the machine's: those in a gap of the processed frames during which the machine
    stalled for at least one frame period.

    Parameters
    ----------
    indices, capture_times:
        Camera frame index and capture time (``time.perf_counter``) of each processed frame, in order; a jump of the
        index by ``k + 1`` means ``k`` frames dropped.
    period_s:
        The camera's frame period.
    gaps:
        ``(n, 2)`` stalls ``(start, duration)`` on the same clock (:attr:`StallWatch.gaps`).

    Returns
    -------
    int
        Dropped frames whose gap, from the capture of the processed frame before to that of the one after, overlaps
        at least ``period_s`` of stalls: without those stalls the loop would have had a frame period more. The
        other drops are counted against the pipeline.
    """
    indices = np.asarray(indices)
    capture_times = np.asarray(capture_times, dtype=float)
    gaps = np.asarray(gaps, dtype=float).reshape(-1, 2)
    start, end = gaps[:, 0], gaps[:, 0] + gaps[:, 1]
    machine = 0
    for k in np.flatnonzero(np.diff(indices) > 1):
        a, b = capture_times[k], capture_times[k + 1]
        overlap = np.clip(np.minimum(end, b) - np.maximum(start, a), 0.0, None).sum()
        if overlap >= period_s:
            machine += int(indices[k + 1] - indices[k] - 1)
    return machine


def frames_clear_of_stalls(capture_times: np.ndarray, command_times: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """Which processed frames had no stall between their capture and their command.

    Parameters
    ----------
    capture_times, command_times:
        Per processed frame, on ``time.perf_counter``'s clock (a frame without a command: NaN, never clear).
    gaps:
        ``(n, 2)`` stalls ``(start, duration)`` (:attr:`StallWatch.gaps`).

    Returns
    -------
    numpy.ndarray of bool
        True for the frames whose capture-to-command interval overlaps no stall: their latency is the pipeline's
        own.
    """
    a = np.asarray(capture_times, dtype=float)[:, None]
    b = np.asarray(command_times, dtype=float)[:, None]
    gaps = np.asarray(gaps, dtype=float).reshape(-1, 2)
    start, end = gaps[None, :, 0], gaps[None, :, 0] + gaps[None, :, 1]
    hit = np.any((start < b) & (end > a), axis=1)
    return np.isfinite(b[:, 0]) & ~hit


class FrameTimes:
    """Camera frame index, capture time and command time of every frame a loop processes (for the stall attribution).

    :meth:`attach` wraps the loop's ``process`` and its robot's ``send_velocity``: one list append per frame, and
    one clock read after each command.
    """

    def __init__(self) -> None:
        self._rows: list[list[float]] = []

    @classmethod
    def attach(cls, loop: Any) -> "FrameTimes":
        """Start noting the frames of ``loop`` (a :class:`~vsp.pipeline.loop.ServoLoop`)."""
        times = cls()
        process, send = loop.process, loop.robot.send_velocity

        def process_and_note(frame: Any) -> Any:
            times._rows.append([frame.index, math.nan if frame.capture_wall is None else frame.capture_wall, math.nan])
            return process(frame)

        def send_and_note(velocity: Any, dt: float) -> None:
            send(velocity, dt)
            if times._rows:
                times._rows[-1][2] = time.perf_counter()

        loop.process = process_and_note
        loop.robot.send_velocity = send_and_note
        return times

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(index, capture_time, command_time)`` per processed frame; NaN command time: no command was sent."""
        rows = np.asarray(self._rows, dtype=float).reshape(-1, 3)
        return rows[:, 0].astype(np.int64), rows[:, 1], rows[:, 2]
