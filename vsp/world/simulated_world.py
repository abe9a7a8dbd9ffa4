"""The simulated world: the simulated robot and the synthetic camera it carries, as a robot cell runs them.

:class:`World` is the cell's loop. It integrates the newest velocity command of the
:class:`~vsp.ipc.mailbox.CommandMailbox` (applied from the moment it is read, polled at least every millisecond),
renders frame ``j`` at its capture time ``t0 + j / rate`` and publishes it into the
:class:`~vsp.ipc.ring.FrameRing` with its capture time and its ground-truth pose; a frame whose time passed while
the world could not run (a stalled machine) is never rendered: the consumer sees the gap in the frame indices, as
with a camera. It holds a watchdog: no fresh command for ``watchdog_periods`` frame periods and the robot is
commanded zero velocity until the next fresh command. It ends when the controller asks (``stop`` in the mailbox),
when its parent process is gone (the robot stopped first), or after ``max_frames``.

**Acquisition** (paced, when the clock is not given: ``t0`` nan): the camera starts at the controller's go (its
first grab) with frame 0, the *acquisition frame*, rendered at the start pose and published untimed; the clock starts
when the command answering it is read: ``t0`` is that moment, frame ``j >= 1`` is captured at ``t0 + j / rate`` and
the robot executes frame 0's command for exactly one period before frame 1, as in batch. So the controller's first
full-frame search of the target, and every first call of its per-frame path, happen before any frame is due: none
can be dropped for it. A controller that does not answer frame 0 within ``acquire_timeout_s`` ends the run: the
ring's stream ends with that reason (:attr:`~vsp.ipc.ring.FrameRing.failure`), which the controller reports.

``lockstep`` (batch): frame ``j + 1`` is rendered after the command answering frame ``j`` was applied for exactly
one period, as the in-process batch loop does (deterministic, no clock, no watchdog).

The same code runs in-process for tests (a simulated clock and sleep) and as its own process
(:func:`run_world`, started by :class:`~vsp.world.process.WorldProcess`).
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import math
import os
import signal
import time
from typing import Any, Callable

import cv2
import numpy as np

from vsp.ipc.mailbox import CommandMailbox
from vsp.ipc.placement import apply_to_self, take_realtime_rank
from vsp.ipc.ring import END_NOT_ACQUIRED, RUNNING, STARTING, STOPPED, FrameRing, RingSpec
from vsp.ipc.shm import Signal
from vsp.pipeline.compose import build_camera
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario, scenario_from_dict
from vsp.source.synthetic import SyntheticCamera

log = logging.getLogger(__name__)

_POLL_S = 1e-3  # the mailbox is read at least this often while waiting for the next frame
#: How long the paced world waits for the command answering the acquisition frame (frame 0) before it ends the run.
ACQUIRE_TIMEOUT_S = 10.0


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """Everything the world process needs (picklable).

    Attributes
    ----------
    scenario:
        The scenario as plain data (:meth:`Scenario.to_dict`).
    ring, mailbox, frame_signal, command_signal, applied_signal:
        Names of the shared frame ring, the command mailbox, the semaphore the world posts after each frame, the
        one the controller posts after each command and the one the world posts once it applied a command
        (lockstep).
    supersample:
        Samples per pixel and axis of the synthetic camera.
    lockstep:
        Batch: render the next frame only after the command answering the last one.
    t0:
        ``time.perf_counter()`` time of frame 0's capture (paced); nan: the clock starts once the controller has
        answered the acquisition frame (see the module docstring).
    acquire_timeout_s:
        How long the paced world waits for the command answering the acquisition frame.
    parent_pid:
        The controller's process: when it is gone, the world stops the robot and ends.
    max_frames:
        End after this many frames (None: when told).
    cpus:
        The CPUs the world runs on (:mod:`vsp.ipc.placement`; None: any).
    trace:
        A ``.npy`` file to write, when the world ends, with one row per frame it captured in a paced run (see
        :attr:`World.trace`; for ``bench/bench_drops.py``); empty: none kept.
    """

    scenario: dict[str, Any]
    ring: RingSpec
    mailbox: str
    frame_signal: str
    command_signal: str
    applied_signal: str = ""
    supersample: int = 4
    lockstep: bool = False
    t0: float = math.nan
    acquire_timeout_s: float = ACQUIRE_TIMEOUT_S
    parent_pid: int = 0
    max_frames: int | None = None
    cpus: tuple[int, ...] | None = None
    trace: str = ""


#: The columns of :attr:`World.trace`.
TRACE_COLUMNS = ("index", "due", "woke", "render_start", "render_end", "render_cpu_s", "skipped_late_total")


class World:
    """The cell's loop (see the module docstring).

    Parameters
    ----------
    scenario, ring, mailbox:
        The run, where frames go, where commands come from.
    frame_signal, command_signal, applied_signal:
        Posted after each frame; waited for after each frame in lockstep (None: poll); posted after each command
        applied in lockstep.
    camera:
        The renderer (None: frames without an image, for ideal features).
    lockstep, t0, acquire_timeout_s, parent_pid, max_frames:
        As in :class:`WorldConfig`.
    clock, sleep:
        Time source and sleep (tests pass a simulated clock).
    keep_trace:
        Keep :attr:`trace`: per captured frame of a paced run, the :data:`TRACE_COLUMNS` (clock times; the
        render's thread CPU time), to tell a world that woke late or rendered slowly from a busy controller.
    """

    def __init__(
        self,
        scenario: Scenario,
        ring: FrameRing,
        mailbox: CommandMailbox,
        camera: SyntheticCamera | None,
        *,
        frame_signal: Signal | None = None,
        command_signal: Signal | None = None,
        applied_signal: Signal | None = None,
        lockstep: bool = False,
        t0: float = math.nan,
        acquire_timeout_s: float = ACQUIRE_TIMEOUT_S,
        parent_pid: int = 0,
        max_frames: int | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        keep_trace: bool = False,
    ) -> None:
        self.scenario = scenario
        self.trace: list[tuple[float, ...]] | None = [] if keep_trace else None
        self.ring, self.mailbox, self.camera = ring, mailbox, camera
        self.frame_signal, self.command_signal, self.applied_signal = frame_signal, command_signal, applied_signal
        self.rate_hz = scenario.camera.rate_hz
        self.period = 1.0 / self.rate_hz
        self.watchdog_s = scenario.safety.watchdog_periods * self.period
        self.lockstep = lockstep
        self.t0 = t0
        self.acquire_timeout_s = float(acquire_timeout_s)
        self.acquisition_s = math.nan  # frame 0's capture -> the clock's start (the command answering it read)
        self.parent_pid = parent_pid
        self.max_frames = max_frames
        self.clock, self.sleep = clock, sleep
        self.robot = SimulatedRobot(scenario.pose.initial.cMo)
        self.velocity = np.zeros(6)  # the command being executed
        self.applied = 0  # count of the last command read
        self.last_fresh: float = math.nan  # clock time the last fresh command was read
        self.watchdog_trips = 0
        self.watchdog_engaged = False
        self.frames = 0
        self.skipped = 0  # frame times that passed while the world could not run (never rendered)
        self.stop_reason = ""

    # -- commands --------------------------------------------------------------------------------------------------
    def _sim_time(self, now: float) -> float:
        return max(self.robot.time, now - self.t0)

    def poll(self, now: float) -> bool:
        """Read the mailbox and run the watchdog; False when the world must end (asked to, or orphaned)."""
        count = self.mailbox.command_count()
        cmd = self.mailbox.command() if count != self.applied else None
        if cmd is not None:
            self.robot.advance_to(self._sim_time(now))  # the previous command ran until now
            self.applied = cmd.count
            self.last_fresh = now
            if cmd.stop:
                self._set_velocity(np.zeros(6))
                self.stop_reason = "the controller ended the run"
                return False
            self._set_velocity(cmd.velocity)
            self.watchdog_engaged = False
        elif (
            not self.watchdog_engaged and math.isfinite(self.last_fresh) and now - self.last_fresh > self.watchdog_s
        ):
            self.robot.advance_to(self._sim_time(now))
            self._set_velocity(np.zeros(6))
            self.watchdog_engaged = True
            self.watchdog_trips += 1
            log.info(  # counted in the run summary (world.watchdog_trips); a real-time run on a loaded machine has many
                "world: no fresh command for %.1f ms (%d periods): robot commanded to zero velocity",
                (now - self.last_fresh) * 1e3, self.scenario.safety.watchdog_periods,
            )
        if self.parent_pid and os.getppid() != self.parent_pid:
            self.robot.advance_to(self._sim_time(now))
            self._set_velocity(np.zeros(6))
            self.stop_reason = "the controller process is gone"
            return False
        return True

    def _set_velocity(self, v: np.ndarray) -> None:
        self.velocity = np.array(v, dtype=float)
        self.robot.send_velocity(self.velocity, 0.0)  # held from now on
        self._publish_state()

    def _publish_state(self) -> None:
        self.mailbox.publish_state(
            self.applied, self.velocity, self.watchdog_trips, self.watchdog_engaged, self.robot.time,
            self.robot.target_pose(), self.robot.wMc, self.robot.path_length_m,
        )

    # -- frames ----------------------------------------------------------------------------------------------------
    def _render(self, index: int, capture: float) -> None:
        t = index * self.period
        self.robot.advance_to(t)
        cMo = self.robot.target_pose()
        k = self.ring.begin_write()
        if k is None:  # every slot held: the recorder is a whole ring behind (the controller ends such a run)
            self.skipped += 1
            return
        if self.camera is not None:
            self.camera.render(cMo, out=self.ring.pixels(k))  # drawn in its slot, never copied
        self.ring.publish(k, index, t, capture, cMo, self.robot.wMc)
        self.frames += 1
        self._publish_state()
        if self.frame_signal is not None:
            self.frame_signal.post()

    def run(self) -> str:
        """Run until told to stop; returns why it stopped."""
        self.ring.set_producer(RUNNING, self.rate_hz)  # ready
        self._publish_state()
        if not self.lockstep and self.command_signal is not None and not math.isfinite(self.t0):
            # Paced: the camera starts when the controller is ready for its first frame (it posts once).
            while not self.command_signal.wait(0.1):
                if self.parent_pid and os.getppid() != self.parent_pid:
                    self.stop_reason = "the controller process is gone"
                    self.ring.end_of_stream()
                    self.ring.set_producer(STOPPED)
                    return self.stop_reason
        acquire = not self.lockstep and not math.isfinite(self.t0)
        if not acquire:
            if not math.isfinite(self.t0):
                self.t0 = self.clock()
            self.ring.set_producer(RUNNING, self.rate_hz, self.t0)
        try:
            if self.lockstep:
                self._run_lockstep()
            elif not acquire or self._acquire():
                self._run_paced(1 if acquire else 0)
        finally:
            self.robot.stop()
            self.velocity = np.zeros(6)
            self._publish_state()
            self.ring.end_of_stream()
            self.ring.set_producer(STOPPED)
            if self.frame_signal is not None:
                self.frame_signal.post()  # wake a waiting consumer: it sees the end
        return self.stop_reason

    def _acquire(self) -> bool:
        """Publish frame 0 untimed and start the clock when the command answering it is read (True), or end: told
        to stop, orphaned, or no answer within ``acquire_timeout_s`` (False)."""
        capture = self.clock()
        cpu = time.thread_time()
        self._render(0, capture)
        if self.trace is not None:
            self.trace.append((0, capture, capture, capture, self.clock(), time.thread_time() - cpu, self.ring.late))
        self.ring.heartbeat()
        while True:
            now = self.clock()
            if self.mailbox.command_count() != self.applied:  # the answer to frame 0: the clock starts now
                self.t0 = now
                self.acquisition_s = now - capture
                self.ring.set_acquisition(self.acquisition_s)
                self.ring.set_producer(RUNNING, self.rate_hz, self.t0)
                return self.poll(now)
            if self.parent_pid and os.getppid() != self.parent_pid:
                self.stop_reason = "the controller process is gone"
                return False
            if now - capture > self.acquire_timeout_s:
                self.stop_reason = f"no command answered the acquisition frame within {self.acquire_timeout_s:g} s"
                self.ring.end_of_stream(END_NOT_ACQUIRED, self.acquire_timeout_s)
                log.error("world: %s: the run ends", self.stop_reason)
                return False
            wait = min(0.1, max(1e-4, capture + self.acquire_timeout_s - now))
            if self.command_signal is not None:
                self.command_signal.wait(wait)
            else:
                self.sleep(min(wait, _POLL_S))
            self.ring.heartbeat()

    def _run_paced(self, start: int) -> None:
        index = start
        while self.max_frames is None or self.frames + self.skipped < self.max_frames:
            due = self.t0 + index * self.period
            now = self.clock()
            while now < due:
                if not self.poll(now):
                    return
                self.sleep(min(due - now, _POLL_S))
                now = self.clock()
            if not self.poll(now):
                return
            newest = int(math.floor((now - self.t0) * self.rate_hz + 1e-9))
            if newest > index:  # woke late: the frames in between were never exposed
                self.skipped += newest - index
                self.ring.count_late(newest - index)
                index = newest
                due = self.t0 + index * self.period
            t_render, cpu_render = self.clock(), time.thread_time()
            self._render(index, due)
            if self.trace is not None:
                self.trace.append(
                    (index, due, now, t_render, self.clock(), time.thread_time() - cpu_render, self.ring.late)
                )
            self.ring.heartbeat()
            index += 1
        self.stop_reason = f"{self.max_frames} frames"

    def _run_lockstep(self) -> None:
        index = 0
        while self.max_frames is None or self.frames < self.max_frames:
            self._render(index, self.clock())
            while True:  # wait for the command answering this frame
                if self.command_signal is not None:
                    self.command_signal.wait(0.1)
                else:
                    self.sleep(1e-4)
                if self.parent_pid and os.getppid() != self.parent_pid:
                    self.stop_reason = "the controller process is gone"
                    return
                if self.mailbox.command_count() != self.applied:
                    cmd = self.mailbox.command()
                    if cmd is not None:  # else the controller is writing it: read again
                        break
            self.applied = cmd.count
            if cmd.stop:
                self.stop_reason = "the controller ended the run"
                return
            self.robot.send_velocity(cmd.velocity, self.period)  # zero-order hold for one period, as in-process
            self.velocity = cmd.velocity
            self._publish_state()
            if self.applied_signal is not None:
                self.applied_signal.post()
            index += 1
        self.stop_reason = f"{self.max_frames} frames"


def run_world(config: WorldConfig) -> None:
    """Entry point of the world process."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the controller's to handle: it stops the world
    take_realtime_rank("world")
    apply_to_self(config.cpus)
    if config.cpus is not None:
        cv2.setNumThreads(len(config.cpus))  # the renderer's threads: no more than the CPUs it may use
    scenario = scenario_from_dict(config.scenario)
    ring = FrameRing.attach(config.ring)
    mailbox = CommandMailbox.attach(config.mailbox)
    frame_signal, command_signal = Signal(config.frame_signal), Signal(config.command_signal)
    applied_signal = Signal(config.applied_signal) if config.applied_signal else None
    ring.set_producer(STARTING)
    camera = build_camera(scenario, scenario.target.model, config.supersample)
    world = World(
        scenario, ring, mailbox, camera, frame_signal=frame_signal, command_signal=command_signal,
        applied_signal=applied_signal,
        lockstep=config.lockstep, t0=config.t0, acquire_timeout_s=config.acquire_timeout_s,
        parent_pid=config.parent_pid, max_frames=config.max_frames,
        keep_trace=bool(config.trace),
    )
    gc.collect()
    gc.freeze()  # what was built so far lives for the whole run: out of the collector's way (as the controller does)
    reason = world.run()
    log.info("world: stopped (%s) after %d frames, %d skipped", reason, world.frames, world.skipped)
    if world.trace is not None:
        np.save(config.trace, np.asarray(world.trace, dtype=float).reshape(-1, len(TRACE_COLUMNS)))
    if config.parent_pid and os.getppid() != config.parent_pid:
        # The controller died, perhaps before it unlinked the names: remove them (unlinking twice is harmless).
        for thing in (ring, mailbox, frame_signal, command_signal, applied_signal):
            if thing is not None:
                thing.unlink()
