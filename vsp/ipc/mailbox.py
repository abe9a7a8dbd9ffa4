"""The command mailbox: the controller's latest velocity command for the robot, and the robot's state, in shared memory.

Latest wins: the controller overwrites the one command slot each frame (there is no queue to fall behind in); the
robot side (the simulated world, or a driver of a real arm, see ``vsp/robot/logging_driver.py``) reads it whenever
it likes and acts on the newest. Layout of the block (every field an aligned 8-byte value, one writer each):

controller -> robot (seqlock ``command_seq``: odd while the controller writes)
    ``count`` (commands sent, 1, 2, ...), ``velocity`` (vx, vy, vz, wx, wy, wz; m/s, rad/s, camera frame),
    ``sent_wall`` (``time.perf_counter()`` when sent: CLOCK_MONOTONIC, the same in every process of the machine),
    ``frame`` (the index of the frame the command answers), ``dt`` (the frame period), ``stop`` (1: the run is
    over, bring the robot to rest and end).
robot -> controller (seqlock ``state_seq``)
    ``applied`` (the ``count`` of the last command executed), ``velocity_now`` (what the robot executes now: zero
    after a stop or a watchdog trip), ``watchdog_trips``, ``watchdog_engaged``, ``heartbeat_wall``, ``time``
    (the robot's simulated time, s), ``cMo`` and ``wMc`` (when the robot knows them: a simulator), ``path_length_m``.

A robot must hold a watchdog: no fresh command (a new ``count``) for a few periods and it commands zero velocity
(the world's is ``robot.watchdog_periods`` of the scenario), as a robot controller does when its client stops.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np
from numpy.typing import NDArray

from vsp.ipc.shm import SharedBlock, unique_name

_BYTES = 4096
_MAGIC = 0x7673_706D_6169_6C31  # "vspmail1"
# int64 fields
_I_MAGIC, _I_CSEQ, _I_COUNT, _I_FRAME, _I_STOP, _I_SSEQ, _I_APPLIED, _I_TRIPS, _I_ENGAGED, _I_HAS_POSE = range(10)
_I_ROBOT_PID = 10
# float64 fields (second half)
_F_V, _F_SENT, _F_DT = 0, 6, 7
_F_VNOW, _F_HEART, _F_TIME, _F_PATH, _F_CMO, _F_WMC = 16, 22, 23, 24, 32, 48


@dataclasses.dataclass(frozen=True)
class MailboxCommand:
    """One command as the robot reads it (``count`` 0: none sent yet)."""

    count: int
    velocity: NDArray[np.float64]
    sent_wall: float
    frame: int
    dt: float
    stop: bool


@dataclasses.dataclass(frozen=True)
class RobotState:
    """What the robot side last said about itself."""

    applied: int
    velocity_now: NDArray[np.float64]
    watchdog_trips: int
    watchdog_engaged: bool
    heartbeat_wall: float
    time: float
    cMo: NDArray[np.float64] | None
    wMc: NDArray[np.float64] | None
    path_length_m: float


def _wait(deadline: float | None, timeout_s: float, what: str) -> float:
    now = time.perf_counter()
    if deadline is None:
        return now + timeout_s
    if now > deadline:
        raise RuntimeError(f"command mailbox: {what} for {timeout_s:g} s")
    time.sleep(0)
    return deadline


class CommandMailbox:
    """The mailbox (see the module docstring). :meth:`create` in the controller's process, :meth:`attach` by name
    in the robot's."""

    def __init__(self, block: SharedBlock) -> None:
        self.block = block
        self._i = block.array(np.int64, (_BYTES // 16,), 0)
        self._f = block.array(np.float64, (_BYTES // 16,), _BYTES // 2)

    @classmethod
    def create(cls, prefix: str = "vsp-mailbox") -> "CommandMailbox":
        box = cls(SharedBlock(unique_name(prefix), _BYTES, create=True))
        box._i[_I_MAGIC] = _MAGIC
        return box

    @classmethod
    def attach(cls, name: str) -> "CommandMailbox":
        box = cls(SharedBlock(name))
        if int(box._i[_I_MAGIC]) != _MAGIC:
            box.block.close()
            raise ValueError(f"shared block {name} is not a vsp command mailbox")
        return box

    @property
    def name(self) -> str:
        return self.block.name

    def unlink(self) -> None:
        self.block.unlink()

    def close(self) -> None:
        self._i = self._f = None  # type: ignore[assignment]
        self.block.close()

    # -- controller side -------------------------------------------------------------------------------------------
    def send(self, velocity: NDArray[np.float64], frame: int, dt: float, stop: bool = False) -> int:
        """Post a command (latest wins); returns its count."""
        i, f = self._i, self._f
        s = int(i[_I_CSEQ])
        i[_I_CSEQ] = s + 1
        f[_F_V:_F_V + 6] = velocity
        f[_F_SENT], f[_F_DT] = time.perf_counter(), dt
        i[_I_FRAME], i[_I_STOP] = frame, int(stop)
        count = int(i[_I_COUNT]) + 1
        i[_I_COUNT] = count
        i[_I_CSEQ] = s + 2
        return count

    def stop(self, frame: int = -1) -> int:
        """Zero velocity and the end of the run."""
        return self.send(np.zeros(6), frame, 0.0, stop=True)

    def state(self, timeout_s: float = 2.0) -> RobotState:
        """The robot's last published state (RuntimeError when no consistent read in ``timeout_s``: the robot side
        stopped in the middle of writing it)."""
        i, f = self._i, self._f
        deadline = None
        while True:
            s1 = int(i[_I_SSEQ])
            if s1 & 1:  # being written: let the writer finish (it may have been descheduled mid-write)
                deadline = _wait(deadline, timeout_s, "the robot state kept changing while read")
                continue
            has = int(i[_I_HAS_POSE])
            st = RobotState(
                applied=int(i[_I_APPLIED]), velocity_now=f[_F_VNOW:_F_VNOW + 6].copy(),
                watchdog_trips=int(i[_I_TRIPS]), watchdog_engaged=bool(i[_I_ENGAGED]),
                heartbeat_wall=float(f[_F_HEART]), time=float(f[_F_TIME]),
                cMo=f[_F_CMO:_F_CMO + 16].reshape(4, 4).copy() if has & 1 else None,
                wMc=f[_F_WMC:_F_WMC + 16].reshape(4, 4).copy() if has & 2 else None,
                path_length_m=float(f[_F_PATH]),
            )
            if int(i[_I_SSEQ]) == s1:
                return st
            deadline = _wait(deadline, timeout_s, "the robot state kept changing while read")

    # -- robot side ------------------------------------------------------------------------------------------------
    def command(self, spins: int = 1000) -> MailboxCommand | None:
        """The newest command (count 0: none yet); None when the controller is in the middle of writing one (a
        controller stopped there must not stop the robot side: it reads again at its next poll)."""
        i, f = self._i, self._f
        for _ in range(spins):
            s1 = int(i[_I_CSEQ])
            if s1 & 1:
                continue
            cmd = MailboxCommand(
                count=int(i[_I_COUNT]), velocity=f[_F_V:_F_V + 6].copy(), sent_wall=float(f[_F_SENT]),
                frame=int(i[_I_FRAME]), dt=float(f[_F_DT]), stop=bool(i[_I_STOP]),
            )
            if int(i[_I_CSEQ]) == s1:
                return cmd
        return None

    def command_count(self) -> int:
        """Commands sent so far (cheap: one read; a new value means a fresh command)."""
        return int(self._i[_I_COUNT])

    def publish_state(
        self,
        applied: int,
        velocity_now: NDArray[np.float64],
        watchdog_trips: int,
        watchdog_engaged: bool,
        sim_time: float,
        cMo: NDArray[np.float64] | None = None,
        wMc: NDArray[np.float64] | None = None,
        path_length_m: float = float("nan"),
    ) -> None:
        i, f = self._i, self._f
        s = int(i[_I_SSEQ])
        i[_I_SSEQ] = s + 1
        i[_I_APPLIED], i[_I_TRIPS], i[_I_ENGAGED] = applied, watchdog_trips, int(watchdog_engaged)
        f[_F_VNOW:_F_VNOW + 6] = velocity_now
        f[_F_HEART], f[_F_TIME], f[_F_PATH] = time.perf_counter(), sim_time, path_length_m
        if cMo is not None:
            f[_F_CMO:_F_CMO + 16] = np.asarray(cMo).reshape(16)
        if wMc is not None:
            f[_F_WMC:_F_WMC + 16] = np.asarray(wMc).reshape(16)
        i[_I_HAS_POSE] = (1 if cMo is not None else 0) | (2 if wMc is not None else 0)
        i[_I_SSEQ] = s + 2
