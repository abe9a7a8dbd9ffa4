"""The robot as the controller sees it when the robot runs elsewhere: commands go into the command mailbox.

:class:`MailboxRobot` implements the :class:`~vsp.robot.base.Robot` protocol over a
:class:`~vsp.ipc.mailbox.CommandMailbox`: ``send_velocity`` posts the command (latest wins; the robot side
applies it when it reads it, and its watchdog stops the robot when commands stop coming), ``target_pose`` returns
the pose the robot side last published (the simulated world knows it; a real arm's driver may not), ``stop`` posts
zero velocity with the end-of-run flag.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from vsp.ipc.mailbox import CommandMailbox
from vsp.ipc.shm import Signal


class RobotFailed(RuntimeError):
    """The robot side is gone (its process died)."""


class MailboxRobot:
    """Velocity commands into a mailbox.

    Parameters
    ----------
    mailbox:
        The mailbox (created by this process).
    signal:
        Posted after each command (the world waits on it in lockstep).
    lockstep:
        Batch: the pose returned after a command is the one the command led to (the robot side has applied it for
        one period); the robot side posts ``applied_signal`` once it has.
    robot_failure:
        Returns why the robot side is gone, or None while it runs.
    """

    def __init__(
        self,
        mailbox: CommandMailbox,
        signal: Signal | None = None,
        lockstep: bool = False,
        robot_failure: Callable[[], str | None] = lambda: None,
        applied_signal: Signal | None = None,
    ) -> None:
        self.mailbox = mailbox
        self.signal = signal
        self.lockstep = lockstep
        self.robot_failure = robot_failure
        self.applied_signal = applied_signal
        self.frame = -1  # index of the frame the next command answers (set by the driver)
        self._count = 0
        self._stopped = False

    def send_velocity(self, v: NDArray[np.float64], dt: float) -> None:
        v = np.asarray(v, dtype=float).reshape(6)
        if not np.all(np.isfinite(v)):
            raise ValueError(f"velocity command is not finite: {v}")
        self._count = self.mailbox.send(v, self.frame, dt)
        if self.signal is not None:
            self.signal.post()

    def _wait_applied(self, timeout_s: float = 10.0) -> None:
        deadline = time.perf_counter() + timeout_s
        while self.mailbox.state().applied < self._count:
            why = self.robot_failure()
            if why is not None:
                raise RobotFailed(f"the robot (world process) died ({why})")
            if time.perf_counter() > deadline:
                raise RobotFailed(f"the robot (world process) did not apply a command within {timeout_s:g} s")
            if self.applied_signal is not None:
                self.applied_signal.wait(0.05)
            else:
                time.sleep(2e-5)

    def target_pose(self) -> NDArray[np.float64] | None:
        if self.lockstep:
            self._wait_applied()
        return self.mailbox.state().cMo

    #: The camera pose at each frame's capture travels with the frame (the ring slot), not through the robot.
    wMc = None

    @property
    def path_length_m(self) -> float:
        p = self.mailbox.state().path_length_m
        return p if p != 0.0 or self._count else math.nan

    def stop(self) -> None:
        """Zero velocity and the end of the run (once)."""
        if not self._stopped:
            self._stopped = True
            self.mailbox.stop(self.frame)
            if self.signal is not None:
                self.signal.post()
