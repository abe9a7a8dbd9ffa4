"""A vsp recording read back whole, as numpy arrays (:func:`load_recording`), without decoding any image.

The readers it is made of: :mod:`vsp.analysis.reader` (messages, damage-tolerant) and :mod:`vsp.analysis.frames`
(frames, streaming, for replay); their names are re-exported here.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.analysis.frames import SOURCE_TOPICS, RecordedFrame, RecordingHeader, iter_frames
from vsp.analysis.reader import MissingChannels, RawMessage, ReadReport, RecordingError, decode_json, iter_messages
from vsp.layout import topics
from vsp.layout.payloads import CommandRecord, ErrorRecord, FeaturesRecord, TrackingRecord

__all__ = [
    "SOURCE_TOPICS",
    "MissingChannels",
    "RawMessage",
    "ReadReport",
    "RecordedFrame",
    "Recording",
    "RecordingError",
    "RecordingHeader",
    "decode_json",
    "iter_frames",
    "iter_images",
    "iter_messages",
    "load_recording",
]

Array = NDArray[np.float64]


@dataclass
class Recording:
    """A recording as numpy arrays, one row per frame (frames that have a ``/vsp/features`` message).

    Points are the target's model points (``n_points`` = 4 x tags, the scenario's order: tag position * 4 + corner);
    a point not measured in a frame is NaN there.

    Attributes
    ----------
    path, report, header:
        The file, what could be read, what it says about itself.
    frame, t:
        (n,) frame numbers and times (s).
    point_tag_id, point_corner:
        (N,) tag id and corner (0..3, AprilTag order) of every point.
    uv, uv_star:
        (n, N, 2) measured and desired pixels.
    uv_plan:
        (n, N, 2) the planned features s*(t) (law ``planned``, from ``/vsp/tracking``), else None.
    tracker_path:
        (n,) how each frame was searched (``full``, ``roi``, ``ideal``).
    velocity:
        (n, 6) the screw sent (v, w), camera frame; NaN where the frame's command is missing.
    command_status:
        (n,) the law's status per frame.
    condition_number, error_norm, error_max_px:
        (n,) from ``/vsp/command`` and ``/vsp/error`` (NaN where missing).
    cMo_true, wMc:
        (n, 4, 4) ground truth from ``/tf/target``, ``/tf/camera`` (NaN where missing).
    """

    path: Path
    report: ReadReport
    header: RecordingHeader
    frame: NDArray[np.int64]
    t: Array
    point_tag_id: NDArray[np.int64]
    point_corner: NDArray[np.int64]
    uv: Array
    uv_star: Array
    uv_plan: Array | None
    tracker_path: NDArray[np.str_]
    velocity: Array
    command_status: NDArray[np.str_]
    condition_number: Array
    error_norm: Array
    error_max_px: Array
    cMo_true: Array
    wMc: Array

    @property
    def n_frames(self) -> int:
        return len(self.frame)

    @property
    def n_points(self) -> int:
        return len(self.point_tag_id)

    @property
    def seen(self) -> NDArray[np.bool_]:
        """(n, N) True where the point was measured."""
        return np.isfinite(self.uv[..., 0])

    @property
    def scenario(self) -> dict[str, Any] | None:
        return self.header.scenario

    @property
    def feature_error_px(self) -> Array:
        """(n, N, 2) uv - uv* (NaN where not measured)."""
        return self.uv - self.uv_star


def _point_names(scenario: dict[str, Any] | None, n_points: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    tags = []
    if scenario is not None:
        tags = [int(t["id"]) for t in scenario.get("target", {}).get("tags", [])]
    if len(tags) * 4 < n_points:  # no scenario: name tags by position
        tags = tags + list(range(len(tags), (n_points + 3) // 4))
    idx = np.arange(n_points)
    return np.asarray([tags[i // 4] for i in idx], dtype=np.int64), idx % 4


def load_recording(path: str | Path, source: str = "recorded") -> Recording:
    """Read the whole recording into arrays, without decoding images.

    A truncated or corrupted file gives the frames before the damage; ``Recording.report`` says where reading
    stopped. Frames cut in two by the damage keep what they have (missing values are NaN) and are listed in
    ``report.incomplete_frames``.

    Raises
    ------
    RecordingError
        Not an MCAP file, or not a vsp recording.
    MissingChannels
        No ``/vsp/features`` channel (nothing to extract).
    """
    if source not in SOURCE_TOPICS:
        raise ValueError(f"source must be one of {sorted(SOURCE_TOPICS)}, got {source!r}")
    p = Path(path)
    report = ReadReport(str(p), 0)
    header = RecordingHeader()
    all_frames = list(iter_frames(p, report, header, images=False, source=source))
    frames = [fr for fr in all_frames if fr.features is not None]
    cut = [fr.index for fr in all_frames if fr.features is None]  # e.g. an image whose features were lost
    names = SOURCE_TOPICS[source]
    if names["features"] not in header.channels:
        if report.lost and not frames:
            raise RecordingError(f"no frame could be read: {report.describe()}")
        raise MissingChannels(p, [names["features"]], header.channels, "trajectory extraction")
    n = len(frames)
    n_points = 0
    if header.scenario is not None:
        n_points = 4 * len(header.scenario.get("target", {}).get("tags", []))
    for fr in frames:
        assert fr.features is not None
        fe = FeaturesRecord.read(fr.features)
        n_points = max(n_points, len(fe.uv_star), int(fe.indices.max(initial=-1)) + 1)
    uv = np.full((n, n_points, 2), np.nan)
    uv_star = np.full((n, n_points, 2), np.nan)
    uv_plan = np.full((n, n_points, 2), np.nan)
    has_plan = False
    velocity = np.full((n, 6), np.nan)
    cond = np.full(n, np.nan)
    err_norm = np.full(n, np.nan)
    err_max = np.full(n, np.nan)
    cMo = np.full((n, 4, 4), np.nan)
    wMc = np.full((n, 4, 4), np.nan)
    status: list[str] = []
    paths: list[str] = []
    incomplete: list[int] = []
    for k, fr in enumerate(frames):
        assert fr.features is not None
        f = FeaturesRecord.read(fr.features)
        if len(f.indices) != len(f.uv):
            raise RecordingError(f"{p}: frame {fr.index}: {len(f.indices)} indices but {len(f.uv)} measured points")
        if len(f.indices):
            uv[k, f.indices] = f.uv
        uv_star[k, : len(f.uv_star)] = f.uv_star
        if fr.tracking is not None and "uv_planned" in fr.tracking:
            tr = TrackingRecord.read(fr.tracking)
            pidx = tr.indices if tr.indices is not None else f.indices
            if len(pidx) != len(tr.uv_planned):
                raise RecordingError(
                    f"{p}: frame {fr.index}: {len(pidx)} indices but {len(tr.uv_planned)} planned points"
                )
            uv_plan[k, pidx] = tr.uv_planned
            has_plan = True
        paths.append(f.tracker_path)
        if fr.command is not None:
            c = CommandRecord.read(fr.command)
            velocity[k] = c.velocity
            status.append(c.status)
            cond[k] = c.condition_number
        else:
            status.append("")
        if fr.error is not None:
            e = ErrorRecord.read(fr.error)
            err_norm[k] = e.norm
            err_max[k] = e.max_px
        if fr.cMo_true is not None:
            cMo[k] = fr.cMo_true
        if fr.wMc is not None:
            wMc[k] = fr.wMc
        if fr.command is None or (topics.TF_TARGET in header.channels and fr.cMo_true is None):
            incomplete.append(fr.index)
    report.incomplete_frames = sorted(incomplete + cut)
    report.frames = n
    report.last_frame = frames[-1].index if frames else None
    report.last_t = frames[-1].t if frames else None
    tag_id, corner = _point_names(header.scenario, n_points)
    return Recording(
        path=p,
        report=report,
        header=header,
        frame=np.asarray([fr.index for fr in frames], dtype=np.int64),
        t=np.asarray([fr.t for fr in frames], dtype=float),
        point_tag_id=tag_id,
        point_corner=corner,
        uv=uv,
        uv_star=uv_star,
        uv_plan=uv_plan if has_plan else None,
        tracker_path=np.asarray(paths, dtype=str),
        velocity=velocity,
        command_status=np.asarray(status, dtype=str),
        condition_number=cond,
        error_norm=err_norm,
        error_max_px=err_max,
        cMo_true=cMo,
        wMc=wMc,
    )


def iter_images(path: str | Path, report: ReadReport | None = None) -> Iterator[tuple[int, NDArray[np.uint8]]]:
    """(frame index, image) for every recorded frame that has an image, decoded one at a time."""
    rep = report if report is not None else ReadReport(str(path), 0)
    for fr in iter_frames(path, rep, RecordingHeader(), images=True):
        if fr.image is not None:
            yield fr.index, fr.image
