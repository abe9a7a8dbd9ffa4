"""Scripted occlusions of the target: rectangles painted over the frames, and blank frames, over time intervals.

The scenario's ``[occlusion]`` section says what is hidden when (frame time ``t`` in seconds, intervals
``[start_s, end_s)``). On an image, :meth:`Occlusion.apply` paints the occluders (or blanks the frame) before the
tracker sees it, so the recording shows what the tracker saw. Without an image (ideal features),
:meth:`Occlusion.visible` says which projected tags a detector would still find: a tag is hidden when the bounding
box of its corners meets an occluder (an AprilTag detector loses a tag when any part of it is covered).

The result depends only on ``t``: painting an already painted frame again changes nothing, so replaying a recording
through the same scenario sees the same frames.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from vsp.scenario import OcclusionSection
from vsp.source.frame import Frame


class Occlusion:
    """The occlusions of one scenario.

    Parameters
    ----------
    section:
        The scenario's ``[occlusion]`` section.
    """

    def __init__(self, section: OcclusionSection) -> None:
        self.section = section
        self.grey = int(section.grey)

    @property
    def empty(self) -> bool:
        """True when nothing is ever hidden."""
        return not self.section.occluders and not self.section.blank

    def blank_at(self, t: float) -> bool:
        """True when the frame captured at ``t`` is blank."""
        return any(b.start_s <= t < b.end_s for b in self.section.blank)

    def rects_at(self, t: float) -> list[tuple[float, float, float, float]]:
        """Occluders active at ``t``, as ``(u0, v0, u1, v1)`` pixel bounds (u0 <= u < u1, v0 <= v < v1)."""
        return [
            (o.rect[0], o.rect[1], o.rect[0] + o.rect[2], o.rect[1] + o.rect[3])
            for o in self.section.occluders
            if o.start_s <= t < o.end_s
        ]

    def active(self, t: float) -> bool:
        """True when something is hidden at ``t``."""
        return self.blank_at(t) or bool(self.rects_at(t))

    def apply(self, frame: Frame) -> Frame:
        """The frame as the camera sees it with the occlusions of ``frame.t`` (the same frame when none is active,
        else a copy with a new image; frames without an image are returned unchanged)."""
        if frame.image is None or not self.active(frame.t):
            return frame
        image = np.array(frame.image, dtype=np.uint8, copy=True, order="C")
        if self.blank_at(frame.t):
            image[...] = self.grey
        else:
            h, w = image.shape[:2]
            for u0, v0, u1, v1 in self.rects_at(frame.t):
                # Pixel (u, v) has its centre at integer coordinates: covered when its centre is inside.
                c0, r0 = max(int(np.ceil(u0)), 0), max(int(np.ceil(v0)), 0)
                c1, r1 = min(int(np.ceil(u1)), w), min(int(np.ceil(v1)), h)
                if c1 > c0 and r1 > r0:
                    image[r0:r1, c0:c1] = self.grey
        return replace(frame, image=image)

    def visible(self, corners: NDArray[np.float64], t: float) -> NDArray[np.bool_]:
        """(n,) which of the (n, 4, 2) projected tags are still seen at ``t``."""
        corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
        keep = np.ones(len(corners), dtype=bool)
        if self.blank_at(t):
            keep[:] = False
            return keep
        if len(corners) == 0:
            return keep
        lo, hi = corners.min(axis=1), corners.max(axis=1)
        for u0, v0, u1, v1 in self.rects_at(t):
            meets = (lo[:, 0] < u1) & (hi[:, 0] >= u0) & (lo[:, 1] < v1) & (hi[:, 1] >= v0)
            keep &= ~meets
        return keep


__all__ = ["Occlusion"]
