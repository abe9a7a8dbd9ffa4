"""The synthetic camera's tag warp (``vsp._core.warp_texture_nearest``): its written rule, bit for bit; a region drawn
alone equals the same region of the whole image; and it agrees with OpenCV's nearest warp but for samples on a
cell's edge."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from vsp import _core
from vsp.camera import CameraIntrinsics
from vsp.geometry import pose_from_tu
from vsp.source.synthetic import SyntheticCamera
from vsp.target import TagSpec, TargetModel


def rule(dst: NDArray[np.uint8], origin: tuple[int, int], texture: NDArray[np.uint8],
         H: NDArray[np.float64]) -> NDArray[np.uint8]:
    """The rule of native/render.hpp, pixel by pixel in numpy (float64, the same operations in the same order)."""
    out = dst.copy()
    Y, X = np.mgrid[0:dst.shape[0], 0:dst.shape[1]].astype(np.float64)
    X += origin[0]
    Y += origin[1]
    h = np.asarray(H, dtype=np.float64).ravel()
    rows, cols = texture.shape
    w = h[6] * X + (h[7] * Y + h[8])
    cu = np.zeros(dst.shape, np.int64)
    cv = np.zeros(dst.shape, np.int64)
    for k in range(cols + 1):
        c = np.float64(k) - 0.5
        cu += ((h[0] - c * h[6]) * X + ((h[1] - c * h[7]) * Y + (h[2] - c * h[8]))) >= 0
    for k in range(rows + 1):
        c = np.float64(k) - 0.5
        cv += ((h[3] - c * h[6]) * X + ((h[4] - c * h[7]) * Y + (h[5] - c * h[8]))) >= 0
    drawn = (w > 0) & (cu >= 1) & (cu <= cols) & (cv >= 1) & (cv <= rows)
    out[drawn] = texture[cv[drawn] - 1, cu[drawn] - 1]
    return out


def random_view(rng: np.random.Generator, rows: int, cols: int, width: int, height: int) -> NDArray[np.float64]:
    """texel_from_pixel of a texture seen in perspective somewhere around the image (possibly partly outside)."""
    src = np.array([[-0.5, -0.5], [cols - 0.5, -0.5], [cols - 0.5, rows - 0.5], [-0.5, rows - 0.5]], np.float32)
    centre = np.array([width, height]) * rng.uniform(0.0, 1.0, 2)
    half = rng.uniform(3.0, 0.8 * max(width, height))
    quad = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half + centre + rng.normal(0.0, half / 4, (4, 2))
    G = cv2.getPerspectiveTransform(src, quad.astype(np.float32)).astype(np.float64)
    return np.linalg.inv(G)


def test_the_native_warp_follows_its_written_rule_bit_for_bit() -> None:
    rng = np.random.default_rng(15)
    for _ in range(120):
        rows, cols = int(rng.integers(1, 12)), int(rng.integers(1, 12))
        texture = rng.integers(0, 256, (rows, cols)).astype(np.uint8)
        height, width = int(rng.integers(1, 90)), int(rng.integers(1, 90))
        H = random_view(rng, rows, cols, width, height)
        if rng.random() < 0.2:
            H = -H  # w < 0 everywhere the texture is: nothing drawn
        origin = (int(rng.integers(-60, 60)), int(rng.integers(-60, 60)))
        dst = rng.integers(0, 256, (height, width)).astype(np.uint8)
        expected = rule(dst, origin, texture, H)
        _core.warp_texture_nearest(dst, origin, texture, H)
        np.testing.assert_array_equal(dst, expected)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), x0=st.integers(0, 119), y0=st.integers(0, 89), w=st.integers(1, 120),
       h=st.integers(1, 90))
def test_a_region_drawn_alone_equals_the_same_region_of_the_whole_image(seed: int, x0: int, y0: int, w: int,
                                                                          h: int) -> None:
    rng = np.random.default_rng(seed)
    texture = rng.integers(0, 256, (8, 8)).astype(np.uint8)
    H = random_view(rng, 8, 8, 120, 90)
    whole = np.full((90, 120), 7, np.uint8)
    _core.warp_texture_nearest(whole, (0, 0), texture, H)
    x1, y1 = min(x0 + w, 120), min(y0 + h, 90)
    part = np.full((y1 - y0, x1 - x0), 7, np.uint8)
    _core.warp_texture_nearest(part, (x0, y0), texture, H)
    np.testing.assert_array_equal(part, whole[y0:y1, x0:x1])


def test_the_native_warp_agrees_with_opencv_but_for_samples_on_a_cell_edge() -> None:
    # OpenCV's nearest warp rounds its own way: the two may differ only where a sample's texel coordinate (float64
    # division) is within 1e-4 of a cell edge (a half-integer), and there at most in 1e-5 of the samples.
    rng = np.random.default_rng(5)
    differing = total = 0
    for _ in range(40):
        texture = (rng.integers(0, 2, (8, 8)) * 255).astype(np.uint8)
        H = random_view(rng, 8, 8, 400, 300)
        ours = np.full((300, 400), 90, np.uint8)
        _core.warp_texture_nearest(ours, (0, 0), texture, H)
        theirs = np.full((300, 400), 90, np.uint8)
        cv2.warpPerspective(texture, np.linalg.inv(H), (400, 300), dst=theirs, flags=cv2.INTER_NEAREST,
                            borderMode=cv2.BORDER_TRANSPARENT)
        ys, xs = np.nonzero(ours != theirs)
        p = np.stack([xs, ys, np.ones_like(xs)]).astype(np.float64)
        q = H @ p
        uv = q[:2] / q[2]
        edge_distance = np.min(np.abs(np.abs(uv - np.floor(uv)) - 0.5), axis=0)
        assert np.all(edge_distance < 1e-4), edge_distance.max()
        differing += len(xs)
        total += ours.size
    assert differing <= 1e-5 * total


def _camera(target: TargetModel, supersample: int) -> SyntheticCamera:
    return SyntheticCamera(CameraIntrinsics(160, 120, 200.0, 200.0, 79.5, 59.5), target, supersample=supersample)


@pytest.mark.parametrize("supersample", [1, 2, 3])
@pytest.mark.parametrize("planar", [True, False])
def test_a_rendered_frame_does_not_depend_on_the_part_of_the_image_drawn(supersample: int, planar: bool) -> None:
    # Planar: two tags on one board, one turned in the plane; not planar: a tag on a plane tilted 40 deg.
    tilted = (0.0, 40.0, 0.0) if not planar else (0.0, 0.0, 30.0)
    target = TargetModel("tag36h11", (TagSpec(0, 0.05, (-0.035, 0.0, 0.0)), TagSpec(1, 0.04, (0.035, 0.01, 0.0),
                                                                                     tilted)))
    assert target.planar == planar
    camera = _camera(target, supersample)
    rng = np.random.default_rng(supersample)
    for _ in range(12):
        cMo = pose_from_tu([rng.normal(0, 0.03), rng.normal(0, 0.03), rng.uniform(0.2, 0.5)],
                           np.radians(rng.normal(0, 20, 3)))
        whole = camera.render(cMo, region=(0, 0, 160, 120))
        np.testing.assert_array_equal(camera.render(cMo), whole)  # the board's bounding box: the same frame
        x0, y0 = int(rng.integers(0, 150)), int(rng.integers(0, 110))
        x1, y1 = int(rng.integers(x0 + 1, 161)), int(rng.integers(y0 + 1, 121))
        part = camera.render(cMo, region=(x0, y0, x1, y1))
        np.testing.assert_array_equal(part[y0:y1, x0:x1], whole[y0:y1, x0:x1])
        outside = np.ones(part.shape, bool)
        outside[y0:y1, x0:x1] = False
        assert np.all(part[outside] == camera.background)


def test_bad_arguments_are_refused_naming_them() -> None:
    texture = np.zeros((8, 8), np.uint8)
    H = np.eye(3)
    read_only = np.zeros((4, 4), np.uint8)
    read_only.setflags(write=False)
    with pytest.raises(ValueError, match="dst: the array is read-only"):
        _core.warp_texture_nearest(read_only, (0, 0), texture, H)
    with pytest.raises(TypeError, match="dst: expected dtype uint8"):
        _core.warp_texture_nearest(np.zeros((4, 4), np.float32), (0, 0), texture, H)
    with pytest.raises(ValueError, match="dst: expected a C-contiguous"):
        _core.warp_texture_nearest(np.zeros((4, 8), np.uint8)[:, ::2], (0, 0), texture, H)
    with pytest.raises(TypeError, match="origin: expected two integers"):
        _core.warp_texture_nearest(np.zeros((4, 4), np.uint8), (0.5, 0), texture, H)
    with pytest.raises(ValueError, match="texel_from_pixel: expected shape \\(3, 3\\)"):
        _core.warp_texture_nearest(np.zeros((4, 4), np.uint8), (0, 0), texture, np.eye(4)[:, :3])
    with pytest.raises(ValueError, match="texel_from_pixel: entry \\[1, 1\\] is not finite"):
        _core.warp_texture_nearest(np.zeros((4, 4), np.uint8), (0, 0), texture, np.diag([1.0, np.nan, 1.0]))


def test_a_convex_fill_takes_the_pixels_whose_centre_is_inside_and_is_the_same_drawn_by_regions() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        centre = rng.uniform(-10, 70, 2)
        angles = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 7))))
        poly = centre + rng.uniform(1, 40) * np.column_stack([np.cos(angles), np.sin(angles)])
        if rng.random() < 0.5:
            poly = poly[::-1]  # either way round
        whole = np.zeros((60, 70), np.uint8)
        _core.fill_convex_polygon(whole, (0, 0), poly, 200)
        # Inside or on every edge, with the rule's arithmetic (numpy, the same operations in the same order).
        Y, X = np.mgrid[0:60, 0:70].astype(np.float64)
        q = np.roll(poly, -1, axis=0)
        A, B, C = poly[:, 1] - q[:, 1], q[:, 0] - poly[:, 0], poly[:, 0] * q[:, 1] - q[:, 0] * poly[:, 1]
        s = np.sign(C.sum())
        inside = np.all([s * A[i] * X + (s * B[i] * Y + s * C[i]) >= 0 for i in range(len(poly))], axis=0)
        np.testing.assert_array_equal(whole, np.where(inside, 200, 0).astype(np.uint8))
        x0, y0 = int(rng.integers(0, 69)), int(rng.integers(0, 59))
        part = np.zeros((int(rng.integers(1, 61 - y0)), int(rng.integers(1, 71 - x0))), np.uint8)
        _core.fill_convex_polygon(part, (x0, y0), poly, 200)
        np.testing.assert_array_equal(part, whole[y0:y0 + part.shape[0], x0:x0 + part.shape[1]])


def _random_layers(rng: np.random.Generator, k: int, width: int, height: int) -> list[tuple]:
    layers: list[tuple] = []
    for _ in range(int(rng.integers(1, 4))):
        centre = rng.uniform(0, 1, 2) * (k * width, k * height)
        angles = np.sort(rng.uniform(0, 2 * np.pi, 4))
        quad = centre + rng.uniform(2, k * max(width, height)) * np.column_stack([np.cos(angles), np.sin(angles)])
        layers.append(("fill", quad, int(rng.integers(0, 256))))
        texture = rng.integers(0, 256, (int(rng.integers(1, 10)), int(rng.integers(1, 10)))).astype(np.uint8)
        layers.append(("warp", texture, random_view(rng, *texture.shape, k * width, k * height)))
    return layers


@pytest.mark.parametrize("k", [1, 2, 3, 4, 6, 17])
def test_a_supersampled_render_is_its_layers_drawn_into_a_buffer_then_resized_by_opencvs_area_mean(k: int) -> None:
    rng = np.random.default_rng(k)
    for _ in range(15):
        width, height = int(rng.integers(1, 50)), int(rng.integers(1, 40))
        origin = (int(rng.integers(-20, 20)), int(rng.integers(-20, 20)))
        layers = _random_layers(rng, k, width, height)
        background = int(rng.integers(0, 256))
        buffer = np.full((k * height, k * width), background, np.uint8)
        for kind, a, b in layers:
            if kind == "fill":
                _core.fill_convex_polygon(buffer, (k * origin[0], k * origin[1]), a, b)
            else:
                _core.warp_texture_nearest(buffer, (k * origin[0], k * origin[1]), a, b)
        expected = cv2.resize(buffer, (width, height), interpolation=cv2.INTER_AREA)
        frame = np.zeros((height + 4, width + 6), np.uint8)
        view = frame[2:2 + height, 3:3 + width]  # a view of a larger frame, as the camera draws its region
        _core.render_supersampled(view, origin, k, background, layers)
        np.testing.assert_array_equal(view, expected)
        assert not frame[:2].any() and not frame[2 + height:].any()  # nothing outside the view written
        assert not frame[:, :3].any() and not frame[:, 3 + width:].any()


@pytest.mark.parametrize("k", range(1, 9))
def test_the_mean_of_a_pixels_samples_rounds_as_opencvs_area_resize_for_every_sum(k: int) -> None:
    # Every possible sum 0 .. 255 k^2 of a k x k block, one block per pixel (255s and one partial sample), the pixels
    # in rows of 256.
    n = 255 * k * k + 1
    rows = -(-n // 256)
    sums = np.minimum(np.arange(rows * 256), n - 1)
    full, rest = np.divmod(sums, 255)
    j = np.arange(k * k)
    blocks = np.where(j < full[:, None], 255, np.where(j == full[:, None], rest[:, None], 0))
    buffer = blocks.reshape(rows, 256, k, k).transpose(0, 2, 1, 3).reshape(rows * k, 256 * k).astype(np.uint8)
    expected = cv2.resize(buffer, (256, rows), interpolation=cv2.INTER_AREA)
    out = np.zeros((rows, 256), np.uint8)
    # A texture holding the samples, drawn one sample per texel: texel (u, v) = sample (u, v).
    _core.render_supersampled(out, (0, 0), k, 0, [("warp", buffer, np.eye(3))])
    np.testing.assert_array_equal(out, expected)


def test_bad_layers_are_refused_naming_them() -> None:
    out = np.zeros((4, 4), np.uint8)
    with pytest.raises(ValueError, match="layers\\[0\\]: unknown layer kind 'blur'"):
        _core.render_supersampled(out, (0, 0), 2, 0, [("blur", np.zeros((3, 2)), 1)])
    with pytest.raises(TypeError, match="layers\\[1\\]: expected"):
        _core.render_supersampled(out, (0, 0), 2, 0, [("fill", np.eye(3)[:, :2], 1), ("fill",)])
    with pytest.raises(ValueError, match="layers\\[0\\] vertices: needs at least 3 points"):
        _core.render_supersampled(out, (0, 0), 2, 0, [("fill", np.zeros((2, 2)), 1)])
    with pytest.raises(ValueError, match="supersample: expected 1..64"):
        _core.render_supersampled(out, (0, 0), 0, 0, [])
    with pytest.raises(ValueError, match="dst: the pixels of a row must be adjacent"):
        _core.render_supersampled(np.zeros((4, 8), np.uint8)[:, ::2], (0, 0), 1, 0, [])


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_the_warp_follows_its_rule_for_any_allowed_matrix_tiny_or_huge_entries_included(data: st.DataObject) -> None:
    entry = st.one_of(st.floats(-1e100, 1e100, allow_nan=False), st.sampled_from([0.0, -0.0, 5e-324, -1e-300]))
    H = np.array(data.draw(st.lists(entry, min_size=9, max_size=9))).reshape(3, 3)
    origin = (data.draw(st.integers(-10**9, 10**9 - 40)), data.draw(st.integers(-10**9, 10**9 - 30)))
    texture = np.arange(12, dtype=np.uint8).reshape(3, 4) + 1
    dst = np.zeros((30, 40), np.uint8)
    expected = rule(dst, origin, texture, H)
    _core.warp_texture_nearest(dst, origin, texture, H)
    np.testing.assert_array_equal(dst, expected)


def test_entries_too_large_for_the_rule_are_refused() -> None:
    with pytest.raises(ValueError, match="texel_from_pixel: entries beyond 1e100"):
        _core.warp_texture_nearest(np.zeros((4, 4), np.uint8), (0, 0), np.zeros((2, 2), np.uint8),
                                   np.diag([1.0, 1e101, 1.0]))
    with pytest.raises(ValueError, match="layers\\[0\\] vertices: entries beyond 1e100"):
        _core.render_supersampled(np.zeros((4, 4), np.uint8), (0, 0), 1, 0,
                                  [("fill", np.array([[0.0, 0.0], [1e120, 0.0], [0.0, 1.0]]), 1)])
