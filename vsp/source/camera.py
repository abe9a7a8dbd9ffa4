"""A live camera through ``cv2.VideoCapture`` (a device index such as 0, or a URL / GStreamer pipeline).

A grabber thread reads the device continuously and keeps only the newest frame: the loop always gets the most
recent image, and the frames it was too slow to take are counted through the frame index (the camera's sequence
number). Timestamps are wall-clock: ``t`` is seconds since the first frame, ``capture_wall`` the
``time.perf_counter()`` at which the driver handed the frame over.
"""

from __future__ import annotations

import logging
import math
import os
import threading
import time

import cv2
import numpy as np

from vsp.source.base import IdleWindow
from vsp.source.frame import Frame
from vsp.source.video import check_size, to_gray

log = logging.getLogger(__name__)


def parse_device(spec: str | int) -> str | int:
    """``"0"`` -> 0 (a device index); anything else (a URL, a path, a pipeline) is passed to OpenCV as is."""
    if isinstance(spec, int):
        return spec
    return int(spec) if spec.strip().isdigit() else spec



def quiet_opencv() -> None:
    """Silence OpenCV's and FFmpeg's own logging (``[ WARN:0] ... can't open camera by index``, ``[tcp @ ...]
    Connection refused``): vsp says what failed, in one line."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET, read when FFmpeg opens a stream
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)

class CameraSource:
    """Newest-frame-wins capture from ``cv2.VideoCapture``.

    Parameters
    ----------
    device:
        Device index or URL.
    rate_hz, width, height:
        Requested frame rate and size (the driver may ignore them; the size of the frames is checked against
        ``size``).
    size:
        Expected (width, height) of the frames.
    timeout_s:
        ``grab()`` raises when no new frame arrives for this long.
    """

    live = True
    simulated = False

    def __init__(
        self,
        device: str | int,
        rate_hz: float | None = None,
        size: tuple[int, int] | None = None,
        timeout_s: float = 2.0,
    ) -> None:
        self.device = parse_device(device)
        self.timeout_s = float(timeout_s)
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"camera {self.device!r}: timeout must be a positive number of seconds, got {timeout_s!r}")
        quiet_opencv()
        if isinstance(self.device, str) and "://" in self.device:
            # A network camera (http MJPEG, rtsp, ...) through FFmpeg, with its own timeouts: a stream that stops
            # sending makes grab() raise after timeout_s, and the driver's read gives up one second later, so that
            # the grabber thread ends instead of blocking in the socket forever.
            wait_ms = int(1e3 * (self.timeout_s + 1.0))
            self._cap = cv2.VideoCapture(self.device, cv2.CAP_FFMPEG, [
                cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, wait_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, wait_ms,
            ])
        else:
            self._cap = cv2.VideoCapture(self.device)
        if not self._cap.isOpened():
            raise ValueError(f"camera {self.device!r}: OpenCV cannot open it")
        if size is not None:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, float(size[0]))
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, float(size[1]))
        if rate_hz is not None:
            self._cap.set(cv2.CAP_PROP_FPS, float(rate_hz))
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.rate_hz = fps if math.isfinite(fps) and fps > 0 else (float(rate_hz) if rate_hz else math.nan)
        self.size = size
        self._cond = threading.Condition()
        self._latest: tuple[int, np.ndarray, float] | None = None
        self._sequence = 0
        self._ended = False
        self._error: BaseException | None = None
        self._stop = False
        self._t_first: float | None = None
        self._last: int | None = None
        self.frames_read = 0
        self.idle = IdleWindow()  # open while grab() waits for the next frame (expected one period after the last)
        self._thread = threading.Thread(target=self._run, name=f"vsp-camera-{self.device}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop:
                ok, image = self._cap.read()
                t_wall = time.perf_counter()
                if not ok:
                    break
                with self._cond:
                    self._latest = (self._sequence, image, t_wall)
                    self._sequence += 1
                    self.frames_read += 1
                    self._cond.notify_all()
        except BaseException as e:  # reported by grab()
            self._error = e
        finally:
            with self._cond:
                self._ended = True
                self._cond.notify_all()

    def grab(self) -> Frame | None:
        deadline = time.perf_counter() + self.timeout_s
        with self._cond:
            while True:
                if self._error is not None:
                    raise RuntimeError(f"camera {self.device!r}: capture failed ({self._error})")
                fresh = self._latest is not None and (self._last is None or self._latest[0] > self._last)
                if fresh:
                    break
                if self._ended:
                    return None
                left = deadline - time.perf_counter()
                if left <= 0:
                    raise RuntimeError(f"camera {self.device!r}: no frame for {self.timeout_s:.1f} s")
                if self._latest is not None and math.isfinite(self.rate_hz):
                    self.idle.open(self._latest[2] + 1.0 / self.rate_hz)
                try:
                    self._cond.wait(left)
                finally:
                    self.idle.close()
            assert self._latest is not None
            index, image, t_wall = self._latest
        self._last = index
        if self._t_first is None:
            self._t_first = t_wall
        gray = to_gray(image, f"camera {self.device!r}")
        check_size(gray, self.size, f"camera {self.device!r}")
        return Frame(index, t_wall - self._t_first, gray, None, t_wall)

    def close(self) -> None:
        """Stop the grabber thread and release the device (safe to call twice)."""
        self._stop = True
        self._thread.join(timeout=max(self.timeout_s, 1.0))
        if self._thread.is_alive():  # blocked in the driver: releasing under it is unsafe; the thread is a daemon
            log.warning("camera %r: the capture thread did not stop; device left open", self.device)
            return
        self._cap.release()
