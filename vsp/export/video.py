"""``vsp export video``: a recording as an annotated video, one video frame per recorded frame, at the recording's
rate.

Each frame shows the camera image (a grey canvas of the calibration's size for runs recorded without images), the
detected corners (green dots), the desired features (red circles), the image trajectories of the points so far
(yellow), the planned image paths of law ``planned`` (blue, from ``/vsp/plan``), and a text line: frame, time, the
largest pixel error and the norms of the velocity screw.

Containers and codecs are those of OpenCV's FFmpeg backend here: ``.mp4`` (MPEG-4 part 2, ``mp4v``) and ``.avi``
(Motion JPEG). The pip build of OpenCV has no H.264 encoder.
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vsp.analysis.recording import RecordedFrame, RecordingError, RecordingHeader, iter_frames
from vsp.export.output import OutputError, atomic_output
from vsp.export.source import SourceRecording
from vsp.layout import topics

log = logging.getLogger(__name__)

#: Output suffix -> FourCC of the codec written.
CODECS = {".mp4": "mp4v", ".avi": "MJPG"}

# BGR colours
_GREEN = (60, 220, 40)
_RED = (30, 40, 240)
_YELLOW = (0, 210, 250)
_BLUE = (250, 110, 50)
_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)


@dataclass
class VideoExport:
    """What one export wrote: ``frames`` video frames (one per recorded frame) at ``fps``, ``size`` (w, h)."""

    path: Path
    frames: int = 0
    frames_with_image: int = 0
    fps: float = 0.0
    size: tuple[int, int] = (0, 0)
    codec: str = ""
    seconds: float = 0.0

    @property
    def frames_per_s(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")

    def to_json(self) -> dict[str, Any]:
        return {"path": str(self.path), "frames": self.frames, "frames_with_image": self.frames_with_image,
                "fps": self.fps, "size": list(self.size), "codec": self.codec, "seconds": self.seconds,
                "frames_per_s": self.frames_per_s}


def _points(obj: Any) -> NDArray[np.float64]:
    a = np.asarray(obj if obj is not None else [], dtype=float)
    return a.reshape(-1, 2) if a.size else np.zeros((0, 2))


def _pixel(p: NDArray[np.float64]) -> tuple[int, int] | None:
    if not (math.isfinite(p[0]) and math.isfinite(p[1])) or max(abs(p[0]), abs(p[1])) > 1e5:
        return None
    return int(round(p[0])), int(round(p[1]))


def _polyline(img: NDArray[np.uint8], path: list[tuple[int, int]], colour: tuple[int, int, int], width: int) -> None:
    if len(path) >= 2:
        cv2.polylines(img, [np.asarray(path, dtype=np.int32).reshape(-1, 1, 2)], False, colour, width, cv2.LINE_AA)


class Annotator:
    """Draws one recorded frame; keeps the trajectories drawn so far.

    Parameters
    ----------
    size:
        (width, height) of the video: the camera's.
    plan:
        The ``/vsp/plan`` payload (law ``planned``), or None.
    """

    def __init__(self, size: tuple[int, int], plan: dict[str, Any] | None = None) -> None:
        self.size = size
        self.trails: dict[int, list[tuple[int, int]]] = {}
        self.planned: list[list[tuple[int, int]]] = []
        if plan is not None:
            self.set_plan(plan)

    def set_plan(self, plan: dict[str, Any]) -> None:
        steps = [_points(uv) for uv in plan.get("uv", [])]
        n = max((len(s) for s in steps), default=0)
        self.planned = [[q for s in steps if j < len(s) and (q := _pixel(s[j])) is not None] for j in range(n)]

    def draw(self, fr: RecordedFrame) -> NDArray[np.uint8]:
        w, h = self.size
        if fr.image is not None:
            gray = fr.image if fr.image.shape == (h, w) else cv2.resize(fr.image, (w, h))
            img: NDArray[np.uint8] = np.asarray(cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
        else:
            img = np.full((h, w, 3), 64, dtype=np.uint8)
        for path in self.planned:
            _polyline(img, path, _BLUE, 1)
        f = fr.features or {}
        uv = _points(f.get("uv"))
        indices = [int(i) for i in f.get("indices", range(len(uv)))]
        for i, p in zip(indices, uv, strict=False):
            q = _pixel(p)
            if q is not None:
                self.trails.setdefault(i, []).append(q)
        for trail in self.trails.values():
            _polyline(img, trail, _YELLOW, 1)
        for p in _points(f.get("uv_star")):
            q = _pixel(p)
            if q is not None:
                cv2.circle(img, q, 6, _RED, 2, cv2.LINE_AA)
        for p in uv:
            q = _pixel(p)
            if q is not None:
                cv2.circle(img, q, 3, _GREEN, -1, cv2.LINE_AA)
        self._text(img, fr)
        return img

    @staticmethod
    def _text(img: NDArray[np.uint8], fr: RecordedFrame) -> None:
        err = (fr.error or {}).get("max_px")
        vel = (fr.command or {}).get("velocity")
        parts = [f"frame {fr.index}", f"t {fr.t:.3f} s",
                 f"max err {err:.2f} px" if isinstance(err, (int, float)) else "max err n/a"]
        if vel is not None and len(vel) == 6:
            v = np.asarray(vel, dtype=float)
            parts.append(f"|v| {np.linalg.norm(v[:3]):.4f} m/s")
            parts.append(f"|w| {math.degrees(float(np.linalg.norm(v[3:]))):.2f} deg/s")
        else:
            parts.append("|v| n/a")
        text = "  ".join(parts)
        scale = max(0.4, img.shape[1] / 1400)
        (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
        cv2.rectangle(img, (0, 0), (min(img.shape[1], tw + 12), th + base + 10), _BLACK, -1)
        cv2.putText(img, text, (6, th + 5), cv2.FONT_HERSHEY_SIMPLEX, scale, _WHITE, 1, cv2.LINE_AA)


def _size(header: RecordingHeader, fr: RecordedFrame) -> tuple[int, int]:
    if fr.image is not None:
        return int(fr.image.shape[1]), int(fr.image.shape[0])
    cam = (header.scenario or {}).get("camera", {})
    if "width" in cam and "height" in cam:
        return int(cam["width"]), int(cam["height"])
    raise RecordingError("the recording has no images and no camera size in its scenario")


def _rate(header: RecordingHeader) -> float | None:
    rate = (header.scenario or {}).get("camera", {}).get("rate_hz")
    return float(rate) if isinstance(rate, (int, float)) and rate > 0 else None


def export_video(src: str | Path, out: str | Path, fps: float | None = None, force: bool = False) -> VideoExport:
    """Write the annotated video of the recording ``src`` at ``out`` (``.mp4`` or ``.avi``).

    ``fps``: frames per second of the video (default: the recording's camera rate).

    Raises
    ------
    RecordingError
        ``src`` is not MCAP, is damaged, or is not a vsp recording.
    OutputError
        ``out`` exists (without ``force``), has a suffix with no codec here, or cannot be written. In every failure
        no file is created or changed.
    """
    src, out = Path(src), Path(out)
    codec = CODECS.get(out.suffix.lower())
    if codec is None:
        raise OutputError(f"{out}: no video codec for {out.suffix or 'a name without suffix'!r}; use "
                          f"{' or '.join(CODECS)}")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"--fps must be > 0, got {fps}")
    result = VideoExport(path=out, codec=codec)
    t0 = time.perf_counter()
    recording = SourceRecording(src)
    recording.probe()
    header = RecordingHeader()
    with atomic_output(out, force, inputs=(src,)) as tmp:
        writer: cv2.VideoWriter | None = None
        annotator: Annotator | None = None
        try:
            for fr in iter_frames(src, recording.report, header, images=True, keep_messages=True):
                if annotator is None:
                    annotator = Annotator(_size(header, fr))
                    result.size = annotator.size
                    result.fps = fps if fps is not None else (_rate(header) or 30.0)
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter.fourcc(*codec), result.fps, annotator.size)
                    if not writer.isOpened():
                        raise OutputError(f"{out}: OpenCV cannot open a {codec} video writer")
                for m in fr.messages:
                    if m.topic == topics.PLAN:
                        annotator.set_plan(json.loads(m.data))
                assert writer is not None
                writer.write(annotator.draw(fr))
                result.frames += 1
                result.frames_with_image += fr.image is not None
        finally:
            if writer is not None:
                writer.release()
        recording.metadata.update(header.metadata)
        recording.check()
    result.seconds = time.perf_counter() - t0
    log.info("wrote %d frames to %s in %.2f s", result.frames, out, result.seconds)
    return result
