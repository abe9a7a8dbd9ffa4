"""Per-frame cost of each control law at N = 1 (the live loop's case): features + ``law.compute``.

    python3 bench/bench_law_step.py                  # every law, 640x480 default scenario
    python3 bench/bench_law_step.py --calls 2000

For each law of the registry (IBVS in its three interaction choices with the default pose depth, IBVS with the true
depth, lines, PBVS, both 2 1/2 D forms, the planned law once its plan is made): the default scenario's start seen
with 0.1 px of seeded pixel noise (a fresh noise draw and a fresh :class:`Observation` every call, so nothing is
cached between frames), timed with the process CPU clock, best of ``--repeats`` blocks of ``--calls`` calls
(robust to other load on the machine). "features" is building the observation and its normalized coordinates.
The script uses only the public API, so the same file runs on an older checkout for a before/after table.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from vsp.atlas.runner import teach_goal
from vsp.features.observation import Observation
from vsp.features.points import project_points
from vsp.scenario import load_scenario
from vsp.scenarios import resolve

try:
    from vsp.control.registry import make_law
except ImportError:  # a checkout from before the law registry (for the before/after table)
    from vsp.control.base import make_law  # type: ignore[attr-defined,no-redef]

LAWS = (
    ("ibvs-current (pose depth)", {"law": "ibvs", "interaction": "current", "depth": "pose"}),
    ("ibvs-desired", {"law": "ibvs", "interaction": "desired", "depth": "pose"}),
    ("ibvs-mean (pose depth)", {"law": "ibvs", "interaction": "mean", "depth": "pose"}),
    ("ibvs-current (true depth)", {"law": "ibvs", "interaction": "current", "depth": "true"}),
    ("ibvs-lines", {"law": "ibvs-lines", "depth": "pose"}),
    ("pbvs", {"law": "pbvs", "depth": "pose"}),
    ("hybrid", {"law": "hybrid", "depth": "homography"}),
    ("hybrid-t", {"law": "hybrid-t", "depth": "homography"}),
    ("planned (tracking)", {"law": "planned", "depth": "pose"}),
)


def time_law(changes: dict[str, str], calls: int, repeats: int, noise_px: float) -> tuple[float, float]:
    """(features us, law us) per frame, best of ``repeats`` blocks."""
    base = load_scenario(resolve("default"))
    scenario = base.replace(features="ideal", **changes)
    goal = teach_goal(scenario)
    law = make_law(scenario, goal)
    cam_true = scenario.camera.intrinsics
    cMo = scenario.pose.initial.cMo
    points = goal.target.points
    xy, _ = project_points(cMo, points)
    uv_exact = cam_true.to_pixels(xy)
    indices = np.arange(len(points), dtype=np.int64)
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, noise_px, (calls,) + uv_exact.shape)
    law.compute(Observation(indices, uv_exact + noise[0], goal.intrinsics, goal.target, cMo_true=cMo), 0.0)
    best_f, best_l = float("inf"), float("inf")
    for _ in range(repeats):
        t_feat = t_law = 0.0
        for k in range(calls):
            t0 = time.process_time()
            obs = Observation(indices, uv_exact + noise[k], goal.intrinsics, goal.target, cMo_true=cMo)
            _ = obs.xy
            t1 = time.process_time()
            law.compute(obs, scenario.dt * (1 + k % 5))
            t2 = time.process_time()
            t_feat += t1 - t0
            t_law += t2 - t1
        best_f = min(best_f, t_feat / calls * 1e6)
        best_l = min(best_l, t_law / calls * 1e6)
    return best_f, best_l


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--calls", type=int, default=500, help="calls per timed block (default 500)")
    ap.add_argument("--repeats", type=int, default=3, help="timed blocks; the best is reported (default 3)")
    ap.add_argument("--noise-px", type=float, default=0.1, help="pixel noise of the observations (default 0.1)")
    args = ap.parse_args(argv)
    if args.calls < 1 or args.repeats < 1:
        print("bench_law_step: --calls and --repeats must be >= 1", file=sys.stderr)
        return 2
    print(f"# per-frame law cost at N = 1 ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start)")
    print(f"\nDefault scenario (640x480, 4 points), {args.noise_px} px noise, process CPU time, best of "
          f"{args.repeats} x {args.calls} calls:\n")
    print("| law | features us | law.compute us | total us |")
    print("|---|---|---|---|")
    for label, changes in LAWS:
        f, c = time_law(changes, args.calls, args.repeats, args.noise_px)
        print(f"| {label} | {f:.1f} | {c:.1f} | {f + c:.1f} |", flush=True)
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
