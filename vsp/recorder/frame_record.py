"""One processed frame as plain data, and the messages the recording holds for it.

The controller hands a :class:`FrameRecord` (small: features, command, timings; no pixels) to whoever records:
the recording thread in-process, or the recorder process (:mod:`vsp.recorder.process`), which reads the pixels from
the frame ring. :func:`frame_messages` writes the frame's messages through the :class:`~vsp.recorder.Recorder`, in
the order and with the content the recording has always had (see docs/recording.md); everything that is the same
every frame (the calibration, the desired features, the planned paths) is encoded once per run
(:class:`RunConstants`), and the estimated target pose of ``/tf/target_estimated`` is computed here, off the
control path.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Iterator
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.features.observation import Observation
from vsp.layout import payloads, topics
from vsp.recorder.mcap_recorder import Recorder
from vsp.scenario import OcclusionSection
from vsp.target import TargetModel

log = logging.getLogger(__name__)


@dataclasses.dataclass
class RunConstants:
    """What every frame's messages share, set once per run (picklable).

    Attributes
    ----------
    camera:
        The true intrinsics (the calibration message).
    intrinsics:
        The controller's intrinsics (the estimated pose of ``/tf/target_estimated``).
    target:
        The target model.
    uv_star:
        The desired pixels.
    law:
        The law's name.
    occlusion:
        The scenario's ``[occlusion]`` section: the recorder paints the same occluders on the frames it reads from
        the world's ring as the controller saw (None: nothing to paint, or the frames come already painted).
    """

    camera: CameraIntrinsics
    intrinsics: CameraIntrinsics
    target: TargetModel
    uv_star: NDArray[np.float64]
    law: str
    occlusion: OcclusionSection | None = None


@dataclasses.dataclass
class FrameRecord:
    """One processed frame, as the recorder needs it (no pixels: those come from the frame or the ring).

    ``planned`` is the planned law's image paths when they changed since the previous record (None: unchanged or
    none; the recorder keeps the last ones); ``timing`` is the ``/vsp/timing`` message without the recorder's own
    fields (``writer_lag_ms``, ``writer_ms``), which the recorder adds.
    """

    t_ns: int
    frame: int
    t: float
    wMc: NDArray[np.float64] | None
    cMo_true: NDArray[np.float64] | None
    indices: NDArray[np.int64]
    uv: NDArray[np.float64]
    tag_ids: list[int]
    tracker_path: str
    error: NDArray[np.float64]
    velocity: NDArray[np.float64]
    status: str
    condition_number: float
    error_px: float
    outcome: str
    plan: dict[str, Any] | None
    tracking: dict[str, Any] | None
    timing: dict[str, Any]
    planned: list[NDArray[np.float64]] | None = None
    planned_changed: bool = False

    def __reduce__(self) -> tuple[Any, tuple[tuple[Any, ...]]]:
        """Pickled compactly (the recorder process gets one a frame): each array field as ``(dtype, shape, bytes)``,
        4 us a record where numpy's own pickling of its six small arrays took 15; read back equal (same dtype,
        shape and values, writable)."""
        values = tuple(
            (v.dtype.str, v.shape, v.tobytes()) if name in _ARRAY_FIELDS and type(v) is np.ndarray else v
            for name, v in ((name, getattr(self, name)) for name in _RECORD_FIELDS)
        )
        return _record_from, (values,)


_RECORD_FIELDS = tuple(f.name for f in dataclasses.fields(FrameRecord))
_ARRAY_FIELDS = frozenset(("wMc", "cMo_true", "indices", "uv", "error", "velocity"))


def _record_from(values: tuple[Any, ...]) -> FrameRecord:
    """The :class:`FrameRecord` of :meth:`FrameRecord.__reduce__`'s values."""
    fields: dict[str, Any] = {
        name: np.frombuffer(v[2], dtype=v[0]).reshape(v[1]).copy() if name in _ARRAY_FIELDS and type(v) is tuple else v
        for name, v in zip(_RECORD_FIELDS, values, strict=True)
    }
    return FrameRecord(**fields)


class FrameWriter:
    """Writes the messages of each :class:`FrameRecord` of one run (keeps the run's constants and the planned
    paths between frames). The payloads are :mod:`vsp.layout.payloads`'."""

    def __init__(self, rec: Recorder, constants: RunConstants) -> None:
        self.rec = rec
        self.c = constants
        self._planned: list[NDArray[np.float64]] | None = None
        self._uv_star_json = payloads.compact_json(constants.uv_star.tolist())  # the same every frame

    def messages(
        self, r: FrameRecord, image: NDArray[np.uint8] | None, observation: Observation | None = None
    ) -> Iterator[None]:
        """Write the frame's messages, yielding between groups (a cooperative writer may pause there).

        ``observation``: the step's own (in-process), whose pose the law may have estimated already; otherwise the
        estimated pose of ``/tf/target_estimated`` is computed here from the measured points.
        """
        rec, c, t_ns = self.rec, self.c, r.t_ns
        if r.planned_changed:
            self._planned = r.planned
        if image is not None:
            rec.image(t_ns, image)
            yield
        rec.calibration(t_ns, c.camera)
        rec.annotations(t_ns, r.uv, c.uv_star, self._planned)
        yield
        if r.wMc is not None:
            rec.transform(topics.TF_CAMERA, t_ns, topics.FRAME_WORLD, topics.FRAME_CAMERA, r.wMc)
        if r.cMo_true is not None:
            rec.transform(topics.TF_TARGET, t_ns, topics.FRAME_CAMERA, topics.FRAME_TARGET, r.cMo_true)
        if len(r.indices) >= 4:
            obs = observation if observation is not None else Observation(r.indices, r.uv, c.intrinsics, c.target)
            try:
                cMo_est = obs.pose()
            except Exception as e:  # a degenerate view: no estimate this frame
                log.debug("frame %d: no pose estimate (%s)", r.frame, e)
            else:
                rec.transform(
                    topics.TF_TARGET_ESTIMATED, t_ns, topics.FRAME_CAMERA, topics.FRAME_TARGET_ESTIMATED, cMo_est
                )
        yield
        rec.write_json_text(
            topics.FEATURES, t_ns,
            payloads.features_json(r.frame, r.t, r.indices, np.asarray(r.tag_ids), r.uv, self._uv_star_json,
                                   r.tracker_path),
        )
        yield
        rec.write_json(topics.ERROR, t_ns, payloads.error_payload(r.frame, r.t, r.error, r.error_px))
        if r.plan is not None:
            rec.write_json(topics.PLAN, t_ns, r.plan)
        if r.tracking is not None:
            rec.write_json(topics.TRACKING, t_ns, payloads.tracking_payload(r.frame, r.t, r.tracking))
        rec.write_json(
            topics.COMMAND, t_ns,
            payloads.command_payload(r.frame, r.t, r.velocity, r.status, r.condition_number, c.law, r.outcome),
        )

    def timing(self, r: FrameRecord, writer_lag_ms: float, writer_ms: float) -> None:
        """The frame's ``/vsp/timing`` message, with how the recorder kept up."""
        t = r.timing
        self.rec.write_json(
            topics.TIMING, r.t_ns,
            payloads.timing_payload(
                r.frame, r.t, t["stages_ms"], t["latency_ms"], t["dropped_before"], t["dropped_total"],
                t["queue_frames"], writer_lag_ms, writer_ms,
            ),
        )
