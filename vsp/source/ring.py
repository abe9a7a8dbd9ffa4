"""Frames from a shared-memory frame ring: the simulated world's camera (or any producer) as a frame source.

:class:`RingSource` is a :class:`~vsp.source.base.FrameSource` like a camera: ``grab()`` returns the newest frame
the producer published (waiting for one if none is newer than the last), so the controller cannot tell the
simulated world from a real camera; a gap in the frame indices is frames dropped. The frame's image is a read-only
view of the ring slot, held (never overwritten) until the next ``grab()`` releases it or the frame is handed to the
recorder (:meth:`RingSource.take_slot`), which releases it once it has serialized it.
"""

from __future__ import annotations

import math
import time
from typing import Callable

from vsp.ipc.ring import FrameRing
from vsp.ipc.shm import Signal
from vsp.source.frame import Frame


class SourceFailed(RuntimeError):
    """The producer of the frames failed (its process died, or it stopped publishing)."""


class RingSource:
    """The newest frame of a :class:`~vsp.ipc.ring.FrameRing`.

    Parameters
    ----------
    ring:
        The ring (attached or created by this process).
    signal:
        Posted by the producer after each frame (waited on instead of polling).
    producer_failure:
        Returns why the producer is gone (e.g. "killed by SIGKILL"), or None while it runs.
    rate_hz:
        The producer's frame rate.
    simulated:
        True when the producer renders from the simulated robot (closed loop).
    frame_timeout_s:
        No new frame for this long while the producer runs: :class:`SourceFailed` (a stalled producer).
    start:
        Called at the first ``grab()``: tells a producer that waits for its consumer to start (the paced world
        then publishes frame 0, the acquisition frame, and starts its clock once frame 0 is answered).
    """

    live = False

    def __init__(
        self,
        ring: FrameRing,
        signal: Signal | None,
        producer_failure: Callable[[], str | None],
        rate_hz: float,
        simulated: bool = True,
        frame_timeout_s: float = 2.0,
        start: Callable[[], None] | None = None,
    ) -> None:
        self.ring = ring
        self.signal = signal
        self.producer_failure = producer_failure
        self.rate_hz = float(rate_hz)
        self.simulated = simulated
        self.frame_timeout_s = max(float(frame_timeout_s), 10.0 / rate_hz if rate_hz > 0 else 0.0)
        self._last_gen = 0
        self._held: tuple[int, int] | None = None
        self._start = start

    def grab(self) -> Frame | None:
        """The newest frame not yet returned; None when the producer has ended and nothing newer is left."""
        if self._start is not None:
            start, self._start = self._start, None
            start()
        self._release_held()
        deadline = time.perf_counter() + self.frame_timeout_s
        while True:
            f = self.ring.claim_latest(self._last_gen)
            if f is not None:
                break
            if self.ring.ended and self.ring.latest_generation() <= self._last_gen:
                if self.ring.failure:  # the producer ended the run (the paced world: frame 0 never answered)
                    raise SourceFailed(f"the frame producer (world process) ended: {self.ring.failure}")
                return None
            why = self.producer_failure()
            if why is not None:
                raise SourceFailed(f"the frame producer (world process) died ({why})")
            if time.perf_counter() > deadline:
                raise SourceFailed(f"no frame from the world process for {self.frame_timeout_s:g} s")
            if self.signal is not None:
                self.signal.wait(0.05)
            else:
                time.sleep(1e-4)
        self._last_gen = f.gen
        self._held = (f.slot, f.gen)
        return Frame(
            f.index, f.t, f.image, f.cMo, f.capture_wall if math.isfinite(f.capture_wall) else None,
            available_wall=f.available_wall,
        )

    def take_slot(self) -> tuple[int, int] | None:
        """Hand the current frame's slot over (to the recorder, which releases it): ``(slot, generation)``."""
        held, self._held = self._held, None
        return held

    def _release_held(self) -> None:
        if self._held is not None:
            k, g = self._held
            self._held = None
            if not self.ring.valid(k, g):  # the protocol forbids it: say so rather than use a wrong frame
                raise SourceFailed(f"frame ring: slot {k} was overwritten while the controller held it")
            self.ring.release(k, g)

    def close(self) -> None:
        """Release the frame held (the ring itself belongs to its owner)."""
        if self._held is not None:
            k, g = self._held
            self._held = None
            self.ring.release(k, g)
