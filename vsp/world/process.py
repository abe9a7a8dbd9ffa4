"""The world as its own process: the controller's handle on it.

:class:`WorldProcess` creates the shared frame ring, the command mailbox and the two semaphores, starts
:func:`~vsp.world.simulated_world.run_world` in a fresh interpreter (``spawn``: nothing of the controller's state,
threads or native libraries is inherited) and waits until it runs. The controller then reads frames through
:class:`~vsp.source.ring.RingSource` and commands the robot through :class:`~vsp.robot.mailbox.MailboxRobot`.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import os
import signal
import time
from multiprocessing.process import BaseProcess

from vsp.ipc.mailbox import CommandMailbox
from vsp.ipc.ring import RUNNING, STOPPED, FrameRing
from vsp.ipc.shm import Signal, unique_name
from vsp.scenario import Scenario
from vsp.world.simulated_world import ACQUIRE_TIMEOUT_S, WorldConfig, run_world

log = logging.getLogger(__name__)

_START_TIMEOUT_S = 60.0


def describe_exit(proc: BaseProcess) -> str:
    """How a child process ended, in words ("killed by SIGKILL", "exited with code 1")."""
    code = proc.exitcode
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exited with code {code}"


class WorldProcess:
    """The simulated world (robot + synthetic camera) in its own process.

    Parameters
    ----------
    scenario:
        The run.
    n_slots:
        Frame ring slots (:func:`~vsp.ipc.ring.slots_for_queue` of the recording queue's bound).
    supersample:
        Samples per pixel and axis of the synthetic camera.
    lockstep:
        Batch (the next frame after the last frame's command) instead of paced by the wall clock.
    max_frames:
        The world ends after this many frames (None: when the controller says).
    cpus:
        The CPUs the world process runs on (:mod:`vsp.ipc.placement`; None: any).
    trace:
        Where the world writes its per-frame trace when it ends (``WorldConfig.trace``; empty: none).
    acquire_timeout_s:
        Paced: how long the world waits for the command answering the acquisition frame (frame 0) before it ends
        the run (``WorldConfig.acquire_timeout_s``).
    """

    def __init__(
        self,
        scenario: Scenario,
        n_slots: int,
        supersample: int = 4,
        lockstep: bool = False,
        max_frames: int | None = None,
        cpus: tuple[int, ...] | None = None,
        trace: str = "",
        acquire_timeout_s: float = ACQUIRE_TIMEOUT_S,
    ) -> None:
        cam = scenario.camera
        rendered = scenario.features == "rendered"
        self.ring = FrameRing.create(n_slots, cam.width if rendered else 0, cam.height if rendered else 0)
        self.mailbox = CommandMailbox.create()
        self.frame_signal = Signal(unique_name("vsp-frame"), create=True)
        self.command_signal = Signal(unique_name("vsp-command"), create=True)
        self.applied_signal = Signal(unique_name("vsp-applied"), create=True)
        self.lockstep = lockstep
        self.config = WorldConfig(
            scenario=scenario.to_dict(), ring=self.ring.spec, mailbox=self.mailbox.name,
            frame_signal=self.frame_signal.name, command_signal=self.command_signal.name,
            applied_signal=self.applied_signal.name, supersample=supersample,
            lockstep=lockstep, parent_pid=os.getpid(), max_frames=max_frames, cpus=cpus,
            trace=trace, acquire_timeout_s=acquire_timeout_s,
        )
        self.process: BaseProcess = mp.get_context("spawn").Process(
            target=run_world, args=(self.config,), name="vsp-world", daemon=True
        )
        self._started = False

    def start(self) -> None:
        """Start the process (returns at once; :meth:`wait_running` waits for its first frame time)."""
        self.process.start()
        self._started = True

    def wait_running(self, timeout_s: float = _START_TIMEOUT_S) -> None:
        """Wait until the world runs (its camera built, frame 0 due); RuntimeError when it died first."""
        deadline = time.perf_counter() + timeout_s
        while self.ring.producer_state != RUNNING:
            if self.ring.producer_state == STOPPED or not self.process.is_alive():
                raise RuntimeError(f"the world process ended while starting ({describe_exit(self.process)})")
            if time.perf_counter() > deadline:
                raise RuntimeError(f"the world process did not start within {timeout_s:g} s")
            time.sleep(0.005)

    def unlink(self) -> None:
        """Remove the shared names (every process has attached: the memory lives while mapped)."""
        for thing in (self.ring, self.mailbox, self.frame_signal, self.command_signal, self.applied_signal):
            thing.unlink()

    @property
    def alive(self) -> bool:
        return self.process.is_alive()

    def describe(self) -> str:
        """How the process ended, and why when the world ended the run itself (e.g. frame 0 never answered)."""
        why = self.ring.failure
        return f"{describe_exit(self.process)}: {why}" if why else describe_exit(self.process)

    def stop(self, timeout_s: float = 5.0) -> None:
        """Ask the world to stop the robot and end, wait for it (killed after ``timeout_s``); safe to call twice."""
        if not self._started:
            return
        if self.process.is_alive():
            self.mailbox.stop()
            self.command_signal.post()
            self.process.join(timeout_s)
            if self.process.is_alive():
                log.error("the world process did not stop within %g s: killed", timeout_s)
                self.process.kill()
                self.process.join(1.0)

    def close(self) -> None:
        """Stop, unlink and unmap everything."""
        try:
            self.stop()
        finally:
            self.unlink()
            for sig in (self.frame_signal, self.command_signal, self.applied_signal):
                sig.close()
            self.mailbox.close()
            self.ring.close()

    @property
    def t0(self) -> float:
        t0 = self.ring.t0
        return t0 if t0 != 0.0 else math.nan
