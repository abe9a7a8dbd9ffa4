"""The run summary (what ``vsp run --json`` prints and ``/vsp/summary`` holds), the statistics it is made of, and
the run metadata of a recording."""

from __future__ import annotations

import json
import math
import platform
from dataclasses import asdict, dataclass, field
from typing import Any, Sequence

import numpy as np

from vsp import __version__
from vsp.camera import CameraIntrinsics
from vsp.features.points import project_points
from vsp.layout.payloads import finite_or_none
from vsp.pipeline.step import StepResult
from vsp.target import TargetModel


@dataclass
class RunSummary:
    """What ``vsp run --json`` prints (and what the recording's ``/vsp/summary`` holds).

    Real-time fields: ``realtime`` (paced by the wall clock) and ``target_rate_hz``; ``achieved_rate_hz`` (processed
    frames per second between the first and the last command); ``frames`` processed and ``frames_captured`` by the
    source (``dropped_frames`` = captured but not processed: the loop was still busy when a newer one came);
    ``latency_ms`` (frame capture to command: p50, p99, max) and its two parts, ``latency_world_ms`` (capture to
    the frame being available to the controller: the camera's own delay, the rendering in simulation) and
    ``latency_controller_ms`` (available to command), each p50, p99, max, mean; ``stages_ms`` (per stage: p50, p99,
    max, mean); ``recorder`` (how the recorder kept up, see :class:`~vsp.recorder.writer.WriterStats`);
    ``world`` (the world in its own process: frames published, frames it could not write because the recorder held
    every ring slot, watchdog trips; None in one process). ``lost_frames``: frames processed with the target lost
    (zero velocity sent, see ``occlusion.lost_timeout_s``).

    ``min_border_margin_px`` is the smallest border margin over the frames where every target point was in front of
    the camera (a point behind it has no pixel); ``point_behind_camera`` says whether some frame had one behind it.
    """

    status: str
    iterations: int
    final_error_px: float
    final_translation_error_m: float
    final_rotation_error_deg: float
    min_border_margin_px: float
    camera_path_length_m: float
    max_target_distance_m: float
    min_target_distance_m: float
    loop_rate_hz: float
    recording: str | None
    law: str
    scenario: str
    condition_number_min: float | None = None
    condition_number_max: float | None = None
    frames: int = 0
    reason: str = ""
    source: str = "simulated"
    realtime: bool = False
    target_rate_hz: float = math.nan
    achieved_rate_hz: float = math.nan
    frames_captured: int = 0
    dropped_frames: int = 0
    lost_frames: int = 0
    latency_ms: dict[str, float | None] = field(default_factory=dict)
    latency_world_ms: dict[str, float | None] = field(default_factory=dict)
    latency_controller_ms: dict[str, float | None] = field(default_factory=dict)
    stages_ms: dict[str, dict[str, float | None]] = field(default_factory=dict)
    recorder: dict[str, Any] | None = None
    world: dict[str, Any] | None = None
    point_behind_camera: bool = False

    def to_dict(self) -> dict[str, Any]:
        """Plain data, JSON-ready (a non-finite number is None): what ``/vsp/summary`` holds."""
        return finite_or_none(asdict(self))

    def to_json(self) -> str:
        """The JSON text of :meth:`to_dict` (what ``vsp run --json`` prints)."""
        return json.dumps(self.to_dict(), allow_nan=False)


def nan_to_none(x: float) -> float | None:
    """``x`` as a float, or None when it is not finite."""
    return float(x) if math.isfinite(x) else None


def percentiles(values: Sequence[float]) -> dict[str, float | None]:
    """p50, p99, max and mean of ``values`` (None when empty)."""
    if not values:
        return {"p50": None, "p99": None, "max": None, "mean": None}
    a = np.asarray(values, dtype=float)
    p50, p99 = np.percentile(a, [50.0, 99.0])
    return {"p50": float(p50), "p99": float(p99), "max": float(a.max()), "mean": float(a.mean())}


_POSES_PER_BATCH = 256  # ground-truth poses kept before their statistics are computed (all of them at once)


@dataclass
class RunStats:
    """What the summary says of the geometry of a run: the last pixel error, the range of the law's condition
    number, and (from the ground truth, when the source knows it) the smallest border margin over the frames with
    every point in front of the camera, whether a point was ever behind it, and the target's distance range.

    The ground-truth statistics are computed a batch of poses at a time (:meth:`observe_ground_truth` keeps the
    pose; every 256 poses, and at :meth:`flush`, one vectorized pass over them): the same values, bit for bit, as
    frame by frame, at a few microseconds a frame instead of about 60 on the loop's thread. Read them after
    :meth:`flush`.
    """

    min_margin: float = math.inf
    behind_camera: bool = False
    max_dist: float = -math.inf
    min_dist: float = math.inf
    cond_min: float = math.inf
    cond_max: float = -math.inf
    last_error_px: float = math.nan
    _poses: np.ndarray = field(default_factory=lambda: np.empty((_POSES_PER_BATCH, 4, 4)), repr=False)
    _n_poses: int = 0
    _geometry: tuple[CameraIntrinsics, TargetModel] | None = field(default=None, repr=False)

    def observe_step(self, step: StepResult) -> None:
        """The pixel error and the condition number of one processed frame."""
        self.last_error_px = step.error_px
        c = step.command.condition_number
        if not math.isnan(c):  # +inf (an exactly singular matrix) belongs to the range
            self.cond_min = min(self.cond_min, c)
            self.cond_max = max(self.cond_max, c)

    def observe_ground_truth(self, cMo: np.ndarray, intrinsics: CameraIntrinsics, target: TargetModel) -> None:
        """Keep the true pose ``cMo`` of a frame for the border margin (true intrinsics) and the target distance."""
        geometry = self._geometry
        if geometry is None or geometry[0] is not intrinsics or geometry[1] is not target:
            self.flush()  # the kept poses belong to the former geometry
            self._geometry = (intrinsics, target)
        self._poses[self._n_poses] = cMo
        self._n_poses += 1
        if self._n_poses == len(self._poses):
            self.flush()

    def flush(self) -> None:
        """The statistics of the poses kept so far."""
        n, self._n_poses = self._n_poses, 0
        if n == 0 or self._geometry is None:
            return
        intrinsics, target = self._geometry
        cMo = self._poses[:n]
        xy, Z = project_points(cMo, target.points)  # (n, m, 2), (n, m)
        front = np.all(Z > 0, axis=1)
        self.behind_camera = self.behind_camera or not bool(front.all())
        if front.any():
            uv = intrinsics.to_pixels(xy[front])
            margin = min(float(uv[..., 0].min()), float((intrinsics.width - 1 - uv[..., 0]).min()),
                         float(uv[..., 1].min()), float((intrinsics.height - 1 - uv[..., 1]).min()))
            self.min_margin = min(self.min_margin, margin)
        centre = cMo[:, :3, :3] @ target.centroid + cMo[:, :3, 3]
        dist = [math.sqrt(c.dot(c)) for c in centre]  # np.linalg.norm's own sum for a vector: the same bits
        self.max_dist = max(self.max_dist, max(dist))
        self.min_dist = min(self.min_dist, min(dist))


def run_metadata(source_name: str, paced: bool, live: bool, rate_hz: float) -> dict[str, str]:
    """The ``vsp`` metadata record of a recording: versions, source, mode, clock and rate."""
    import cv2

    from vsp._core import visp_version

    return {
        "vsp_version": __version__,
        "visp_version": str(visp_version),
        "opencv_version": cv2.__version__,
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "source": source_name,
        "mode": "realtime" if paced else "batch",
        "clock": "wall (log_time = Unix ns)" if live else "simulated (log_time = ns since the first frame)",
        "rate_hz": repr(float(rate_hz)),
    }
