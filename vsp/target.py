"""The target: AprilTags lying on the plane z = 0 of the target frame o.

Corner order, shared by the model and the detector (ViSP's ``vpDetectorAprilTag`` polygon order): seen with the
target frame's x axis to the right and y axis down (camera looking along +z of o), corners are
0 = (-s/2, +s/2), 1 = (+s/2, +s/2), 2 = (+s/2, -s/2), 3 = (-s/2, -s/2) around the tag centre, s the black-square edge.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

# Unit corner offsets in the documented order (multiplied by s/2).
CORNER_OFFSETS = np.array([[-1.0, 1.0], [1.0, 1.0], [1.0, -1.0], [-1.0, -1.0]])


@dataclass(frozen=True)
class TagSpec:
    """One tag: its id, the edge of its black square (m) and its centre in the target frame (z = 0)."""

    id: int
    size: float
    center: tuple[float, float, float]


@dataclass(frozen=True)
class TargetModel:
    """A planar target made of AprilTags of one family."""

    family: str
    tags: tuple[TagSpec, ...]
    border_cells: float = 2.0  # white margin around each tag, in tag cells (bits)
    _index: dict[int, int] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        self._index.update({t.id: i for i, t in enumerate(self.tags)})

    @property
    def ids(self) -> list[int]:
        return [t.id for t in self.tags]

    def tag_index(self, tag_id: int) -> int | None:
        """Position of ``tag_id`` in ``tags`` or None when the tag is not part of the model."""
        return self._index.get(int(tag_id))

    def tag_corners(self, i: int) -> Array:
        """(4, 3) corners of tag number ``i`` (position in ``tags``) in the target frame."""
        t = self.tags[i]
        c = np.asarray(t.center, dtype=float)
        xy = c[:2] + CORNER_OFFSETS * t.size / 2.0
        return np.column_stack([xy, np.zeros(4)])

    @cached_property
    def points(self) -> Array:
        """(4 n_tags, 3) all tag corners, tag by tag in model order (computed once, read-only)."""
        points = np.concatenate([self.tag_corners(i) for i in range(len(self.tags))])
        points.setflags(write=False)
        return points

    @cached_property
    def centroid(self) -> Array:
        centroid = self.points.mean(axis=0)
        centroid.setflags(write=False)
        return centroid
