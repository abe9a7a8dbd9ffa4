"""The frame ring: N slots of frames in shared memory, written by one producer and read in place by other processes.

A slot holds one frame: its pixels (``height x width`` uint8) and a header (frame index, simulated time, capture
time, the time it became available, ground-truth ``cMo`` and ``wMc`` when known). Every header field and the pixels
are written by the producer only; three ownership fields per slot are written by one process each:

``claimed`` (the consumer: the controller)
    the generation of the frame the consumer took from this slot;
``released_c`` (the consumer) and ``released_r`` (the recorder)
    the generation they are done with.

A slot is *held* while ``claimed > max(released_c, released_r)``: the producer never writes a held slot, nor the
slot of the newest frame. Frames are numbered by a generation ``g`` (1, 2, ...: the producer's publication count).

Seqlock: the producer makes the slot's ``seq`` odd before it writes and even (+2) when the frame is complete, so a
reader that reads ``seq``, the frame, then ``seq`` again, and finds the same even value, read a whole frame; the
readers here check that before and after every use (:meth:`FrameRing.claim_latest`, :meth:`FrameRing.valid`), so a
torn frame is never used. Claim against write (both sides store, :func:`~vsp.ipc.shm.fence`, then load the other's
field): the consumer stores ``claimed`` and then checks ``seq``; the producer makes ``seq`` odd and then checks
``claimed``, backing off when a claim appeared. One of the two always sees the other.

Sizing: the ring holds the frames the recorder has not serialized yet (at most the recording queue's bound), the
consumer's current frame, the newest frame and the one being written: ``queue_frames + 3`` slots
(:func:`slots_for_queue`).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np
from numpy.typing import NDArray

from vsp.ipc.shm import SharedBlock, fence, unique_name

_MAGIC = 0x7673_7072_696E_6731  # "vspring1"
_SLOT_FACTOR = 1 << 20  # latest = generation * _SLOT_FACTOR + slot
MAX_SLOTS = _SLOT_FACTOR - 1
_HEADER_BYTES = 4096

# Global header, int64 fields.
_I_MAGIC, _I_SLOTS, _I_WIDTH, _I_HEIGHT, _I_LATEST = 0, 1, 2, 3, 4
_I_PRODUCER_PID, _I_PRODUCER_STATE, _I_PUBLISHED, _I_SKIPPED, _I_RECORDED, _I_ENDED = 5, 6, 7, 8, 9, 10
_I_LATE, _I_END_REASON = 11, 12
# Global header, float64 fields (second half of the header).
_F_T0, _F_RATE, _F_HEARTBEAT, _F_ACQUISITION, _F_ACQUIRE_TIMEOUT = 0, 1, 2, 3, 4

# Producer states.
STARTING, RUNNING, STOPPED = 0, 1, 2
# Why the producer ended the stream (``end_of_stream``): it was told to / its frames ran out; or no command answered
# the acquisition frame in time (the paced world, docs/realtime.md).
END_NORMAL, END_NOT_ACQUIRED = 0, 1

_INT_FIELDS = ("seq", "gen", "index", "has_pose", "claimed", "released_c", "released_r")
_FLOAT_FIELDS = ("t", "capture_wall", "available_wall")


def slots_for_queue(queue_frames: int, frame_bytes: int = 0, queue_bytes: int | None = None) -> int:
    """Ring slots for a recording queue bounded at ``queue_frames`` frames (and ``queue_bytes`` image bytes)."""
    frames = int(queue_frames)
    if queue_bytes is not None and frame_bytes > 0:
        frames = min(frames, max(1, int(queue_bytes) // int(frame_bytes)))
    return max(1, frames) + 3


@dataclasses.dataclass(frozen=True)
class RingSpec:
    """What another process needs to attach to a ring (picklable)."""

    name: str
    n_slots: int
    width: int
    height: int


@dataclasses.dataclass(frozen=True)
class SlotFrame:
    """A frame read from the ring: where it is (``slot``, ``gen``), its header and a read-only view of its pixels
    (valid while the frame is held; check :meth:`FrameRing.valid` after using it)."""

    slot: int
    gen: int
    index: int
    t: float
    capture_wall: float
    available_wall: float
    image: NDArray[np.uint8] | None
    cMo: NDArray[np.float64] | None
    wMc: NDArray[np.float64] | None


class RingClosed(RuntimeError):
    """The producer has stopped and will publish no more frames."""


class FrameRing:
    """Frames in shared memory (see the module docstring for the protocol).

    Use :meth:`create` in the owning process and :meth:`attach` (with :attr:`spec`) in the others.
    """

    def __init__(self, block: SharedBlock, n_slots: int, width: int, height: int) -> None:
        self.block = block
        self.n_slots = int(n_slots)
        self.width = int(width)
        self.height = int(height)
        self.frame_bytes = self.width * self.height
        n = self.n_slots
        self._hi = block.array(np.int64, (_HEADER_BYTES // 16,), 0)
        self._hf = block.array(np.float64, (_HEADER_BYTES // 16,), _HEADER_BYTES // 2)
        offset = _HEADER_BYTES
        ints = []
        for _ in _INT_FIELDS:
            ints.append(block.array(np.int64, (n,), offset))
            offset += 8 * n
        self._seq, self._gen, self._index, self._has_pose, self._claimed, self._released_c, self._released_r = ints
        floats = []
        for _ in _FLOAT_FIELDS:
            floats.append(block.array(np.float64, (n,), offset))
            offset += 8 * n
        self._t, self._capture_wall, self._available_wall = floats
        self._cMo = block.array(np.float64, (n, 4, 4), offset)
        offset += 128 * n
        self._wMc = block.array(np.float64, (n, 4, 4), offset)
        offset += 128 * n
        offset = (offset + 63) // 64 * 64
        self._pixels = block.array(np.uint8, (n, self.height, self.width), offset)
        self._generation = 0

    # -- set-up ----------------------------------------------------------------------------------------------------
    @staticmethod
    def nbytes(n_slots: int, width: int, height: int) -> int:
        """Size of the shared block for this ring."""
        per_slot = 8 * (len(_INT_FIELDS) + len(_FLOAT_FIELDS)) + 256
        head = (_HEADER_BYTES + per_slot * n_slots + 63) // 64 * 64
        return head + max(1, n_slots * width * height)

    @classmethod
    def create(cls, n_slots: int, width: int, height: int, prefix: str = "vsp-ring") -> "FrameRing":
        """A new ring of ``n_slots`` frames of ``width x height`` pixels (0 x 0: headers only, no images)."""
        if not 1 <= n_slots <= MAX_SLOTS:
            raise ValueError(f"frame ring: n_slots must be in 1..{MAX_SLOTS}, got {n_slots}")
        if width < 0 or height < 0:
            raise ValueError(f"frame ring: frame size must be >= 0, got {width}x{height}")
        block = SharedBlock(unique_name(prefix), cls.nbytes(n_slots, width, height), create=True)
        ring = cls(block, n_slots, width, height)
        ring._hi[_I_SLOTS], ring._hi[_I_WIDTH], ring._hi[_I_HEIGHT] = n_slots, width, height
        ring._hi[_I_LATEST] = -1
        ring._hi[_I_MAGIC] = _MAGIC
        return ring

    @classmethod
    def attach(cls, spec: RingSpec) -> "FrameRing":
        block = SharedBlock(spec.name)
        ring = cls(block, spec.n_slots, spec.width, spec.height)
        if int(ring._hi[_I_MAGIC]) != _MAGIC or int(ring._hi[_I_SLOTS]) != spec.n_slots:
            block.close()
            raise ValueError(f"shared block {spec.name} is not a frame ring of {spec.n_slots} slots")
        return ring

    @property
    def spec(self) -> RingSpec:
        return RingSpec(self.block.name, self.n_slots, self.width, self.height)

    def unlink(self) -> None:
        self.block.unlink()

    def close(self) -> None:
        """Unmap (this process's views go first)."""
        for name in (*_INT_FIELDS, *_FLOAT_FIELDS, "cMo", "wMc", "pixels", "hi", "hf"):
            self.__dict__.pop("_" + name, None)
        self.block.close()

    # -- producer --------------------------------------------------------------------------------------------------
    def set_producer(self, state: int, rate_hz: float = math.nan, t0: float = math.nan) -> None:
        """Say who produces and how (state STARTING / RUNNING / STOPPED, frame rate, capture time of frame 0)."""
        self._hi[_I_PRODUCER_PID] = os.getpid()
        if math.isfinite(rate_hz):
            self._hf[_F_RATE] = rate_hz
        if math.isfinite(t0):
            self._hf[_F_T0] = t0
        self._hf[_F_HEARTBEAT] = time.perf_counter()
        self._hi[_I_PRODUCER_STATE] = state

    def heartbeat(self) -> None:
        self._hf[_F_HEARTBEAT] = time.perf_counter()

    def count_late(self, frames: int) -> None:
        """The producer let ``frames`` frame times pass without capturing them (it could not run in time)."""
        self._hi[_I_LATE] += int(frames)

    def set_acquisition(self, seconds: float) -> None:
        """The producer's clock started ``seconds`` after frame 0 (the acquisition frame) was captured."""
        self._hf[_F_ACQUISITION] = seconds

    def end_of_stream(self, reason: int = END_NORMAL, acquire_timeout_s: float = math.nan) -> None:
        """The producer will publish nothing more (end of a file; the world stopping); ``reason``
        :data:`END_NOT_ACQUIRED`: no command answered the acquisition frame within ``acquire_timeout_s``."""
        if reason != END_NORMAL:
            self._hf[_F_ACQUIRE_TIMEOUT] = acquire_timeout_s
            self._hi[_I_END_REASON] = reason
        self._hi[_I_ENDED] = 1

    def _held(self, k: int) -> bool:
        return int(self._claimed[k]) > max(int(self._released_c[k]), int(self._released_r[k]))

    def begin_write(self) -> int | None:
        """Pick a slot to write the next frame into and mark it as being written; None when every slot is held
        (the recorder is a whole ring behind: the caller counts the frame as skipped)."""
        latest = int(self._hi[_I_LATEST])
        latest_slot = latest % _SLOT_FACTOR if latest >= 0 else -1
        # The free slot of lowest number: a run uses the few slots its recorder's lag needs, whose memory stays
        # mapped (and cached) in every process; going round all of them would fault a slot's pages in each frame.
        for k in range(self.n_slots):
            if k == latest_slot or self._held(k):
                continue
            s = int(self._seq[k])
            self._seq[k] = s + 1  # odd: being written
            fence()
            if self._held(k):  # a claim appeared meanwhile (of the frame that is still there): leave it
                self._seq[k] = s
                continue
            return k
        self._hi[_I_SKIPPED] += 1
        return None

    def pixels(self, k: int) -> NDArray[np.uint8]:
        """Writable view of slot ``k``'s pixels (between :meth:`begin_write` and :meth:`publish`)."""
        return self._pixels[k]

    def publish(
        self,
        k: int,
        index: int,
        t: float,
        capture_wall: float,
        cMo: NDArray[np.float64] | None = None,
        wMc: NDArray[np.float64] | None = None,
    ) -> int:
        """Complete slot ``k`` (its pixels written) with its header and make it the newest frame; returns its
        generation."""
        self._generation += 1
        g = self._generation
        self._index[k], self._t[k], self._capture_wall[k] = index, t, capture_wall
        if cMo is not None:
            self._cMo[k] = cMo
        if wMc is not None:
            self._wMc[k] = wMc
        self._has_pose[k] = (1 if cMo is not None else 0) | (2 if wMc is not None else 0)
        self._gen[k] = g
        self._available_wall[k] = time.perf_counter()
        self._seq[k] = int(self._seq[k]) + 1  # even again: complete
        self._hi[_I_LATEST] = g * _SLOT_FACTOR + k
        self._hi[_I_PUBLISHED] += 1
        return g

    def write(
        self,
        index: int,
        t: float,
        capture_wall: float,
        image: NDArray[np.uint8] | None,
        cMo: NDArray[np.float64] | None = None,
        wMc: NDArray[np.float64] | None = None,
    ) -> tuple[int, int] | None:
        """Copy one frame in (:meth:`begin_write`, pixels, :meth:`publish`); ``(slot, generation)`` or None when
        no slot is free."""
        k = self.begin_write()
        if k is None:
            return None
        if image is not None and self.frame_bytes:
            np.copyto(self._pixels[k], image)
        return k, self.publish(k, index, t, capture_wall, cMo, wMc)

    # -- consumer --------------------------------------------------------------------------------------------------
    def latest_generation(self) -> int:
        """Generation of the newest frame (0: none yet)."""
        latest = int(self._hi[_I_LATEST])
        return latest // _SLOT_FACTOR if latest >= 0 else 0

    def claim_latest(self, after: int = 0) -> SlotFrame | None:
        """Take the newest frame if it is newer than generation ``after``, holding its slot; None when there is none
        (yet). The frame is complete (never torn): the claim is checked against the producer's seqlock."""
        for _ in range(1000):
            latest = int(self._hi[_I_LATEST])
            if latest < 0:
                return None
            g, k = divmod(latest, _SLOT_FACTOR)
            if g <= after:
                return None
            self._claimed[k] = g
            fence()
            s1 = int(self._seq[k])
            if s1 & 1 or int(self._gen[k]) != g:  # being overwritten, or already: the newest moved on
                self._released_c[k] = g
                continue
            frame = self._read(k, g)
            if int(self._seq[k]) != s1:  # cannot happen while held; checked all the same
                self._released_c[k] = g
                continue
            return frame
        raise RuntimeError("frame ring: could not take a frame in 1000 tries (producer writing too fast?)")

    def _read(self, k: int, g: int) -> SlotFrame:
        has = int(self._has_pose[k])
        image = None
        if self.frame_bytes:
            image = self._pixels[k]
            image = image.view()
            image.flags.writeable = False
        return SlotFrame(
            slot=k, gen=g, index=int(self._index[k]), t=float(self._t[k]), capture_wall=float(self._capture_wall[k]),
            available_wall=float(self._available_wall[k]), image=image,
            cMo=self._cMo[k].copy() if has & 1 else None, wMc=self._wMc[k].copy() if has & 2 else None,
        )

    def read(self, k: int, g: int) -> SlotFrame:
        """The frame of generation ``g`` in slot ``k`` (held by its reader); ValueError when it is not there."""
        s1 = int(self._seq[k])
        if s1 & 1 or int(self._gen[k]) != g:
            raise ValueError(f"frame ring: slot {k} no longer holds frame generation {g}")
        return self._read(k, g)

    def valid(self, k: int, g: int) -> bool:
        """True when slot ``k`` still holds generation ``g``, complete (check after using a frame's view)."""
        return not (int(self._seq[k]) & 1) and int(self._gen[k]) == g

    def claim(self, k: int, g: int) -> None:
        """Hold slot ``k`` for generation ``g`` as the consumer (a producer handing its own frame to a recorder)."""
        self._claimed[k] = g

    def release(self, k: int, g: int) -> None:
        """The consumer is done with generation ``g`` of slot ``k``."""
        self._released_c[k] = g

    def release_recorded(self, k: int, g: int) -> None:
        """The recorder has serialized generation ``g`` of slot ``k``."""
        self._released_r[k] = g
        self._hi[_I_RECORDED] += 1

    # -- status ----------------------------------------------------------------------------------------------------
    @property
    def producer_state(self) -> int:
        return int(self._hi[_I_PRODUCER_STATE])

    @property
    def producer_pid(self) -> int:
        return int(self._hi[_I_PRODUCER_PID])

    @property
    def ended(self) -> bool:
        return bool(self._hi[_I_ENDED])

    @property
    def failure(self) -> str:
        """Why the producer ended the stream when that ends the run ("" when it ended normally or runs)."""
        if int(self._hi[_I_END_REASON]) == END_NOT_ACQUIRED:
            return (f"no command answered the acquisition frame (frame 0) within {self._hf[_F_ACQUIRE_TIMEOUT]:g} s: "
                    "the world ended the run")
        return ""

    @property
    def acquisition_s(self) -> float:
        """Seconds from frame 0's capture to the start of the producer's clock (nan: no acquisition)."""
        t = float(self._hf[_F_ACQUISITION])
        return t if t > 0.0 else math.nan

    @property
    def published(self) -> int:
        return int(self._hi[_I_PUBLISHED])

    @property
    def skipped(self) -> int:
        """Frames the producer could not write because every slot was held."""
        return int(self._hi[_I_SKIPPED])

    @property
    def late(self) -> int:
        """Frame times the producer let pass without capturing them (:meth:`count_late`)."""
        return int(self._hi[_I_LATE])

    @property
    def recorded(self) -> int:
        """Frames the recorder has released."""
        return int(self._hi[_I_RECORDED])

    @property
    def rate_hz(self) -> float:
        return float(self._hf[_F_RATE])

    @property
    def t0(self) -> float:
        return float(self._hf[_F_T0])

    @property
    def heartbeat_wall(self) -> float:
        return float(self._hf[_F_HEARTBEAT])

    def held_slots(self) -> int:
        return sum(self._held(k) for k in range(self.n_slots))
