"""The features stage: a tracker's detections -> the :class:`~vsp.features.observation.Observation` a law reads."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from vsp.camera import CameraIntrinsics
from vsp.features.observation import Observation
from vsp.source.frame import Frame
from vsp.target import TargetModel
from vsp.tracker.detections import Detections


@runtime_checkable
class Features(Protocol):
    """Turns one frame's detections into the observation the control law reads."""

    def observe(self, detections: Detections, frame: Frame) -> Observation: ...


class PointFeatures:
    """The target's points among the detections, as the controller measures them.

    Parameters
    ----------
    target:
        The target model (which tags, which points).
    intrinsics:
        The controller's intrinsics (they convert pixels to normalized coordinates).
    pixel_noise_std, seed:
        Gaussian noise (px) added to every measured point, from a generator seeded with ``seed`` (the scenario's
        ``errors.pixel_noise_std`` and ``errors.seed``): drawn once per frame with points, in frame order, so a
        replay from the same seed draws the same noise.
    """

    def __init__(
        self, target: TargetModel, intrinsics: CameraIntrinsics, pixel_noise_std: float = 0.0, seed: int = 0
    ) -> None:
        self.target = target
        self.intrinsics = intrinsics
        self.pixel_noise_std = float(pixel_noise_std)
        self._rng = np.random.default_rng(seed)

    def observe(self, detections: Detections, frame: Frame) -> Observation:
        """The observation of ``frame``: the target's points among ``detections``, noisy, the non-finite ones (a
        foreign tracker's) left out; the frame's true pose rides along when the source knows it."""
        indices, uv = detections.model_points(self.target)
        if self.pixel_noise_std > 0 and len(uv):
            uv = uv + self._rng.normal(0.0, self.pixel_noise_std, uv.shape)
        if not np.isfinite(uv).all():  # a point measured at nan/inf is not measured
            finite = np.isfinite(uv).all(axis=1)
            indices, uv = indices[finite], uv[finite]
        return Observation(indices, uv, self.intrinsics, self.target, cMo_true=frame.cMo_true)
