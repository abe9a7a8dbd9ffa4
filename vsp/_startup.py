"""Ctrl-C while the ``vsp`` command starts (importing numpy, OpenCV, the native module): one line and exit 130.

A KeyboardInterrupt raised inside an import can surface as anything (numpy turns it into an ImportError), so the
command defers SIGINT while it imports: :func:`defer_sigint` (first thing ``vsp/__init__.py`` does, only when the
process is the ``vsp`` command) records it, :func:`end_of_startup` (once the command's modules are imported)
restores the handler and, if Ctrl-C came meanwhile, ends the process. Importing vsp as a library changes nothing.
Only the standard library is used here.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from types import FrameType

_received: list[int] = []
_previous: object = None
_deferred = False


def is_cli() -> bool:
    """True when this process is the ``vsp`` command (``vsp ...`` or ``python -m vsp ...``)."""
    argv = list(getattr(sys, "orig_argv", sys.argv))
    if os.path.basename(sys.argv[0] if sys.argv else "") == "vsp":
        return True
    return any(a == "-m" and b == "vsp" for a, b in zip(argv, argv[1:], strict=False))


def _record(signum: int, frame: FrameType | None) -> None:
    _received.append(signum)


def defer_sigint() -> None:
    """Record SIGINT instead of raising, until :func:`end_of_startup` (main thread, default handler only)."""
    global _previous, _deferred
    if _deferred or threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return
    _previous = signal.signal(signal.SIGINT, _record)
    _deferred = True


def end_of_startup() -> None:
    """Put SIGINT back; a Ctrl-C received while starting ends the process now: one line, exit status 130."""
    global _deferred
    if not _deferred:
        return
    signal.signal(signal.SIGINT, _previous)  # type: ignore[arg-type]
    _deferred = False
    if _received:
        sys.stderr.write("vsp: interrupted\n")
        sys.stderr.flush()
        raise SystemExit(130)
