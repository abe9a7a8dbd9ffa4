"""The interface every frame source implements, and the clock that paces the simulated ones.

A source hands the loop one :class:`~vsp.source.frame.Frame` per call of ``grab()``, the newest one it has: a
source that runs on its own clock (a camera, or a synthetic camera paced by the wall clock) skips the frames the loop
was too slow to take, and says so through the frame index (the loop counts the gaps as dropped frames). ``grab()``
returns None at the end of the stream (end of a video file or folder).
"""

from __future__ import annotations

import math
import threading
import time
from typing import TYPE_CHECKING, Callable, Protocol, runtime_checkable

from vsp.source.frame import Frame

if TYPE_CHECKING:
    from vsp.ipc.ring import FrameRing


@runtime_checkable
class FrameSource(Protocol):
    """A camera, a recorded video or an image folder, as the loop sees it.

    Attributes
    ----------
    rate_hz:
        Nominal frame rate (frames per second of the source's own clock); ``nan`` when unknown.
    live:
        True when frames arrive on their own wall-clock schedule (a camera): their timestamps are wall-clock times.
    simulated:
        True when the frames are rendered from the simulated robot's pose (closed loop in simulation).
    """

    rate_hz: float
    live: bool
    simulated: bool

    def grab(self) -> Frame | None:
        """The newest frame not yet returned (waiting for it if none is ready), or None at the end of the stream."""
        ...

    def close(self) -> None:
        """Release the device or file; safe to call twice."""
        ...


@runtime_checkable
class ClockedSource(FrameSource, Protocol):
    """A source whose frames a :class:`FrameClock` paces (the simulated camera, a video file, an image folder)."""

    clock: FrameClock


@runtime_checkable
class SlotSource(FrameSource, Protocol):
    """A source whose frames live in the slots of a frame ring (the world's ring, or the recording ring the
    simulated camera draws into): the recorder takes the current frame's slot over instead of a copy of its pixels.

    Attributes
    ----------
    ring:
        The ring (None: frames are not in one, every :meth:`take_slot` is None).
    """

    ring: FrameRing | None

    def take_slot(self) -> tuple[int, int] | None:
        """Hand the current frame's slot over (to the recorder, which releases it once it has serialized it):
        ``(slot, generation)``, or None when the frame is not in a slot (or was handed over already)."""
        ...


@runtime_checkable
class IdleSource(FrameSource, Protocol):
    """A source that says when the loop waits for its next frame (a live camera)."""

    idle: IdleWindow


def source_clock(source: FrameSource) -> FrameClock | None:
    """The clock pacing ``source``, when it has one."""
    return source.clock if isinstance(source, ClockedSource) else None


def idle_window(source: FrameSource) -> IdleWindow | None:
    """The window in which the loop waits for the next frame of ``source`` (None: the source does not say)."""
    if isinstance(source, IdleSource):
        return source.idle
    clock = source_clock(source)
    return clock.idle if clock is not None else None


class IdleWindow:
    """When the loop is idle, waiting for its next frame, and until when.

    The pacing clock opens the window before it sleeps until the next frame is due and closes it when it wakes;
    the recording thread does its Python work inside open windows, so that it does not compete with the loop for
    the interpreter while the loop processes a frame (see :class:`~vsp.recorder.writer.BackgroundWriter`).
    """

    def __init__(self, clock: Callable[[], float] = time.perf_counter) -> None:
        self.clock = clock
        self._cond = threading.Condition()
        self._until: float | None = None

    def open(self, until: float) -> None:
        """The loop sleeps until clock time ``until``."""
        with self._cond:
            self._until = until
            self._cond.notify_all()

    def close(self) -> None:
        with self._cond:
            self._until = None

    def wait(self, min_left_s: float, timeout_s: float) -> bool:
        """Wait until the window is open with at least ``min_left_s`` left; False after ``timeout_s``."""
        deadline = time.perf_counter() + timeout_s
        with self._cond:
            while True:
                until = self._until
                if until is not None and until - self.clock() >= min_left_s:
                    return True
                left = deadline - time.perf_counter()
                if left <= 0:
                    return False
                self._cond.wait(left)


class FrameClock:
    """Decides which frame of a camera running at ``rate_hz`` the loop gets next.

    Frame ``j`` of the camera is captured at ``t0 + j / rate_hz`` on ``clock`` (``t0``: the first call). In real
    time, :meth:`next_frame` waits for the capture of the frame after the last one processed if it is not there yet,
    and otherwise returns the newest frame already captured: the frames in between were overwritten in the camera's
    buffer (dropped). In batch mode (``realtime=False``) it never waits nor skips: frame ``j + 1`` follows ``j``,
    as fast as the loop runs.

    Parameters
    ----------
    rate_hz:
        Camera frame rate.
    realtime:
        Pace by ``clock`` (True) or run as fast as possible (False).
    clock, sleep:
        Time source in seconds and its sleep function (tests pass a simulated clock).
    """

    def __init__(
        self,
        rate_hz: float,
        realtime: bool = True,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise ValueError(f"frame rate must be a positive number of frames per second, got {rate_hz!r}")
        self.rate_hz = float(rate_hz)
        self.realtime = bool(realtime)
        self.clock = clock
        self.sleep = sleep
        self.t0: float | None = None
        self.idle = IdleWindow(clock)

    def capture_time(self, index: int) -> float:
        """Clock time at which frame ``index`` is captured (real time only, after the first frame)."""
        assert self.t0 is not None
        return self.t0 + index / self.rate_hz

    def next_frame(self, last_index: int | None) -> tuple[int, float]:
        """Index of the frame to process after ``last_index`` (None: the first) and its capture time on ``clock``."""
        now = self.clock()
        if not self.realtime:
            return (0 if last_index is None else last_index + 1), now
        if self.t0 is None or last_index is None:
            if self.t0 is None:
                self.t0 = now
            newest = int(math.floor((now - self.t0) * self.rate_hz + 1e-9))
            return newest, self.capture_time(newest)
        wanted = last_index + 1
        newest = int(math.floor((now - self.t0) * self.rate_hz + 1e-9))
        if newest >= wanted:
            return newest, self.capture_time(newest)
        due = self.capture_time(wanted)
        if now < due:
            self.idle.open(due)
            try:
                while now < due:
                    self.sleep(due - now)
                    now = self.clock()
            finally:
                self.idle.close()
        # Woken late (a loaded machine): the newest frame still wins.
        newest = max(wanted, int(math.floor((now - self.t0) * self.rate_hz + 1e-9)))
        return newest, self.capture_time(newest)
