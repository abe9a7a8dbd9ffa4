"""Cost of the planar pose (:func:`vsp.features.planar_pose.planar_poses`) against the batch size, and of vpPose.

    python3 bench/bench_planar_pose.py                    # batches of 1, 10, 100, 1,000, 10,000
    python3 bench/bench_planar_pose.py --sizes 1,1000 --noise-px 0

The default target (4 tag corners) seen from the first poses of the shipped ``comparison`` sweep (cycled to fill a
batch), with ``--noise-px`` of seeded pixel noise: microseconds per run of one ``planar_poses`` call on the whole
batch (the entry point the IBVS pose depth calls), and of one native vpPose call (``vsp._core.estimate_pose``) per
run, process CPU time, best of ``--repeats`` blocks of at least ``--min-runs`` runs each.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from vsp._core import estimate_pose
from vsp.atlas.runner import SweepRunner
from vsp.atlas.sweep import load_sweep
from vsp.features.planar_pose import planar_poses
from vsp.features.points import project_points
from vsp.scenario import load_scenario
from vsp.scenarios import resolve


def best_us_per_run(fn: Callable[[], object], runs_per_call: int, min_runs: int, repeats: int) -> float:
    """Best over ``repeats`` blocks of the CPU time per run of ``fn`` (which computes ``runs_per_call`` runs)."""
    calls = max(1, -(-min_runs // runs_per_call))
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.process_time() - t0) / (calls * runs_per_call))
    return best * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", default="1,10,100,1000,10000", help="batch sizes, comma-separated")
    ap.add_argument("--noise-px", type=float, default=0.1, help="pixel noise of the image points (default 0.1)")
    ap.add_argument("--min-runs", type=int, default=2000, help="runs per timed block at least (default 2000)")
    ap.add_argument("--repeats", type=int, default=3, help="timed blocks; the best is reported (default 3)")
    args = ap.parse_args(argv)
    try:
        sizes = [int(s) for s in args.sizes.split(",")]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 1 or args.min_runs < 1 or args.repeats < 1 or not args.noise_px >= 0.0:
        print("bench_planar_pose: --sizes must list integers >= 1, --min-runs and --repeats >= 1, --noise-px >= 0",
              file=sys.stderr)
        return 2
    cam = load_scenario(resolve("default")).camera.intrinsics
    runner = SweepRunner(load_sweep("comparison"))
    poses = np.array([p.cMo for p in (runner.pose(i) for i in range(64)) if p.valid])
    points = runner.target.points
    rng = np.random.default_rng(0)
    print(f"# planar pose cost ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start)")
    print(f"\n{len(points)} points, {args.noise_px} px noise, process CPU time per run, best of {args.repeats}:\n")
    print("| batch size | planar_poses us/run |")
    print("|---|---|")
    first_uv: np.ndarray | None = None
    for n in sizes:
        batch = poses[np.arange(n) % len(poses)]
        uv = cam.to_pixels(project_points(batch, points)[0]) + rng.normal(0.0, args.noise_px, (n, len(points), 2))
        first_uv = uv[0] if first_uv is None else first_uv
        call = partial(planar_poses, points, cam.to_normalized(uv))
        print(f"| {n:,} | {best_us_per_run(call, n, args.min_runs, args.repeats):.2f} |", flush=True)
    assert first_uv is not None
    vp = partial(estimate_pose, points, first_uv, cam.px, cam.py, cam.u0, cam.v0)
    print(f"\nOne native vpPose call (vsp._core.estimate_pose), for comparison: "
          f"{best_us_per_run(vp, 1, min(args.min_runs, 2000), args.repeats):.1f} us/run")
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
