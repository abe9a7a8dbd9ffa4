"""Tracker and homography benchmark (issue 3): prints Markdown tables.

On the same rendered frames, in one run: full-frame ViSP detection (decimate 1 and 2), vsp's tracking mode and
OpenCV's aruco detector with DICT_APRILTAG_36h11, at 640x480, 1280x720 and 1920x1080, with one tag covering ~10 %
and ~1 % of the image, without and with image noise. Then the cost of homography estimation and decomposition and
of the Python call itself, and the corner accuracy grid (distance x tilt x noise) with and without vsp's refinement.

Usage::

    python bench/bench_tracker.py                 # everything (a few minutes on 2 cores)
    python bench/bench_tracker.py --frames 30     # shorter sequences
    python bench/bench_tracker.py --only accuracy # one part: tracker | homography | accuracy
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import cv2
import numpy as np

import vsp
from vsp import _core
from vsp.camera import CameraIntrinsics
from vsp.features.homography import HomographyDecomposition
from vsp.geometry import homogeneous, pose_from_tu, rotation_from_thetau, transform_points
from vsp.source.synthetic import SyntheticCamera
from vsp.target import TagSpec, TargetModel
from vsp.tracker import TagTracker

SIZES = [(640, 480), (1280, 720), (1920, 1080)]
COVERAGES = [0.10, 0.01]
TAG_ID = 0


def sequence(n: int, size_m: float) -> list[np.ndarray]:
    """A smooth motion: the tag drifts over the central part of the image, tilts up to ~40 deg and rolls."""
    poses = []
    for i in range(n):
        s = i / max(n - 1, 1)
        t = (0.8 * size_m * np.sin(2 * np.pi * s), 0.5 * size_m * np.sin(4 * np.pi * s), 1.0 + 0.1 * np.sin(6 * s))
        tu = (0.5 * np.sin(2 * np.pi * s + 0.3), 0.4 * np.cos(2 * np.pi * s), 0.6 * s)
        poses.append(pose_from_tu(t, tu))
    return poses


def best_cyclic_error(corners: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Corner errors after matching OpenCV's corner order to the model's (best cyclic shift, either direction)."""
    best = None
    for c in (corners, corners[::-1]):
        for k in range(4):
            e = np.roll(c, k, axis=0) - truth
            if best is None or (e**2).sum() < (best**2).sum():
                best = e
    assert best is not None
    return best


Detect = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


class Method:
    """A detector under test: ``make()`` gives a fresh ``(detect, tracker or None)``."""

    def __init__(self, name: str, make: Callable[[], tuple[Detect, TagTracker | None]], reorder: bool = False):
        self.name, self.make, self.reorder = name, make, reorder


def methods() -> list[Method]:
    def visp(decimate: float):
        def make():
            return vsp.AprilTagDetector(quad_decimate=decimate).detect, None
        return make

    def tracking(**kwargs):
        def make():
            tracker = TagTracker(**kwargs)

            def run(frame):
                d = tracker.detect(frame)
                return d.ids, d.corners
            return run, tracker
        return make

    def opencv(subpix: bool = False):
        params = cv2.aruco.DetectorParameters()
        if subpix:
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        detector = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11), params
        )

        def run(frame):
            corners, ids, _ = detector.detectMarkers(frame)
            if ids is None:
                return np.zeros(0, np.int32), np.zeros((0, 4, 2))
            return ids.reshape(-1).astype(np.int32), np.asarray(corners, dtype=float).reshape(-1, 4, 2)
        return run, None

    return [
        Method("ViSP full frame, decimate 1", visp(1.0)),
        Method("ViSP full frame, decimate 2", visp(2.0)),
        Method("vsp tracking (defaults: full-frame decimate 1)", tracking()),
        Method("vsp tracking (full-frame decimate 2, sigma 0.8)", tracking(quad_decimate=2.0, quad_sigma=0.8)),
        Method("OpenCV aruco DICT_APRILTAG_36h11", lambda: opencv(), reorder=True),
        Method("OpenCV aruco, CORNER_REFINE_SUBPIX", lambda: opencv(subpix=True), reorder=True),
    ]


def bench_tracker(n_frames: int, noises: list[float]) -> None:
    print("### Detection and tracking per frame\n")
    print(f"{n_frames} frames per sequence, the same frames for every method, after one untimed warm-up call (the")
    print("tracker is reset after it, so its first timed frame is a full-frame acquisition: the max column); times are")
    print("wall-clock per call from Python")
    print("(single-threaded ViSP/vsp; OpenCV with its default thread count, "
          f"{cv2.getNumThreads()}). Corner RMS over detected frames against the true projections.\n")
    print("| image | tag | noise | method | median ms | p99 ms | max ms | detected | corner RMS px | ROI frames |")
    print("|---|---|---|---|---:|---:|---:|---:|---:|---:|")
    for W, H in SIZES:
        cam = CameraIntrinsics(W, H, 1.0 * W, 1.0 * W, (W - 1) / 2, (H - 1) / 2)
        for coverage in COVERAGES:
            size_m = np.sqrt(coverage * W * H) / cam.px  # tag side at 1 m
            target = TargetModel("tag36h11", (TagSpec(TAG_ID, size_m, (0.0, 0.0, 0.0)),))
            poses = sequence(n_frames, size_m)
            truths = [cam.project(transform_points(cMo, target.points)) for cMo in poses]
            for noise in noises:
                camera = SyntheticCamera(cam, target, image_noise_std=noise, seed=7)
                frames = [camera.render(cMo) for cMo in poses]
                for m in methods():
                    run, tracker = m.make()
                    run(frames[0])  # warm-up (one-time allocations), not timed
                    if tracker is not None:
                        tracker.reset()
                        start = tracker.stats["roi_frames"]
                    times, errors, found = [], [], 0
                    for frame, truth in zip(frames, truths, strict=False):
                        t0 = time.perf_counter()
                        ids, corners = run(frame)
                        times.append(time.perf_counter() - t0)
                        hit = np.flatnonzero(ids == TAG_ID)
                        if hit.size:
                            found += 1
                            c = corners[hit[0]]
                            errors.append(best_cyclic_error(c, truth) if m.reorder else c - truth)
                    ms = np.asarray(times) * 1e3
                    e = np.concatenate(errors) if errors else np.zeros((0, 2))
                    rms = np.sqrt((e**2).sum(axis=1).mean()) if len(e) else float("nan")
                    roi_col = f"{tracker.stats['roi_frames'] - start}/{n_frames}" if tracker is not None else ""
                    print(f"| {W}x{H} | {coverage:.0%} | {noise:g} | {m.name} | {np.median(ms):.2f} | "
                          f"{np.percentile(ms, 99):.2f} | {ms.max():.2f} | {found / n_frames:.0%} | {rms:.3f} | "
                          f"{roi_col} |",
                          flush=True)
    print()


def timeit(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    us = np.asarray(ts) * 1e6
    return float(np.median(us)), float(np.percentile(us, 99))


def bench_homography(repeat: int = 300) -> None:
    print("### Homography and call overhead\n")
    print("| operation | median us | p99 us |")
    print("|---|---:|---:|")
    cam = CameraIntrinsics(640, 480, 800.0, 800.0, 319.5, 239.5)
    rng = np.random.default_rng(0)
    cdMo = pose_from_tu((0.0, 0.0, 0.8), (0.1, -0.1, 0.0))
    cMo = pose_from_tu((0.05, -0.02, 1.0), (0.3, 0.2, 0.4))
    rows = []
    for n in (4, 20, 100):
        P = np.column_stack([rng.uniform(-0.15, 0.15, (n, 2)), np.zeros(n)])
        p_star = cam.project(transform_points(cdMo, P))
        p = cam.project(transform_points(cMo, P)) + rng.normal(0, 0.3, (n, 2))
        rows.append((f"estimate_homography dlt, N={n}", lambda a=p_star, b=p: vsp.estimate_homography(a, b)))
        if n == 100:
            q = p.copy()
            q[:30] = rng.uniform((0, 0), (640, 480), (30, 2))
            rows.append((f"estimate_homography ransac, N={n}, 30% outliers",
                         lambda a=p_star, b=q: vsp.estimate_homography(a, b, method="ransac")))
        if n == 20:
            G, _ = vsp.estimate_homography(p_star, p)
            A = cam.matrix
            H = np.linalg.solve(A, G @ A)
            xs, x = cam.to_normalized(p_star), cam.to_normalized(p)
            rows.append(("decompose_homography (native), N=20", lambda H=H, xs=xs, x=x: vsp.decompose_homography(H,
                xs, x)))
            rows.append(("HomographyDecomposition.from_pixels (DLT + decomposition + Python), N=20",
                         lambda a=p_star, b=p: HomographyDecomposition.from_pixels(a, b, cam)))
    tiny = np.zeros((4, 4), np.uint8)
    det = vsp.AprilTagDetector()
    rows.append(("Python -> native call floor (detect on a 4x4 frame: validation, no search)",
                 lambda: det.detect(tiny)))
    # A tracked 640x480 frame: native object vs the Python TagTracker wrapper, and the pose hypotheses.
    target = TargetModel("tag36h11", (TagSpec(0, 0.1, (0.0, 0.0, 0.0)),))
    vga = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
    frame = SyntheticCamera(vga, target).render(pose_from_tu((0.0, 0.0, 0.6), (0.2, 0.1, 0.3)))
    core = _core.TagTrackerCore(refine_corners=True, roi_quad_decimate=-48.0)
    wrapper = TagTracker()
    rows.append(("TagTrackerCore.process, 640x480 tracked frame (native)", lambda: core.process(frame)))
    rows.append(("TagTracker.detect, same frame (Python wrapper + Detections)", lambda: wrapper.detect(frame)))
    d = wrapper.detect(frame)
    rows.append(("Detections.pose_hypotheses (IPPE x2 + VVS), 1 tag", lambda: d.pose_hypotheses(target, vga)))
    rows.append(("estimate_pose (Dementhon/Lagrange + VVS), 1 tag",
                 lambda: vsp.estimate_pose(target.points, d.corners[0], vga.px, vga.py, vga.u0, vga.v0)))
    for name, fn in rows:
        med, p99 = timeit(fn, repeat)
        print(f"| {name} | {med:.1f} | {p99:.1f} |")
    print()


def bench_accuracy() -> None:
    print("### Corner accuracy at 640x480: ViSP alone vs with vsp's refinement\n")
    print("Tag of 0.1 m at 0.3 / 0.6 / 1.2 m (about 4 % / 1 % / 0.3 % of the image), tilted 0-60 deg about a random")
    print("in-plane axis with a random roll, 6 poses per cell; RMS corner error (px) against the true projections;")
    print("ViSP decimate 1.\n")
    cam = CameraIntrinsics(640, 480, 600.0, 600.0, 319.5, 239.5)
    target = TargetModel("tag36h11", (TagSpec(0, 0.1, (0.0, 0.0, 0.0)),))
    raw, refined = vsp.AprilTagDetector(), vsp.AprilTagDetector(refine_corners=True)
    tilts = (0.0, 20.0, 40.0, 60.0)
    print("| noise | distance m | " + " | ".join(f"tilt {t:g}: ViSP / vsp" for t in tilts) + " |")
    print("|---|---|" + "---|" * len(tilts))
    totals: dict[float, list[list[np.ndarray]]] = {}
    for noise in (0.0, 1.0, 2.0, 4.0):
        camera = SyntheticCamera(cam, target, image_noise_std=noise, seed=int(10 * noise) + 1)
        rng = np.random.default_rng(100)
        totals[noise] = [[], []]
        for distance in (0.3, 0.6, 1.2):
            cells = []
            for tilt in tilts:
                e = [[], []]
                for _ in range(6):
                    phi = rng.uniform(0, 2 * np.pi)
                    R = rotation_from_thetau([0, 0, rng.uniform(-np.pi, np.pi)]) @ rotation_from_thetau(
                        np.radians(tilt) * np.array([np.cos(phi), np.sin(phi), 0.0])
                    )
                    cMo = homogeneous(R, [rng.uniform(-0.08, 0.08) * distance, rng.uniform(-0.06, 0.06) * distance,
                                          distance])
                    frame = camera.render(cMo)
                    truth = cam.project(transform_points(cMo, target.points))
                    for k, det in enumerate((raw, refined)):
                        ids, corners = det.detect(frame)
                        if ids.size == 1:
                            e[k].append(corners[0] - truth)
                            totals[noise][k].append(corners[0] - truth)
                cells.append(" / ".join(
                    f"{np.sqrt((np.concatenate(x) ** 2).sum(1).mean()):.3f}" if x else "miss" for x in e))
            print(f"| {noise:g} | {distance:g} | " + " | ".join(cells) + " |")
    print()
    print("| noise | ViSP RMS px | vsp refined RMS px | gain |")
    print("|---|---:|---:|---:|")
    for noise, (a, b) in totals.items():
        ra = np.sqrt((np.concatenate(a) ** 2).sum(1).mean())
        rb = np.sqrt((np.concatenate(b) ** 2).sum(1).mean())
        print(f"| {noise:g} | {ra:.3f} | {rb:.3f} | {ra / rb:.1f}x |")
    print()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60, help="frames per sequence (default 60)")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 2.0], help="image noise std (grey levels)")
    parser.add_argument("--only", choices=["tracker", "homography", "accuracy"])
    args = parser.parse_args()
    print(f"vsp {vsp.__version__}, ViSP {vsp.visp_version}, OpenCV {cv2.__version__}, numpy {np.__version__}, "
          f"Python {platform.python_version()}, {platform.machine()}\n")
    if args.only in (None, "tracker"):
        bench_tracker(args.frames, args.noise)
    if args.only in (None, "homography"):
        bench_homography()
    if args.only in (None, "accuracy"):
        bench_accuracy()


if __name__ == "__main__":
    main()
