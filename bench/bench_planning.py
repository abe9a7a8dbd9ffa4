"""Benchmark of the image-space path planner (law ``planned``, issue 10): how long planning takes at the first frame.

    python3 bench/bench_planning.py              # 20 repeats per scene
    python3 bench/bench_planning.py --repeats 5
    python3 bench/bench_planning.py --outcomes   # also: how every law does on the large and the seed scenes

For each scene and target model the law plans at its first frame, before its first command. The table gives the
planner's steps (and how many felt the border repulsion) and, over the repeats, the median / max time of

- ``plan``: potential-field planning and resampling at the camera rate (:func:`plan_image_trajectories`);
- ``first cmd``: the whole first ``law.compute`` (pose estimate or homography decomposition + plan + command),

both on the process CPU clock (robust to other load on the machine), beside the camera period.

``--outcomes`` adds the runs behind docs/planning.md (ideal features unless marked, out_of_view = continue so that
the laws that lose the image are followed): status, smallest distance of a point to the image border over the run,
camera path length, farthest target distance, iterations, and for ``planned`` the largest tracking error
|s - s*(t)| while the plan runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from vsp.geometry import homogeneous, inverse, pose_from_tu, thetau_from_rotation
from vsp.pipeline import ServoLoop
from vsp.planning import plan_image_trajectories
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve


def _seed_experiment(base: Scenario) -> Scenario:
    """Seed 002's displacement (30, 55, 12) cm, (28, 78, 147) deg on a 116 deg camera (see tests/test_planned_law)."""
    cdMc = pose_from_tu([0.30, 0.55, 0.12], np.radians([28.0, 78.0, 147.0]))
    P = np.array([-1.0, 2.41, 3.52])
    n = -P / np.linalg.norm(P) + (cdMc[:3, 3] - P) / np.linalg.norm(cdMc[:3, 3] - P)
    z = -n / np.linalg.norm(n)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    cdMo = homogeneous(np.column_stack([x, np.cross(z, x), z]), P)

    def spec(M: np.ndarray) -> dict[str, list[float]]:
        return {"t": [float(v) for v in M[:3, 3]], "tu_deg": [float(v) for v in np.degrees(thetau_from_rotation(M[:3,
            :3]))]}

    return base.replace(
        camera={"width": 640, "height": 480, "px": 200.0, "py": 200.0, "u0": 320.0, "v0": 240.0, "rate_hz": 30.0},
        target={"family": "tag36h11", "tags": [{"id": 0, "size": 0.8, "center": [0.0, 0.0, 0.0]}]},
        pose={"initial": spec(inverse(cdMc) @ cdMo), "desired": spec(cdMo)},
        out_of_view="continue",
    )


def scenes() -> list[tuple[str, Scenario]]:
    base = load_scenario(resolve("default")).replace(law="planned", features="ideal")
    large = base.replace(pose={"initial": {"t": [0.15, 0.1, 0.6], "tu_deg": [20.0, -20.0, 150.0]},
                               "desired": {"t": [0.0, 0.0, 0.5], "tu_deg": [0.0, 0.0, 0.0]}})
    return [("default (11 cm, 25 deg)", base), ("large (15 cm, 150 deg)", large),
            ("seed 002 (64 cm, 169 deg)", _seed_experiment(base))]


def measure(s: Scenario, repeats: int) -> dict[str, object]:
    plan_ms, first_ms = [], []
    loop = ServoLoop(s)
    frame = loop.source.grab()
    steps = repulsive = 0
    for _ in range(repeats):
        loop.law.reset()
        obs = loop.process(frame).observation  # plans inside (first frame)
        law = loop.law
        steps, repulsive = law.plan.path.steps, law.plan.path.repulsive_steps
        scene, Y_i = law._scene(obs)
        c0 = time.process_time()
        plan_image_trajectories(scene, Y_i, law.goal.intrinsics, law.planner, law.duration_s, law.dt)
        plan_ms.append((time.process_time() - c0) * 1e3)
        law.reset()
        c0 = time.process_time()
        law.compute(obs, frame.t)
        first_ms.append((time.process_time() - c0) * 1e3)
    return {
        "steps": steps,
        "repulsive": repulsive,
        "plan_med": statistics.median(plan_ms),
        "plan_max": max(plan_ms),
        "first_med": statistics.median(first_ms),
        "first_max": max(first_ms),
        "period": s.dt * 1e3,
    }


def outcomes() -> None:
    _, default, large, seed = [None] + [s for _, s in scenes()]
    runs: list[tuple[str, Scenario, dict[str, object]]] = []
    for name, s, base_changes in (
        ("large", large, {"gain": 0.5, "max_iterations": 1500, "tolerance_px": 0.05}),
        ("seed 002", seed, {"gain": 0.5, "max_iterations": 1500, "tolerance_px": 0.05}),
    ):
        s = s.replace(out_of_view="continue", **base_changes)
        runs += [
            (name, s, {"law": "pbvs"}),
            (name, s, {"law": "ibvs", "interaction": "desired"}),
            (name, s, {"law": "ibvs", "interaction": "current"}),
            (name, s, {"law": "planned", "planning": {"target": "known"}}),
            (name, s, {"law": "planned", "planning": {"target": "planar"}}),
            (name, s, {"law": "planned", "planning": {"target": "planar", "feed_forward": "forward"}}),
        ]
        if name == "large":
            runs += [
                (name, s, {"law": "planned", "features": "rendered", "out_of_view": "stop"}),
                (name, s, {"law": "planned", "features": "rendered", "out_of_view": "stop",
                           "planning": {"target": "planar"}}),
                (name + " 20% errors", s, {"law": "planned", "gain": 2.0, "max_iterations": 2500,
                                           "errors": {"intrinsics_factor": [1.2] * 4, "depth_factor": 1.2},
                                           "planning": {"target": "planar"}}),
                (name + " 20% errors", s, {"law": "planned", "gain": 2.0, "max_iterations": 2500,
                                           "errors": {"intrinsics_factor": [1.2] * 4, "depth_factor": 1.2},
                                           "planning": {"target": "known"}}),
            ]
    header = f"{'scene':20s} {'law':42s} {'status':12s} {'margin px':>9s} {'path m':>7s} {'max dist m':>10s} " \
             f"{'iter':>5s} {'track px':>8s}"
    print()
    print(header)
    print("-" * len(header))
    for name, s, changes in runs:
        s = s.replace(**changes)
        loop = ServoLoop(s)
        track: list[float] = []
        if s.law == "planned":
            compute = loop.law.compute

            def spy(obs, t, compute=compute, track=track):  # type: ignore[no-untyped-def]
                cmd = compute(obs, t)
                tr = cmd.extras.get("tracking")
                if tr is not None and tr["phase"] == "tracking":
                    track.append(tr["max_px"])
                return cmd

            loop.law.compute = spy  # type: ignore[method-assign]
        r = loop.run()
        label = s.law + "".join(
            f" {k}={v}" for k, v in changes.items() if k not in ("law", "gain", "max_iterations", "out_of_view")
        )
        if s.law == "planned":
            label = f"planned {s.planning.target} {s.planning.feed_forward}" + (
                " rendered" if s.features == "rendered" else ""
            ) + (f" gain {s.gain:g}" if s.gain != 0.5 else "")
        print(f"{name:20s} {label[:42]:42s} {r.status:12s} {r.min_border_margin_px:9.1f} "
              f"{r.camera_path_length_m:7.3f} {r.max_target_distance_m:10.2f} {r.iterations:5d} "
              f"{(max(track) if track else float('nan')):8.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--outcomes", action="store_true", help="also run every law on the large and seed scenes")
    args = parser.parse_args()
    header = f"{'scene':28s} {'target':7s} {'steps':>6s} {'repuls.':>7s} {'plan ms (med/max)':>18s} " \
             f"{'first cmd ms (med/max)':>23s} {'period ms':>9s}"
    print(header)
    print("-" * len(header))
    for name, s in scenes():
        for target in ("known", "planar"):
            r = measure(s.replace(planning={"target": target}), args.repeats)
            print(f"{name:28s} {target:7s} {r['steps']:6d} {r['repulsive']:7d} "
                  f"{r['plan_med']:9.1f} / {r['plan_max']:6.1f} {r['first_med']:12.1f} / {r['first_max']:7.1f} "
                  f"{r['period']:9.1f}")
    if args.outcomes:
        outcomes()


if __name__ == "__main__":
    main()
