"""Frame sources of the simulation: the rendered camera and the ideal (analytic) one, both looking through the
simulated robot's current pose.

Frame ``j`` is captured at simulated time ``j / rate_hz``. Before rendering it, the source lets the robot run up to
that time (:meth:`SimulatedRobot.advance_to`): when frames are dropped in real time, the robot keeps executing the
last command over the frames it missed, as a velocity-controlled robot does. In batch mode no frame is dropped and
the run is deterministic; in real time it is deterministic too as long as no frame is dropped.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from vsp.robot.simulated import SimulatedRobot
from vsp.source.base import FrameClock
from vsp.source.frame import Frame
from vsp.source.synthetic import SyntheticCamera

if TYPE_CHECKING:
    from vsp.ipc.ring import FrameRing


class _SimulatedSource:
    live = False
    simulated = True

    def __init__(self, robot: SimulatedRobot, rate_hz: float, clock: FrameClock | None) -> None:
        self.robot = robot
        self.rate_hz = float(rate_hz)
        self.dt = 1.0 / rate_hz
        self.clock = clock if clock is not None else FrameClock(rate_hz, realtime=False)
        self._last: int | None = None

    def _next(self) -> tuple[int, float, float]:
        index, capture_wall = self.clock.next_frame(self._last)
        self._last = index
        t = index * self.dt
        self.robot.advance_to(t)
        return index, t, capture_wall

    def close(self) -> None:
        """Nothing to release."""


class RenderedSource(_SimulatedSource):
    """Renders what the camera carried by ``robot`` sees.

    Parameters
    ----------
    robot:
        The simulated robot carrying the camera.
    camera:
        The renderer.
    rate_hz:
        Camera frame rate (simulated time step).
    clock:
        Pacing: ``FrameClock(rate_hz, realtime=True)`` for a camera paced by the wall clock; default batch.
    """

    def __init__(
        self, robot: SimulatedRobot, camera: SyntheticCamera, rate_hz: float, clock: FrameClock | None = None
    ) -> None:
        super().__init__(robot, rate_hz, clock)
        self.camera = camera
        self.ring: FrameRing | None = None
        self._held: tuple[int, int] | None = None

    def draw_into(self, ring: FrameRing) -> None:
        """Draw every frame into a free slot of ``ring`` (the recording ring of a run whose recorder is its own
        process: the recorder reads the pixels where they were drawn, never a copy), held for the recorder
        (:meth:`take_slot`). A frame finding no free slot is drawn into a new array instead."""
        self.ring = ring

    def grab(self) -> Frame:
        index, t, capture_wall = self._next()
        cMo = self.robot.target_pose()
        ring = self.ring
        if ring is not None:
            self._release_held()
            k = ring.begin_write()
            if k is not None:
                pixels = ring.pixels(k)
                self.camera.render(cMo, out=pixels)
                g = ring.publish(k, index, t, capture_wall, cMo)
                ring.claim(k, g)  # held: the slot is not drawn over until the recorder (or the next grab) lets go
                self._held = (k, g)
                image = pixels.view()
                image.flags.writeable = False  # the recorded pixels: the tracker reads them, nothing writes them
                return Frame(index, t, image, cMo, capture_wall)
        return Frame(index, t, self.camera.render(cMo), cMo, capture_wall)

    def take_slot(self) -> tuple[int, int] | None:
        """The current frame's slot ``(slot, generation)``, handed over (None: not drawn into the ring)."""
        held, self._held = self._held, None
        return held

    def _release_held(self) -> None:
        if self._held is not None and self.ring is not None:  # not handed to the recorder: free again
            self.ring.release(*self._held)
        self._held = None

    def close(self) -> None:
        """Release the slot of a frame not handed over (the ring belongs to the run)."""
        self._release_held()


class IdealSource(_SimulatedSource):
    """No image: the tracker stage projects the model analytically from the true pose (``features = "ideal"``)."""

    def __init__(self, robot: SimulatedRobot, rate_hz: float, clock: FrameClock | None = None) -> None:
        super().__init__(robot, rate_hz, clock)

    def grab(self) -> Frame:
        index, t, capture_wall = self._next()
        return Frame(index, t, None, self.robot.target_pose(), capture_wall)


__all__ = ["IdealSource", "RenderedSource"]
