"""A live status line on stderr for long commands (``vsp run``, ``vsp reproduce``).

Shown only when stderr is a terminal and ``-q/--quiet`` is not given; redrawn in place (carriage return, erase to
the end of the line) a few times a second, and erased before the command prints its result, so that stdout and
logs stay clean. Nothing is written when stderr is a pipe or a file.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from typing import TextIO

from vsp.pipeline.driver import Progress

#: Seconds between redraws.
INTERVAL_S = 0.25
_ERASE = "\r\x1b[K"


class StatusLine:
    """One line of status on ``stream``, redrawn in place at most every ``interval_s``.

    Parameters
    ----------
    stream:
        Where to draw (stderr).
    enabled:
        False: draw nothing (``-q``). The line is also off when ``stream`` is not a terminal.
    interval_s:
        Smallest time between two redraws.
    """

    def __init__(self, stream: TextIO, enabled: bool = True, interval_s: float = INTERVAL_S) -> None:
        isatty = getattr(stream, "isatty", None)
        self.stream = stream
        self.enabled = bool(enabled and isatty is not None and isatty())
        self.interval_s = interval_s
        self._last = -math.inf
        self._shown = False
        self._lock = threading.Lock()

    def update(self, text: str, force: bool = False) -> None:
        """Draw ``text`` (unless the last redraw is more recent than the interval and not ``force``)."""
        if not self.enabled:
            return
        now = time.monotonic()
        if not force and now - self._last < self.interval_s:
            return
        with self._lock:
            self._last = now
            self.stream.write(_ERASE + text)
            self.stream.flush()
            self._shown = True

    def clear(self) -> None:
        """Erase the line (before the command prints anything else)."""
        with self._lock:
            if self._shown:
                self.stream.write(_ERASE)
                self.stream.flush()
                self._shown = False

    def __enter__(self) -> "StatusLine":
        return self

    def __exit__(self, *exc: object) -> None:
        self.clear()


def run_status(p: Progress, verbose: bool = False) -> str:
    """``vsp run``'s line: frame, error px, rate, drops (and with ``verbose`` the frame time, lost frames and the
    iteration limit)."""
    rate = (p.iterations - 1) / p.wall_s if p.iterations > 1 and p.wall_s > 0 else math.nan
    error = f"{p.error_px:.2f} px" if math.isfinite(p.error_px) else "n/a"
    text = (f"frame {p.frame}  error {error}  {rate:.1f} Hz  drops {p.dropped_frames}" if math.isfinite(rate)
            else f"frame {p.frame}  error {error}  drops {p.dropped_frames}")
    if verbose:
        text += f"  t {p.t:.2f} s  lost {p.lost_frames}  iteration {p.iterations}/{p.max_iterations}"
    return text


class Ticker:
    """Redraws ``line`` with ``text()`` every interval from a background thread, while inside ``with`` (for work
    that reports nothing as it goes, e.g. one claim of ``vsp reproduce``)."""

    def __init__(self, line: StatusLine, text: Callable[[], str]) -> None:
        self.line = line
        self.text = text
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _work(self) -> None:
        while not self._stop.is_set():
            self.line.update(self.text(), force=True)
            self._stop.wait(self.line.interval_s)

    def __enter__(self) -> "Ticker":
        if self.line.enabled:
            self._thread = threading.Thread(target=self._work, name="vsp-status", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.line.clear()
