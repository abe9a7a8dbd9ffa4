"""A named POSIX shared-memory block mapped into this process, and the memory fence its users need.

The creating process names the block, the others attach to it by name; the creator unlinks the name once every
process has attached (the memory lives until the last mapping goes), so no crash of any process can leak a block.
No resource tracker is involved (unlike :mod:`multiprocessing.shared_memory` on Python 3.11, whose attaching
processes would unlink a block they do not own when they exit).

Cross-process ordering: every field the blocks share is an aligned 8-byte integer or float written by exactly one
process (single writer), so a read never sees half a write; the protocols that need a store to be visible before a
later load (the frame ring's claim) call :func:`fence`, a lock-prefixed instruction (a full barrier on x86-64).
"""

from __future__ import annotations

import logging
import mmap
import os
import secrets
import threading

import numpy as np
import posix_ipc

log = logging.getLogger(__name__)

_FENCE_LOCK = threading.Lock()


def fence() -> None:
    """A full memory barrier: the stores before it are visible to other processes before the loads after it
    (acquiring and releasing an uncontended lock executes a locked read-modify-write)."""
    _FENCE_LOCK.acquire()
    _FENCE_LOCK.release()


def unique_name(prefix: str) -> str:
    """A fresh block name (``/prefix-pid-random``)."""
    return f"/{prefix}-{os.getpid()}-{secrets.token_hex(4)}"


class SharedBlock:
    """``size`` bytes of named shared memory, mapped.

    Parameters
    ----------
    name:
        POSIX name (``/something``).
    size:
        Bytes (create) or None (attach: the block's own size).
    create:
        Create the block (it must not exist) instead of attaching to it.
    """

    def __init__(self, name: str, size: int | None = None, create: bool = False) -> None:
        self.name = name
        if create:
            if size is None or size <= 0:
                raise ValueError(f"shared block {name}: size must be > 0 bytes, got {size!r}")
            mem = posix_ipc.SharedMemory(name, posix_ipc.O_CREX, size=int(size))
        else:
            try:
                mem = posix_ipc.SharedMemory(name)
            except posix_ipc.ExistentialError:
                raise FileNotFoundError(f"shared block {name} does not exist (its owner ended?)") from None
        try:
            self.size = int(mem.size)
            self._map: mmap.mmap | None = mmap.mmap(mem.fd, self.size)
        finally:
            mem.close_fd()
        self.owner = create

    def array(self, dtype: np.dtype | type, shape: tuple[int, ...], offset: int) -> np.ndarray:
        """A numpy view of the block at byte ``offset``."""
        assert self._map is not None, "block closed"
        count = int(np.prod(shape)) if shape else 1
        return np.frombuffer(self._map, dtype=dtype, count=count, offset=offset).reshape(shape)

    def unlink(self) -> None:
        """Remove the name (mappings stay valid); safe to call twice or from any process."""
        try:
            posix_ipc.unlink_shared_memory(self.name)
        except posix_ipc.ExistentialError:
            pass

    def close(self) -> None:
        """Unmap (when no numpy view is left; otherwise the mapping goes with the last view)."""
        m, self._map = self._map, None
        if m is None:
            return
        try:
            m.close()
        except BufferError:
            log.debug("shared block %s: views still alive, unmapped when they go", self.name)


class Signal:
    """A named counting semaphore: one process posts (a frame published, a command sent), another waits for it.

    Parameters
    ----------
    name:
        POSIX name (``/something``).
    create:
        Create it (initial count 0) instead of attaching.
    """

    def __init__(self, name: str, create: bool = False) -> None:
        self.name = name
        if create:
            self._sem = posix_ipc.Semaphore(name, posix_ipc.O_CREX, initial_value=0)
        else:
            try:
                self._sem = posix_ipc.Semaphore(name)
            except posix_ipc.ExistentialError:
                raise FileNotFoundError(f"semaphore {name} does not exist (its owner ended?)") from None

    def post(self) -> None:
        self._sem.release()

    def wait(self, timeout_s: float) -> bool:
        """Wait for a post at most ``timeout_s``; False on timeout."""
        try:
            self._sem.acquire(max(0.0, timeout_s))
        except posix_ipc.BusyError:
            return False
        except posix_ipc.SignalError:  # interrupted by a signal (its Python handler has run): the caller looks again
            return False
        return True

    def unlink(self) -> None:
        try:
            posix_ipc.unlink_semaphore(self.name)
        except posix_ipc.ExistentialError:
            pass

    def close(self) -> None:
        try:
            self._sem.close()
        except posix_ipc.ExistentialError:
            pass
