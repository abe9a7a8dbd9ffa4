"""The native boundary never crashes: every function of ``vsp._core`` answers arbitrary input with a valid result or
a Python exception (TypeError, ValueError, RuntimeError) carrying a message, never a segfault, an abort, a hang or a
result of the wrong shape, dtype or range.

Property-based (hypothesis): random shapes, dtypes, strides (sliced, transposed, reversed views), empty and huge
arrays, NaN/inf/1e308 coordinates, random and rendered images (real tags, cropped, noisy, shifted), random point
sets, random settings, and values that are not arrays at all.

Budget: ``FUZZ_SCALE`` times the per-test ``max_examples`` below; at scale 1 the module runs > 10,000 cases in well
under a minute on 2 cores. A longer run: ``VSP_FUZZ_SCALE=20 python3 -m pytest -q tests/test_fuzz_native.py``
(add ``--hypothesis-show-statistics`` for the number of cases each test ran). See docs/reliability.md.
"""

from __future__ import annotations

import os
from typing import Any, Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import vsp._core as core
from vsp.camera import CameraIntrinsics
from vsp.geometry import pose_from_tu
from vsp.source.synthetic import SyntheticCamera
from vsp.target import TagSpec, TargetModel

FUZZ_SCALE = max(1, int(os.environ.get("VSP_FUZZ_SCALE", "1")))

#: The exceptions the native module documents; anything else (SystemError, a crash) is a bug.
ALLOWED = (TypeError, ValueError, RuntimeError)


def fuzz(n: int) -> Callable[[Any], Any]:
    """Hypothesis settings for a fuzz test of ``n`` cases (times VSP_FUZZ_SCALE)."""
    return settings(
        max_examples=n * FUZZ_SCALE,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much],
        database=None,
    )


def attempt(fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any | None:
    """Call ``fn``: its result, or None when it raised one of the documented exceptions with a message."""
    name = getattr(fn, "__name__", "call")
    try:
        result = fn(*args, **kwargs)
    except ALLOWED as e:
        assert str(e), f"{type(e).__name__} without a message"
        event(f"{name}: {type(e).__name__}")
        return None
    event(f"{name}: result")
    return result


# -- strategies ---------------------------------------------------------------------------------------------------

SPECIAL_FLOATS = [0.0, -0.0, 1.0, -1.0, 0.5, 1e-300, -1e-300, 1e300, -1e300, 1.7e308, -1.7e308, np.inf, -np.inf,
                  np.nan, 320.0, 600.0]
floats_any = st.one_of(
    st.sampled_from(SPECIAL_FLOATS),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.floats(-1e4, 1e4),
)
floats_sane = st.floats(-2e3, 2e3, allow_nan=False, allow_infinity=False)

JUNK = [None, "abc", b"\x00\x01", 3, -1, 2.5, True, [], (), [[1, 2], [3]], {"a": 1}, object(), [None, None],
        "tag36h11", [[1.0, 2.0]] * 4, complex(1, 2), slice(1, 2), 2**80]

DTYPES = [np.uint8, np.int8, np.uint16, np.int16, np.int32, np.uint32, np.int64, np.uint64, np.float16,
          np.float32, np.float64, np.longdouble, np.complex64, np.complex128, np.bool_, np.dtype("U3"),
          np.dtype("S2"), np.dtype("datetime64[s]"), np.dtype([("a", np.float64), ("b", np.int32)]),
          np.dtype(object)]


@st.composite
def views(draw: st.DrawFn, base: np.ndarray) -> np.ndarray:
    """``base`` or a non-contiguous / reordered / read-only view of it."""
    kind = draw(st.sampled_from(["same", "same", "transpose", "reverse", "step", "fortran", "readonly"]))
    if base.ndim == 0 or kind == "same":
        return base
    if kind == "transpose":
        return base.T
    if kind == "reverse":
        return base[::-1]
    if kind == "step":
        big = np.repeat(base, 2, axis=0) if base.shape[0] else base
        return big[::2]
    if kind == "fortran":
        return np.asfortranarray(base)
    ro = base.view()
    ro.setflags(write=False)
    return ro


def _fill(shape: tuple[int, ...], dtype: np.dtype, rng: np.random.Generator, special: bool) -> np.ndarray:
    dtype = np.dtype(dtype)
    n = int(np.prod(shape)) if shape else 1
    if dtype.kind in "fc":
        vals = rng.normal(0, 300, n)
        if special and n:
            idx = rng.integers(0, n, max(1, n // 4))
            vals[idx] = rng.choice([np.nan, np.inf, -np.inf, 1e300, -1e300, 0.0], len(idx))
        with np.errstate(over="ignore", invalid="ignore"):
            return vals.astype(dtype).reshape(shape)
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        return rng.integers(info.min, info.max, n, dtype=dtype, endpoint=True).reshape(shape)
    if dtype.kind == "b":
        return rng.integers(0, 2, n).astype(bool).reshape(shape)
    if dtype.kind == "O":
        return np.array([rng.normal() if i % 2 else None for i in range(n)], dtype=object).reshape(shape)
    return np.zeros(shape, dtype=dtype)


@st.composite
def arrays_any(draw: st.DrawFn, shape: Any = None, dtypes: Any = None) -> np.ndarray:
    """An array of a random dtype and shape (0 to 4 dimensions, empty ones included), possibly a strided view."""
    if shape is None:
        shape = draw(st.lists(st.integers(0, 9), min_size=0, max_size=4).map(tuple))
    dtype = draw(st.sampled_from(DTYPES) if dtypes is None else dtypes)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    base = _fill(shape, dtype, rng, draw(st.booleans()))
    return draw(views(base))


@st.composite
def points(draw: st.DrawFn, cols: int, min_rows: int = 0, max_rows: int = 12) -> Any:
    """Mostly (n, cols) real arrays (random values, specials, duplicates, collinear sets), sometimes anything."""
    kind = draw(st.sampled_from(["finite", "finite", "finite", "finite", "values", "grid", "collinear", "repeated",
                                 "any", "junk", "list"]))
    if kind == "junk":
        return draw(st.sampled_from(JUNK))
    if kind == "any":
        return draw(arrays_any())
    n = draw(st.integers(min_rows, max_rows))
    if kind == "finite":  # random, finite, over many magnitudes
        scale = draw(st.sampled_from([1e-6, 1.0, 1e3, 1e9, 1e150]))
        a = draw(hnp.arrays(np.float64, (n, cols), elements=st.floats(-1.0, 1.0), fill=st.nothing())) * scale
    elif kind == "values":
        a = draw(hnp.arrays(np.float64, (n, cols), elements=floats_any))
    elif kind == "grid":
        a = draw(hnp.arrays(np.float64, (n, cols), elements=floats_sane, fill=st.nothing()))
    elif kind == "collinear":
        t = draw(hnp.arrays(np.float64, (n, 1), elements=floats_sane))
        d = draw(hnp.arrays(np.float64, (1, cols), elements=floats_sane))
        a = t * d + draw(hnp.arrays(np.float64, (1, cols), elements=floats_sane))
    else:
        a = np.repeat(draw(hnp.arrays(np.float64, (1, cols), elements=floats_sane)), n, axis=0)
    dtype = draw(st.sampled_from([np.float64, np.float64, np.float32, np.int32, np.int64, np.float16]))
    with np.errstate(over="ignore", invalid="ignore"):
        a = a.astype(dtype)
    if kind == "list":
        return a.tolist()
    return draw(views(a))


@st.composite
def point_pairs(draw: st.DrawFn, cols_a: int, cols_b: int, max_rows: int = 12) -> tuple[Any, Any]:
    """Two point sets of the same length (mostly: then only their values are bad, if anything), else unrelated."""
    if draw(st.integers(0, 4)) == 0:
        return draw(points(cols_a, max_rows=max_rows)), draw(points(cols_b, max_rows=max_rows))
    n = draw(st.integers(0, max_rows))
    return draw(points(cols_a, n, n)), draw(points(cols_b, n, n))


def _rendered_tags() -> list[tuple[str, np.ndarray]]:
    """A few real tag images (tags the detector finds), as seeds for cropping, shifting and noise."""
    out = []
    for family, ids in (("tag36h11", (0, 7)), ("tag16h5", (3,)), ("tag25h9", (1, 2))):
        target = TargetModel(family, tuple(TagSpec(i, 0.05, (0.07 * k, 0.0, 0.0)) for k, i in enumerate(ids)))
        for w, h, z, tu in ((96, 72, 0.30, (0.0, 0.0, 0.0)), (160, 120, 0.35, (20.0, -15.0, 30.0))):
            cam = CameraIntrinsics(w, h, 0.9 * w, 0.9 * w, w / 2 - 0.5, h / 2 - 0.5)
            cMo = pose_from_tu((-0.035 * (len(ids) - 1), 0.0, z), np.radians(tu))
            out.append((family, SyntheticCamera(cam, target, supersample=2).render(cMo)))
    return out


RENDERED = _rendered_tags()
FAMILIES = [f for f in core.apriltag_families()]


@st.composite
def images(draw: st.DrawFn) -> Any:
    """Mostly valid grey frames (random, constant, striped, rendered tags cropped/shifted/noisy; 0 to ~200 px a
    side, thin ones included); sometimes wrong dtype, ndim, layout, or not an array."""
    kind = draw(st.sampled_from(["random", "rendered", "rendered", "rendered", "constant", "stripes", "wrong",
                                 "junk", "thin"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    if kind == "junk":
        return draw(st.sampled_from(JUNK))
    if kind == "wrong":
        return draw(arrays_any())
    if kind == "thin":
        shape = draw(st.sampled_from([(1, 1), (1, 200), (200, 1), (2, 64), (7, 7), (8, 8), (9, 33), (3, 500),
                                      (0, 10), (10, 0)]))
        return rng.integers(0, 256, shape, dtype=np.uint8)
    if kind == "random":
        h, w = draw(st.integers(1, 160)), draw(st.integers(1, 160))
        return rng.integers(0, 256, (h, w), dtype=np.uint8)
    if kind == "constant":
        h, w = draw(st.integers(1, 160)), draw(st.integers(1, 160))
        return np.full((h, w), draw(st.integers(0, 255)), np.uint8)
    if kind == "stripes":
        h, w = draw(st.integers(1, 160)), draw(st.integers(1, 160))
        period = draw(st.integers(1, 12))
        return np.ascontiguousarray(((np.arange(w)[None, :] // period) % 2 * 255).astype(np.uint8).repeat(h, 0))
    _, img = draw(st.sampled_from(RENDERED))
    h, w = img.shape
    y0, x0 = draw(st.integers(0, h - 1)), draw(st.integers(0, w - 1))
    y1, x1 = draw(st.integers(y0 + 1, h)), draw(st.integers(x0 + 1, w))
    out = img[y0:y1, x0:x1]
    if draw(st.booleans()):
        out = out.astype(np.int16) + rng.normal(0, draw(st.sampled_from([2.0, 20.0, 80.0])), out.shape)
        out = np.clip(out, 0, 255).astype(np.uint8)
    if draw(st.booleans()):
        out = np.roll(out, (draw(st.integers(-20, 20)), draw(st.integers(-20, 20))), axis=(0, 1))
    if draw(st.booleans()):
        out = out[::-1]  # a mirrored tag decodes as nothing (or, rarely, as another id)
    return np.ascontiguousarray(out) if draw(st.integers(0, 9)) else out


# -- result checks -----------------------------------------------------------------------------------------------


def check_detections(result: Any, image: np.ndarray) -> None:
    ids, corners = result[0], result[1]
    assert isinstance(ids, np.ndarray) and ids.dtype == np.int32 and ids.ndim == 1
    assert isinstance(corners, np.ndarray) and corners.dtype == np.float64 and corners.shape == (len(ids), 4, 2)
    assert np.all(np.isfinite(corners))
    assert np.all(ids >= 0)
    h, w = image.shape
    # Each tag is a strictly convex quadrilateral, its corners clockwise on screen (u right, v down) ...
    sides = np.roll(corners, -1, axis=1) - corners
    cross = sides[..., 0] * np.roll(sides, -1, axis=1)[..., 1] - sides[..., 1] * np.roll(sides, -1, axis=1)[..., 0]
    assert np.all(cross < 0.0)
    # ... on the frame, or beyond it by at most half its longest side (the hidden corner of a tag cut by the border).
    margin = 0.5 * np.linalg.norm(sides, axis=2).max(axis=1, initial=0.0)[:, None] + 2.0
    assert np.all(corners[..., 0] >= -margin) and np.all(corners[..., 0] <= w - 1 + margin)
    assert np.all(corners[..., 1] >= -margin) and np.all(corners[..., 1] <= h - 1 + margin)


def check_pose(cMo: Any) -> None:
    assert isinstance(cMo, np.ndarray) and cMo.shape == (4, 4) and cMo.dtype == np.float64
    assert np.all(np.isfinite(cMo)), cMo
    np.testing.assert_array_equal(cMo[3], [0, 0, 0, 1])
    R = cMo[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
    assert np.linalg.det(R) > 0


def check_homography(G: Any) -> None:
    assert isinstance(G, np.ndarray) and G.shape == (3, 3) and G.dtype == np.float64
    assert np.all(np.isfinite(G))
    assert abs(np.linalg.norm(G) - 1.0) < 1e-9 and G[2, 2] >= 0.0


# -- AprilTag detection -------------------------------------------------------------------------------------------

DETECTORS = [core.AprilTagDetector("tag36h11"), core.AprilTagDetector("tag16h5", quad_decimate=2.0),
             core.AprilTagDetector("tag25h9", quad_decimate=1.5, quad_sigma=0.8, refine_corners=True),
             core.AprilTagDetector("tag36h11", quad_decimate=3.0, refine_edges=False, refine_corners=True,
                                   decode_sharpening=0.0, threads=2)]


@fuzz(1500)
@given(st.sampled_from(range(len(DETECTORS))), images())
def test_detect_answers_any_image_with_valid_detections_or_a_python_error(which: int, image: Any) -> None:
    result = attempt(DETECTORS[which].detect, image)
    if result is not None:
        check_detections(result, image)


@st.composite
def rois_inside(draw: st.DrawFn) -> tuple[int, int, int, int]:
    """A rectangle inside a 200 x 200 frame or smaller (images are at most 200 px a side; bigger ones are refused)."""
    x, y = draw(st.integers(0, 199)), draw(st.integers(0, 199))
    return x, y, draw(st.integers(1, 200 - x)), draw(st.integers(1, 200 - y))


@fuzz(1000)
@given(
    st.sampled_from(range(len(DETECTORS))),
    images(),
    st.one_of(
        rois_inside(), rois_inside(), rois_inside(), st.just((0, 0, 8, 8)),
        st.tuples(*[st.integers(-300, 300)] * 4),
        st.tuples(*[st.sampled_from([0, 1, -1, 2**31 - 1, 2**31, -(2**31), 2**63 - 1, -(2**63), 2**64, 16])] * 4),
        st.lists(st.integers(-5, 200), min_size=0, max_size=6),
        st.tuples(*[floats_any] * 4),
        st.sampled_from(JUNK),
        arrays_any(),
    ),
)
def test_detect_roi_answers_any_rectangle_with_detections_inside_it_or_a_python_error(
    which: int, image: Any, roi: Any
) -> None:
    result = attempt(DETECTORS[which].detect_roi, image, roi)
    if result is not None:
        check_detections(result, image)
        # Inside the rectangle, 3 px from its sides that are not sides of the frame (a tag cut there is dropped).
        x, y, w, h = (int(r) for r in roi)
        H, W = image.shape
        u, v = result[1][..., 0], result[1][..., 1]
        assert np.all(u >= x + 3) if x > 0 else True
        assert np.all(v >= y + 3) if y > 0 else True
        assert np.all(u <= x + w - 4) if x + w < W else True
        assert np.all(v <= y + h - 4) if y + h < H else True


settings_values = st.one_of(floats_any, st.integers(-(2**40), 2**40), st.sampled_from(JUNK))


@fuzz(600)
@given(
    st.one_of(st.sampled_from(["tag16h5", "tag25h9", "tag16h5", "tagCircle21h7", "tagStandard41h12", ""]),
              st.text(max_size=12), st.sampled_from(JUNK)),
    settings_values, settings_values, settings_values, settings_values, settings_values, settings_values,
)
def test_detector_settings_are_validated_or_used(family, decimate, sigma, threads, refine, sharpening, corners):
    detector = attempt(core.AprilTagDetector, family, decimate, sigma, threads, refine, sharpening, corners)
    if detector is not None:
        assert detector.family == family and 1.0 <= detector.quad_decimate <= 64.0
        assert 0.0 <= detector.quad_sigma <= 100.0 and 1 <= detector.threads <= 64
        img = RENDERED[2][1] if family == "tag16h5" else RENDERED[4][1]
        check_detections(detector.detect(img), img)


@st.composite
def tracker_settings(draw: st.DrawFn) -> tuple[Any, ...]:
    """Half of the time every setting in its documented range, otherwise each anything (NaN, huge, out of range)."""
    valid = draw(st.booleans())

    def pick(good: st.SearchStrategy[Any], bad: st.SearchStrategy[Any] = floats_any) -> Any:
        return draw(good if valid or draw(st.booleans()) else bad)

    return (
        draw(st.sampled_from(["tag16h5", "tag25h9"])),
        pick(st.sampled_from([1.0, 1.5, 2.0, 3.0, 4.0])),
        draw(st.booleans()),
        pick(st.floats(0.0, 10.0)),
        pick(st.floats(0.0, 100.0)),
        pick(st.floats(0.01, 1.0)),
        draw(st.booleans()),
        pick(st.sampled_from([0.0, -4.0, -20.0, -1e4, 1.0, 2.0, 64.0]),
             st.one_of(floats_any, st.sampled_from([0.5, 65.0, -1e5]))),
        pick(st.integers(0, 5), st.integers(-(2**31), -1)),
    )


@st.composite
def frame_sequences(draw: st.DrawFn) -> list[Any]:
    """A tag moving through the frame (shifted, cropped, noisy copies of one rendered image, same size or not), or
    unrelated frames."""
    if draw(st.booleans()):
        return draw(st.lists(images(), min_size=1, max_size=6))
    _, img = draw(st.sampled_from(RENDERED))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    frames = []
    du, dv = draw(st.integers(-6, 6)), draw(st.integers(-6, 6))
    for k in range(draw(st.integers(2, 8))):
        f = np.roll(img, (k * dv, k * du), axis=(0, 1))
        if draw(st.integers(0, 4)) == 0:
            f = np.clip(f + rng.normal(0, 30, f.shape), 0, 255).astype(np.uint8)
        if draw(st.integers(0, 5)) == 0:
            f = np.ascontiguousarray(f[: draw(st.integers(1, f.shape[0]))])  # the frame size changes
        frames.append(f)
    return frames


@fuzz(400)
@given(tracker_settings(), frame_sequences())
def test_tracker_survives_any_settings_and_any_sequence_of_frames(settings_: tuple[Any, ...], frames: list[Any]):
    family, decimate, use_roi, margin, min_margin, max_fraction, predict, roi_decimate, redetect = settings_
    tracker = attempt(
        core.TagTrackerCore, family, decimate, 0.0, 1, True, 0.25, False, use_roi, margin, min_margin,
        max_fraction, predict, roi_decimate, redetect,
    )
    if tracker is None:
        return
    processed = 0
    for img in frames:
        result = attempt(tracker.process, img)
        if result is None:
            continue
        processed += 1
        check_detections(result[:2], img)
        assert result[2] in ("roi", "full")
        roi = tracker.last_roi
        if roi is not None:
            x, y, w, h = roi
            assert 0 <= x and 0 <= y and w >= 1 and h >= 1 and x + w <= img.shape[1] and y + h <= img.shape[0]
    assert tracker.frames == processed and tracker.roi_frames + tracker.fallbacks <= processed
    tracker.reset()


@fuzz(1200)
@given(images(), points(2, min_rows=4, max_rows=5), st.one_of(st.sampled_from(FAMILIES + ["tag99h9"]),
                                                              st.sampled_from(JUNK)))
def test_refine_corners_returns_four_finite_corners_or_a_python_error(image, corners, family):
    result = attempt(core.refine_tag_corners, image, corners, family)
    if result is not None:
        refined, ok = result
        assert isinstance(ok, bool)
        assert refined.shape == (4, 2) and refined.dtype == np.float64 and np.all(np.isfinite(refined))
        if not ok:
            np.testing.assert_array_equal(refined, np.asarray(corners, dtype=np.float64))


@fuzz(300)
@given(st.sampled_from([(f, img, core.AprilTagDetector(f).detect(img)[1]) for f, img in RENDERED]),
       st.integers(0, 2**32 - 1), st.floats(0.0, 6.0))
def test_refine_corners_near_a_real_tag_stays_near_it(rendered, seed, spread):
    """Corners perturbed around a detected tag: refinement either declines or moves each by at most its bound."""
    family, img, corners = rendered
    assume(len(corners) > 0)
    start = corners[0] + np.random.default_rng(seed).normal(0, spread, (4, 2))
    refined, ok = core.refine_tag_corners(img, start, family)
    assert np.all(np.isfinite(refined))
    if ok:  # a corner moves by at most 2 px, or a fifth of a side for a tag at the frame border
        side = np.min(np.linalg.norm(start - np.roll(start, 1, axis=0), axis=1))
        assert np.all(np.linalg.norm(refined - start, axis=1) <= max(2.0, 0.2 * side) + 1e-9)


# -- pose ---------------------------------------------------------------------------------------------------------

intrinsic = st.one_of(st.floats(1.0, 2000.0), st.floats(1.0, 2000.0), st.floats(1.0, 2000.0),
                      st.sampled_from([600.0, 320.0, 240.0, 1e-9]), floats_any, st.sampled_from(JUNK))


@fuzz(1200)
@given(point_pairs(3, 2, max_rows=10), intrinsic, intrinsic, intrinsic, intrinsic)
def test_estimate_pose_returns_a_rigid_pose_or_a_python_error(pair, px, py, u0, v0):
    obj, img = pair
    result = attempt(core.estimate_pose, obj, img, px, py, u0, v0)
    if result is not None:
        cMo, residual = result
        check_pose(cMo)
        assert isinstance(residual, float) and residual >= 0.0


@fuzz(1200)
@given(point_pairs(3, 2, max_rows=10), intrinsic, intrinsic, intrinsic, intrinsic)
def test_pose_hypotheses_are_rigid_poses_sorted_by_residual_or_a_python_error(pair, px, py, u0, v0):
    obj, img = pair
    result = attempt(core.estimate_pose_hypotheses, obj, img, px, py, u0, v0)
    if result is not None:
        assert isinstance(result, list) and len(result) == 2
        for cMo, residual in result:
            check_pose(cMo)
            assert residual >= 0.0
        assert result[0][1] <= result[1][1]


@st.composite
def planar_views(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """A real target (planar, or 3-D for a third of them) seen from a random pose (possibly behind the camera or
    grazing), pixels with noise."""
    n = draw(st.integers(4, 9))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    depth = draw(st.sampled_from([0.0, 0.0, 0.1]))
    P = np.column_stack([rng.uniform(-0.2, 0.2, (n, 2)), rng.uniform(-depth, depth, n)])
    t = (draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.3, 3.0)))
    tu = np.radians([draw(st.floats(-180, 180)) for _ in range(3)])
    cMo = pose_from_tu(t, tu)
    Pc = P @ cMo[:3, :3].T + cMo[:3, 3]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # points at depth ~0: dropped below
        uv = 600.0 * Pc[:, :2] / Pc[:, 2:3] + [320.0, 240.0]
    uv = uv + rng.normal(0, draw(st.sampled_from([0.0, 0.5, 50.0])), uv.shape)
    assume(np.all(np.isfinite(uv)))
    return P, uv


@fuzz(600)
@given(planar_views())
def test_pose_of_real_views_from_any_pose_is_rigid_or_a_python_error(view):
    P, uv = view
    for fn in (core.estimate_pose, core.estimate_pose_hypotheses):
        result = attempt(fn, P, uv, 600.0, 600.0, 320.0, 240.0)
        if result is not None:
            for cMo, residual in result if isinstance(result, list) else [result]:
                check_pose(cMo)
                assert residual >= 0.0


@st.composite
def planar_batches(draw: st.DrawFn) -> tuple[Any, Any]:
    """Model points (m, 3) and N runs of image points (N, m, 2) (mostly: then only their values are bad, if
    anything), else unrelated arrays or junk."""
    if draw(st.booleans()):  # views of a planar target, maybe noisy, maybe from behind or edge-on
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        m, runs = draw(st.integers(3, 10)), draw(st.integers(1, 4))
        P = np.column_stack([rng.uniform(-0.1, 0.1, (m, 2)), np.zeros(m)])
        tz = draw(st.sampled_from([0.5, 2.0, 0.01, -1.0]))
        poses = [pose_from_tu((0.0, 0.0, tz), rng.normal(0.0, 0.8, 3)) for _ in range(runs)]
        xy = np.array([(P @ c[:3, :3].T + c[:3, 3]) for c in poses])
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = xy[..., :2] / xy[..., 2:3] + rng.normal(0.0, draw(st.sampled_from([0.0, 1e-3])), (runs, m, 2))
        return P, xy
    P = draw(points(3, max_rows=10))
    if draw(st.integers(0, 4)) == 0 or not isinstance(P, np.ndarray) or P.ndim != 2:
        return P, draw(st.one_of(arrays_any(), st.sampled_from(JUNK)))
    runs = draw(st.integers(0, 4))
    dtypes = st.sampled_from([np.float64, np.float64, np.float32, np.int32])
    return P, draw(arrays_any(shape=(runs, P.shape[0], 2), dtypes=dtypes))


@fuzz(800)
@given(planar_batches(), st.sampled_from([1e-8, 0.0, 1.0, np.inf, np.nan, -1.0]), st.sampled_from([20, 0, 1, -3]))
def test_planar_poses_are_rigid_poses_or_nan_with_a_status_or_a_python_error(batch, step_tol, max_iterations):
    P, xy = batch
    result = attempt(core.planar_poses, P, xy, step_tol, max_iterations)
    if result is not None:
        cMo, status = result
        n = np.asarray(xy).shape[0]
        assert cMo.shape == (n, 4, 4) and cMo.dtype == np.float64
        assert status.shape == (n,) and status.dtype == np.int32 and set(status.tolist()) <= {0, 1, 2}
        for j in range(n):
            event(f"planar_poses: status {status[j]}")
            if status[j] == 0:
                check_pose(cMo[j])
            else:
                assert np.isnan(cMo[j]).all()


# -- homography ---------------------------------------------------------------------------------------------------


@st.composite
def homography_settings(draw: st.DrawFn) -> tuple[Any, ...]:
    """(method, threshold, max_iterations, confidence, seed): half of the time all valid, else each anything."""
    valid = draw(st.booleans())

    def pick(good: st.SearchStrategy[Any], bad: st.SearchStrategy[Any]) -> Any:
        return draw(good if valid or draw(st.booleans()) else bad)

    return (
        pick(st.sampled_from(["dlt", "ransac"]), st.sampled_from(["RANSAC", "", "lmeds", "dlt "])),
        pick(st.floats(1e-3, 1e3), st.one_of(floats_any, st.sampled_from([0.0, -1.0]))),
        pick(st.integers(1, 300), st.sampled_from([0, -5, 2**31, -(2**31), 2**63])),
        pick(st.floats(0.5, 0.9999), st.one_of(floats_any, st.sampled_from([0.0, 1.0]))),
        pick(st.integers(0, 2**64 - 1), st.sampled_from([-1, 2**64])),
    )


@fuzz(1200)
@given(point_pairs(2, 2, max_rows=14), homography_settings())
def test_estimate_homography_returns_a_normalised_homography_or_a_python_error(pair, settings_):
    p_star, p = pair
    method, threshold, max_iterations, confidence, seed = settings_
    # (RANSAC's max_iterations is honoured as given: values beyond 2**31 - 1 are refused, large legal ones would
    # only make the test slow on point sets without a consensus.)
    result = attempt(core.estimate_homography, p_star, p, method, threshold, max_iterations, confidence, seed)
    if result is not None:
        G, inliers = result
        check_homography(G)
        n = len(np.asarray(p_star))
        assert inliers.dtype == np.bool_ and inliers.shape == (n,)
        assert method == "ransac" or inliers.all()


@fuzz(800)
@given(arrays_any(shape=(3, 3), dtypes=st.sampled_from([np.float64, np.float32, np.int64])) | points(3, 0, 4),
       point_pairs(2, 2))
def test_transfer_errors_are_non_negative_or_infinite_or_a_python_error(G, pair):
    p_star, p = pair
    e = attempt(core.homography_transfer_errors, G, p_star, p)
    if e is not None:
        assert e.dtype == np.float64 and e.shape == (len(np.asarray(p_star)),)
        assert np.all((e >= 0.0) | np.isposinf(e))


@fuzz(1200)
@given(
    st.one_of(arrays_any(shape=(3, 3), dtypes=st.sampled_from([np.float64, np.float32, np.int32])),
              hnp.arrays(np.float64, (3, 3), elements=floats_sane), points(3, 0, 4)),
    point_pairs(2, 2, max_rows=8),
    st.one_of(st.none(), st.none(), hnp.arrays(np.float64, (3,), elements=floats_any), st.sampled_from(JUNK),
              arrays_any()),
)
def test_decompose_homography_returns_rotations_and_unit_normals_or_a_python_error(H, pair, normal):
    x_star, x = pair
    result = attempt(core.decompose_homography, H, x_star, x, normal)
    if result is not None:
        Hn, solutions, pure_rotation = result
        assert Hn.shape == (3, 3) and np.all(np.isfinite(Hn)) and isinstance(pure_rotation, bool)
        assert 1 <= len(solutions) <= 4
        n = len(np.asarray(x_star))
        for R, t, n_star, violations in solutions:
            assert np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and np.all(np.isfinite(n_star))
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
            assert np.linalg.det(R) > 0 and abs(np.linalg.norm(n_star) - 1.0) < 1e-6
            assert 0 <= violations <= n


@st.composite
def plane_motions(draw: st.DrawFn) -> tuple[np.ndarray, ...]:
    """H = R + t n^T of a random motion (translations from 0 to large, near-degenerate ones included), given at a
    random scale and sign, with the points it maps."""
    tu = np.radians([draw(st.floats(-180, 180)) for _ in range(3)])
    R = pose_from_tu((0, 0, 0), tu)[:3, :3]
    t = np.array([draw(st.sampled_from([0.0, 1e-12, 1e-6, 0.1, 1.0, 1e3])) * draw(st.floats(-1, 1))
                  for _ in range(3)])
    n = np.array([draw(st.floats(-1, 1)), draw(st.floats(-1, 1)), draw(st.floats(0.1, 1))])
    n /= np.linalg.norm(n)
    H = R + np.outer(t, n)
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    xs = rng.uniform(-0.5, 0.5, (draw(st.integers(1, 8)), 2))
    q = np.column_stack([xs, np.ones(len(xs))]) @ H.T
    with np.errstate(divide="ignore", invalid="ignore"):
        x = q[:, :2] / q[:, 2:3]
    assume(np.all(np.isfinite(x)) and np.linalg.cond(H) < 1e8)
    # Physical: the points in front of both cameras, and both cameras on the same side of the plane (seen from
    # its front): det(R + t n^T) = 1 + n^T R^T t = d / d* > 0.
    physical = bool(np.all(q[:, 2] > 0) and np.all(np.column_stack([xs, np.ones(len(xs))]) @ n > 0)
                    and np.linalg.det(H) > 0)
    return H * draw(st.sampled_from([1.0, -1.0, 1e-6, 1e6])), xs, x, R, t, n, physical


@fuzz(600)
@given(plane_motions())
def test_decompose_homography_of_real_motions_finds_the_motion_when_it_is_physical(motion):
    """For an exact H = R + t n^T of a physical motion (see plane_motions), one solution without violations is
    (R, t, n); a rotation (t ~ 0) is reported as such. Otherwise: valid rotations and unit normals."""
    H, xs, x, R_true, t_true, n_true, physical = motion
    result = attempt(core.decompose_homography, H, xs, x)
    if result is None:
        assert not physical or np.linalg.cond(H) > 1e6, "a physical motion was refused"
        return
    _, solutions, pure = result
    for R, _t, n_star, violations in solutions:
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-6)
        assert abs(np.linalg.norm(n_star) - 1.0) < 1e-6 and 0 <= violations <= len(xs)
    if not physical:
        return
    event(f"physical motion, pure_rotation={pure}")
    if pure:
        assert np.linalg.norm(t_true) < 1e-6
        np.testing.assert_allclose(solutions[0][0], R_true, atol=1e-6)
        return
    tol = 1e-6 / max(np.linalg.norm(t_true), 1e-3)  # n is determined to eps / |t|
    found = [
        (R, t, n_star) for R, t, n_star, violations in solutions
        if violations == 0 and np.allclose(R, R_true, atol=1e-6 + tol)
        and np.allclose(n_star, n_true, atol=tol) and np.allclose(t, t_true, atol=1e-9 + tol * np.linalg.norm(t_true))
    ]
    assert found, (R_true, t_true, n_true, solutions)


# -- empty and huge arrays, explicit ------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [(0, 0), (0, 5), (5, 0), (1, 100_001), (100_001, 1)])
def test_empty_and_oversized_images_are_refused_with_a_message(shape):
    img = np.broadcast_to(np.zeros(1, np.uint8), shape)  # no memory for the oversized ones
    for fn in (DETECTORS[0].detect, core.TagTrackerCore().process,
               lambda im: core.refine_tag_corners(im, np.zeros((4, 2)))):
        with pytest.raises((ValueError, TypeError)) as info:
            fn(img)
        assert "image" in str(info.value)


def test_huge_but_legal_images_are_searched_without_crashing():
    for shape in [(8, 32_767), (32_767, 8), (2000, 2000)]:
        img = np.zeros(shape, np.uint8)
        ids, corners = DETECTORS[1].detect(img)
        assert len(ids) == 0 and corners.shape == (0, 4, 2)
        assert len(core.TagTrackerCore("tag16h5").process(img)[0]) == 0
    refined, ok = core.refine_tag_corners(np.zeros((8, 99_999), np.uint8), [[10, 2], [20, 2], [20, 6], [10, 6]])
    assert not ok


@pytest.mark.parametrize("shape", [(8, 32_768), (40_000, 8), (9, 99_999)])
def test_frames_beyond_the_apriltag_size_limit_are_refused_not_aborted(shape):
    """The AprilTag library asserts (aborts the process) on 32768 px or more on a side: vsp refuses them first."""
    img = np.zeros(shape, np.uint8)
    tracker = core.TagTrackerCore("tag16h5")
    for fn in (DETECTORS[1].detect, tracker.process, lambda im: DETECTORS[1].detect_roi(im, (0, 0, 8, 8))):
        with pytest.raises(ValueError, match="32767"):
            fn(img)
    assert tracker.frames == 0


def test_huge_point_sets_give_valid_results():
    rng = np.random.default_rng(1)
    n = 200_000
    p_star = rng.uniform(0, 640, (n, 2))
    G_true = np.array([[1.01, 0.02, 3.0], [-0.01, 0.99, -2.0], [1e-5, 2e-5, 1.0]])
    q = np.column_stack([p_star, np.ones(n)]) @ G_true.T
    p = q[:, :2] / q[:, 2:3]
    G, inliers = core.estimate_homography(p_star, p)
    check_homography(G)
    np.testing.assert_allclose(G / G[2, 2], G_true, rtol=1e-6, atol=1e-9)
    e = core.homography_transfer_errors(G, p_star, p)
    assert e.shape == (n,) and e.max() < 1e-6
    G, inliers = core.estimate_homography(p_star[:20_000], p[:20_000], "ransac", 1.0, 50)
    check_homography(G)
    assert inliers.all()
    P = np.column_stack([rng.uniform(-0.1, 0.1, (20_000, 2)), np.zeros(20_000)])
    cMo_true = pose_from_tu((0.01, -0.02, 0.5), np.radians([10, -5, 20]))
    Pc = P @ cMo_true[:3, :3].T + cMo_true[:3, 3]
    uv = 600.0 * Pc[:, :2] / Pc[:, 2:3] + [320.0, 240.0]
    cMo, residual = core.estimate_pose(P, uv, 600.0, 600.0, 320.0, 240.0)
    check_pose(cMo)
    np.testing.assert_allclose(cMo, cMo_true, atol=1e-6)


def test_the_fuzz_budget_is_at_least_ten_thousand_cases():
    """Issue 8 asks for >= 10,000 cases in the suite: the sum of the property tests' max_examples (at scale 1)."""
    budgets = [f._hypothesis_internal_use_settings.max_examples for name, f in globals().items()
               if name.startswith("test_") and hasattr(f, "_hypothesis_internal_use_settings")]
    assert len(budgets) == 14 and sum(budgets) >= 10_000 * FUZZ_SCALE
