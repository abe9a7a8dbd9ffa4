"""Recorded frame sources: a video file and a folder of images (open loop: the frames do not follow the robot).

Both play at ``rate_hz`` frames per second of their own clock: in batch mode (no pacing clock) every frame is
returned in order as fast as the loop asks; paced by a real-time :class:`~vsp.source.base.FrameClock` they behave
like a camera, and the frames the loop is too slow to take are skipped (the loop counts them as dropped).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from vsp.source.base import FrameClock
from vsp.source.frame import Frame

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".png", ".pgm", ".ppm", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def to_gray(image: np.ndarray, where: str) -> NDArray[np.uint8]:
    """A 2-D uint8 frame from what OpenCV decoded (BGR, BGRA or already grey)."""
    if image.dtype != np.uint8:
        raise ValueError(f"{where}: frames must be 8-bit, got {image.dtype}")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 4:
        return np.asarray(cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY), dtype=np.uint8)
    if image.ndim == 3 and image.shape[2] == 1:
        return np.ascontiguousarray(image[:, :, 0])
    raise ValueError(f"{where}: cannot make a grey frame of shape {image.shape}")


def check_size(image: NDArray[np.uint8], size: tuple[int, int] | None, where: str) -> None:
    """Raise when ``image`` is not ``size`` = (width, height)."""
    if size is not None and (image.shape[1], image.shape[0]) != tuple(size):
        raise ValueError(
            f"{where}: frame is {image.shape[1]}x{image.shape[0]} but the scenario's camera is {size[0]}x{size[1]}"
        )


class VideoFileSource:
    """Frames of a video file, converted to grey.

    Parameters
    ----------
    path:
        The video file (any container/codec the installed OpenCV reads).
    rate_hz:
        Playback rate; default: the file's own frame rate.
    clock:
        Pacing; default batch (every frame, in order).
    size:
        Expected (width, height); a frame of another size is an error naming the file.
    """

    live = False
    simulated = False

    def __init__(
        self,
        path: str | Path,
        rate_hz: float | None = None,
        clock: FrameClock | None = None,
        size: tuple[int, int] | None = None,
    ) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such video file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise ValueError(f"{self.path}: OpenCV cannot open this video file")
        fps = float(self._cap.get(cv2.CAP_PROP_FPS) or 0.0)
        if rate_hz is None:
            if not (math.isfinite(fps) and fps > 0):
                raise ValueError(f"{self.path}: the file has no frame rate; give one (rate_hz)")
            rate_hz = fps
        self.rate_hz = float(rate_hz)
        self.clock = clock if clock is not None else FrameClock(self.rate_hz, realtime=False)
        self.size = size
        self._last: int | None = None
        self._position = 0  # index of the next frame the decoder returns

    def grab(self) -> Frame | None:
        index, capture_wall = self.clock.next_frame(self._last)
        while self._position < index:  # frames the loop was too slow for: decode and drop them
            if not self._cap.grab():
                return None
            self._position += 1
        ok, image = self._cap.read()
        if not ok:
            return None
        self._position += 1
        self._last = index
        gray = to_gray(image, str(self.path))
        check_size(gray, self.size, str(self.path))
        return Frame(index, index / self.rate_hz, gray, None, capture_wall)

    def close(self) -> None:
        self._cap.release()


class ImageFolderSource:
    """The images of a folder, in file-name order, as frames.

    Parameters
    ----------
    folder:
        Directory holding the images (``IMAGE_SUFFIXES``); other files are ignored.
    rate_hz:
        Playback rate (frames per second).
    clock:
        Pacing; default batch.
    size:
        Expected (width, height).
    """

    live = False
    simulated = False

    def __init__(
        self,
        folder: str | Path,
        rate_hz: float = 30.0,
        clock: FrameClock | None = None,
        size: tuple[int, int] | None = None,
    ) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise FileNotFoundError(f"{self.folder}: no such image folder")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
        if not self.files:
            raise ValueError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
        for path in self.files:  # refused before the run starts (a file whose content is not an image)
            if not cv2.haveImageReader(str(path)):
                raise ValueError(f"{path}: not an image OpenCV can read")
        self.rate_hz = float(rate_hz)
        self.clock = clock if clock is not None else FrameClock(self.rate_hz, realtime=False)
        self.size = size
        self._last: int | None = None

    def __len__(self) -> int:
        return len(self.files)

    def grab(self) -> Frame | None:
        index, capture_wall = self.clock.next_frame(self._last)
        if index >= len(self.files):
            return None
        self._last = index
        path = self.files[index]
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if image is None:
            raise ValueError(f"{path}: not an image OpenCV can read")
        gray = to_gray(image, str(path))
        check_size(gray, self.size, str(path))
        return Frame(index, index / self.rate_hz, gray, None, capture_wall)

    def close(self) -> None:
        """Nothing to release."""
