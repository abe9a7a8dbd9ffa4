"""Synthetic camera: renders the AprilTag target seen from a pose cMo through pinhole intrinsics.

Each pixel is the average of ``supersample**2`` point samples of the scene (box filter), so edges are area-sampled and
detected corners land on the true projections to a small fraction of a pixel. The tag patterns are the families'
codes of OpenCV's aruco module, turned into the AprilTag library's orientation.

Every sample is decided by its own position in the image alone (the white board: the samples whose centre is on
the board, the rule of ``vsp._core.fill_convex_polygon``; the tag's cells: the cell a sample's centre falls in, the
rule of ``vsp._core.warp_texture_nearest``; both written in ``native/render.hpp``), so the part of the image the
renderer draws (the board's bounding box, or a ``region``) does not change a pixel of it. The drawing is one native
call without the interpreter lock (``vsp._core.render_supersampled``: the samples a row at a time, their mean as
OpenCV's ``INTER_AREA`` resize takes it).
"""

from __future__ import annotations

import functools
import math
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.geometry import transform_points
from vsp.target import TargetModel

_ARUCO_DICTIONARIES = {
    "tag36h11": "DICT_APRILTAG_36h11",
    "tag25h9": "DICT_APRILTAG_25h9",
    "tag16h5": "DICT_APRILTAG_16h5",
}

_NEAR_PLANE_M = 1e-3
_MAX_ENTRY = 1e100  # the native drawing's bound on a matrix entry (vsp._core.warp_texture_nearest)


@functools.lru_cache(maxsize=4096)
def tag_bits(family: str, tag_id: int) -> NDArray[np.uint8]:
    """The tag's pattern including its black border, one value (0 or 255) per cell, rows top to bottom."""
    if family not in _ARUCO_DICTIONARIES:
        raise ValueError(
            f"target.family: cannot render family {family!r}; renderable: {sorted(_ARUCO_DICTIONARIES)}"
        )
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, _ARUCO_DICTIONARIES[family]))
    n_codes = dictionary.bytesList.shape[0]
    if not 0 <= tag_id < n_codes:
        raise ValueError(f"target.tags: id {tag_id} is not in family {family} (ids 0..{n_codes - 1})")
    cells = dictionary.markerSize + 2
    bits = cv2.aruco.generateImageMarker(dictionary, int(tag_id), cells, borderBits=1)
    # OpenCV stores the AprilTag codes rotated by 180 deg with respect to the AprilTag library's tag frame (x right,
    # y down, z into the tag; corner p[0] at (-s/2, +s/2)), which ViSP's detector and vsp's target model use.
    texture = np.ascontiguousarray(np.rot90(bits, 2)).astype(np.uint8, copy=False)
    texture.setflags(write=False)
    return texture


class SyntheticCamera:
    """Renders grayscale frames of an AprilTag target.

    A planar target (every tag on the plane z = 0) is drawn on one white board that extends ``target.border_cells``
    cells beyond its tags; a target on several planes gets a white board per tag (the tag and its margin), drawn
    far to near, and a tag seen from behind is not drawn.

    Parameters
    ----------
    intrinsics:
        True camera intrinsics (the renderer always uses the true ones).
    target:
        The target model.
    supersample:
        Samples per pixel along each axis.
    background:
        Grey level of everything that is not the board.
    image_noise_std, blur_sigma:
        Gaussian image noise (grey levels) and Gaussian blur (pixels) applied after rendering.
    seed:
        Seed of the image-noise generator.
    """

    def __init__(
        self,
        intrinsics: CameraIntrinsics,
        target: TargetModel,
        supersample: int = 4,
        background: int = 90,
        image_noise_std: float = 0.0,
        blur_sigma: float = 0.0,
        seed: int = 0,
    ) -> None:
        if supersample < 1:
            raise ValueError("supersample must be >= 1")
        self.intrinsics = intrinsics
        self.target = target
        self.supersample = int(supersample)
        self.background = int(background)
        self.image_noise_std = float(image_noise_std)
        self.blur_sigma = float(blur_sigma)
        self._rng = np.random.default_rng(seed)
        self._textures = [tag_bits(target.family, t.id) for t in target.tags]
        self._board = self._board_corners()
        self._texel_frames: dict[tuple[int, tuple[float, float]], NDArray[np.float64]] = {}
        from vsp import _core  # native, imported at first use of a renderer (keeps ``import vsp`` light)

        self._render_samples = _core.render_supersampled
        k = self.supersample
        # Sample (X, Y) of the whole supersampled image is the image point u = (X - (k-1)/2) / k (same for v): the
        # samples' coordinates do not depend on the part drawn.
        self._samples_from_image = np.array([[k, 0.0, (k - 1) / 2.0], [0.0, k, (k - 1) / 2.0], [0.0, 0.0, 1.0]])

    def _board_corners(self) -> NDArray[np.float64]:
        lo = np.full(2, np.inf)
        hi = np.full(2, -np.inf)
        for i, tag in enumerate(self.target.tags):
            cells = self._textures[i].shape[0]
            margin = tag.size / (cells) * self.target.border_cells
            corners = self.target.tag_corners(i)[:, :2]
            lo = np.minimum(lo, corners.min(axis=0) - margin)
            hi = np.maximum(hi, corners.max(axis=0) + margin)
        return np.array([[lo[0], lo[1], 0], [hi[0], lo[1], 0], [hi[0], hi[1], 0], [lo[0], hi[1], 0]])

    def render(
        self, cMo: NDArray[np.float64], region: tuple[int, int, int, int] | None = None,
        out: NDArray[np.uint8] | None = None,
    ) -> NDArray[np.uint8]:
        """Render the frame seen from the camera pose ``cMo`` (pose of the target in the camera frame).

        ``region``: draw the image rectangle ``(x0, y0, x1, y1)`` (clipped to the image) and leave the rest
        background; its pixels are those of the same rectangle of a full drawing, bit for bit. Default: the board's
        bounding box (everything outside it is background anyway).

        ``out``: draw into this (height, width) uint8 array, every pixel of it written (e.g. a frame ring's slot:
        the frame is drawn where it is recorded from, never copied), and return it; default: a new array.
        """
        if not self.target.planar:
            return self._render_faces(cMo, region, out)
        cam = self.intrinsics
        frame = self._frame_buffer(out)
        board_c = transform_points(cMo, self._board)
        if (board_c[:, 2] <= _NEAR_PLANE_M).any():
            # The board crosses the camera plane: no faithful planar projection; show nothing (target lost).
            return self._finish(self._background(frame))
        board_uv = cam.project(board_c)
        roi = self._roi(board_uv) if region is None else self._clip(region)
        if roi is None:
            return self._finish(self._background(frame))
        samples_from_image = self._samples_from_image
        layers: list[tuple[str, NDArray[Any], Any]] = [("fill", _apply_h(samples_from_image, board_uv), 255)]
        A = cam.matrix
        # Homography of the plane z = 0: image ~ A [r1 r2 t] (X, Y, 1).
        board_to_samples = samples_from_image @ (A @ np.column_stack([cMo[:3, 0], cMo[:3, 1], cMo[:3, 3]]))
        for i, tag in enumerate(self.target.tags):
            if any(tag.tu_deg):  # turned in the plane: its own frame
                layer = self._tag_layer(samples_from_image @ A @ self._plane_to_camera(cMo, i), i)
            else:
                layer = self._tag_layer(board_to_samples, i, (tag.center[0], tag.center[1]))
            if layer is not None:
                layers.append(layer)
        self._draw(frame, roi, layers)
        return self._finish(frame)

    def _render_faces(
        self, cMo: NDArray[np.float64], region: tuple[int, int, int, int] | None = None,
        out: NDArray[np.uint8] | None = None,
    ) -> NDArray[np.uint8]:
        """A target on several planes: each tag on its own white board, far to near; a tag seen from behind or
        crossing the camera plane is not drawn (the others still are)."""
        cam = self.intrinsics
        frame = self._frame_buffer(out)
        facing = self.target.facing(cMo)
        drawn: list[tuple[float, int, NDArray[np.float64]]] = []
        for i, tag in enumerate(self.target.tags):
            cMt = self._plane_to_camera(cMo, i)  # columns: tag x, tag y, tag centre (camera frame)
            half = tag.size / 2.0 + tag.size / self._textures[i].shape[0] * self.target.border_cells
            board_c = np.array([cMt @ (sx * half, sy * half, 1.0) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))])
            if not facing[i] or np.any(board_c[:, 2] <= _NEAR_PLANE_M):
                continue
            drawn.append((float(cMt[2, 2]), i, cam.project(board_c)))
        if not drawn:
            return self._finish(self._background(frame))
        roi = self._roi(np.concatenate([uv for _, _, uv in drawn])) if region is None else self._clip(region)
        if roi is None:
            return self._finish(self._background(frame))
        layers: list[tuple[str, NDArray[Any], Any]] = []
        for _, i, board_uv in sorted(drawn, key=lambda d: -d[0]):
            layers.append(("fill", _apply_h(self._samples_from_image, board_uv), 255))
            layer = self._tag_layer(self._samples_from_image @ cam.matrix @ self._plane_to_camera(cMo, i), i)
            if layer is not None:
                layers.append(layer)
        self._draw(frame, roi, layers)
        return self._finish(frame)

    def _roi(self, uv: NDArray[np.float64]) -> tuple[int, int, int, int] | None:
        """The image rectangle (x0, y0, x1, y1) that holds the points ``uv``, or None when it is empty."""
        cam = self.intrinsics
        if not np.isfinite(uv).all():  # a pose that is not finite: nothing can be drawn
            return None
        (u_lo, v_lo), (u_hi, v_hi) = uv.min(axis=0).tolist(), uv.max(axis=0).tolist()
        x0, y0 = max(math.floor(u_lo) - 1, 0), max(math.floor(v_lo) - 1, 0)
        x1, y1 = min(math.ceil(u_hi) + 2, cam.width), min(math.ceil(v_hi) + 2, cam.height)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def _clip(self, region: tuple[int, int, int, int]) -> tuple[int, int, int, int] | None:
        """``region`` (x0, y0, x1, y1) clipped to the image, or None when nothing of it is left."""
        cam = self.intrinsics
        x0, y0 = max(int(region[0]), 0), max(int(region[1]), 0)
        x1, y1 = min(int(region[2]), cam.width), min(int(region[3]), cam.height)
        return (x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None

    def _frame_buffer(self, out: NDArray[np.uint8] | None) -> NDArray[np.uint8]:
        """Where the frame is drawn: ``out`` (checked) or a new array; its pixels are all written before it is
        returned (:meth:`_draw` or :meth:`_background`)."""
        cam = self.intrinsics
        if out is None:
            return np.empty((cam.height, cam.width), dtype=np.uint8)
        if out.shape != (cam.height, cam.width) or out.dtype != np.uint8:
            raise ValueError(
                f"render: out must be a ({cam.height}, {cam.width}) uint8 array, got {out.shape} {out.dtype}"
            )
        return out

    def _background(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        frame.fill(self.background)
        return frame

    def _draw(self, frame: NDArray[np.uint8], roi: tuple[int, int, int, int],
              layers: list[tuple[str, NDArray[Any], Any]]) -> None:
        """Draw ``layers`` (in sample coordinates, in order, over the background) into the ``roi`` of ``frame``, and
        the background around it."""
        x0, y0, x1, y1 = roi
        bg = self.background
        frame[:y0].fill(bg)
        frame[y1:].fill(bg)
        frame[y0:y1, :x0].fill(bg)
        frame[y0:y1, x1:].fill(bg)
        self._render_samples(frame[y0:y1, x0:x1], (x0, y0), self.supersample, bg, layers)

    def _plane_to_camera(self, cMo: NDArray[np.float64], i: int) -> NDArray[np.float64]:
        """(3, 3) [r1 r2 t] of tag ``i``'s frame in the camera frame: camera point = it @ (x, y, 1) of the tag plane."""
        tag = self.target.tags[i]
        cRt = cMo[:3, :3] @ tag.oRt
        return np.column_stack([cRt[:, 0], cRt[:, 1], cMo[:3, :3] @ np.asarray(tag.center, dtype=float) + cMo[:3, 3]])

    def _tag_layer(self, plane_to_samples: NDArray[np.float64], i: int,
                   center: tuple[float, float] = (0.0, 0.0)) -> tuple[str, NDArray[Any], NDArray[np.float64]] | None:
        """The layer drawing tag ``i``'s texture through ``plane_to_samples`` (plane (x, y, 1) -> sample coordinates),
        the tag centred at ``center`` of that plane: each sample takes the cell its centre falls in (nearest cell),
        samples off the tag are left as they are. None when the plane is seen edge-on (no sample to draw)."""
        texture = self._textures[i]
        # Sample -> texel; a camera in front of the plane gives w > 0 for the plane's samples (w = 1 / depth).
        try:
            samples_to_texel = np.linalg.inv(plane_to_samples @ self._plane_from_texel(i, center))
        except np.linalg.LinAlgError:  # the plane seen exactly edge-on: the tag covers no sample
            return None
        texel_from_samples = np.asarray(samples_to_texel, dtype=np.float64)
        if not np.abs(texel_from_samples).max() <= _MAX_ENTRY:  # edge-on but for rounding (or nan): no sample either
            return None
        return "warp", texture, texel_from_samples

    def _plane_from_texel(self, i: int, center: tuple[float, float]) -> NDArray[np.float64]:
        """Tag ``i``'s texel (j, i) centre -> plane point (cx - s/2 + (j + 0.5) cell, cy - s/2 + (i + 0.5) cell)
        (made once per tag and centre: the same every frame)."""
        key = (i, center)
        matrix = self._texel_frames.get(key)
        if matrix is None:
            tag = self.target.tags[i]
            cell = tag.size / self._textures[i].shape[0]
            cx, cy = center
            matrix = np.array(
                [[cell, 0.0, cx - tag.size / 2 + 0.5 * cell], [0.0, cell, cy - tag.size / 2 + 0.5 * cell],
                 [0.0, 0.0, 1.0]]
            )
            self._texel_frames[key] = matrix
        return matrix

    def _finish(self, frame: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """The blur and the image noise, into ``frame`` itself (the caller's buffer when it gave one)."""
        if self.blur_sigma > 0:
            np.copyto(frame, cv2.GaussianBlur(frame, (0, 0), self.blur_sigma))
        if self.image_noise_std > 0:
            noisy = frame + self._rng.normal(0.0, self.image_noise_std, frame.shape)
            np.copyto(frame, np.clip(np.rint(noisy), 0, 255).astype(np.uint8))
        return frame


def _apply_h(H: NDArray[np.float64], uv: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.column_stack([uv, np.ones(len(uv))]) @ H.T
    return p[:, :2] / p[:, 2:3]
