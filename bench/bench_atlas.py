"""Benchmark of the convergence atlas (issues 9, 20): cost per ideal-feature iteration of every law, the batch engine
against a naive per-run loop, speed against the batch size, and a full sweep.

    python3 bench/bench_atlas.py                      # every table + the 10,000-run target sweep
    python3 bench/bench_atlas.py --runs 1000          # a shorter target sweep
    python3 bench/bench_atlas.py --skip-target        # no target sweep
    python3 bench/bench_atlas.py --skip-per-law --skip-reference --skip-batch-sizes --laws ibvs   # the sweep only

Batch engine vs naive loop (``--reference-runs`` runs per IBVS variant of the target sweep): the batch engine
(:mod:`vsp.atlas.batch`, in this process, batches of 256) and, in the same process, a naive per-run numpy loop of the
same law with the same depth source (project the points, estimate the pose with one native vpPose call for the
pose depth, stack L, ``np.linalg.pinv``, exponential map; no recording, no classification) run for the same number
of iterations from the same starts; iterations per CPU second of each and their ratio.

Batch sizes: runs of one IBVS variant of the target sweep (``--batch-law``, default ``ibvs-current``) through the batch
engine with batches of 1, 10, 100, 1,000 and 10,000 runs (``--batch-sizes``), at least ``--batch-min-runs`` runs and
one full batch each, iterations per CPU second.

Per-law table: serial runs of the shipped ``comparison`` sweep (no calibration errors), each run alone (a batch of
one), timed with the process CPU clock (robust to other load on the machine): microseconds per iteration in total,
inside the law (``law.compute`` or ``law.compute_batch``) and in the engine around it; runs and iterations per second
per core.

Every law (``--every-law-runs`` runs per law, default 200): each law of the registry with each kind of per-run state
(the homography's plane normal, plans, Broyden's estimate) through the batch engine, batched and one run at a time,
iterations per CPU second and whether the two give the same runs.

Target sweep: ``--runs`` runs (default 10,000) of the IBVS variants and of every other law, up to 500 iterations
each, on the local process pool (``--workers``, default every core): wall clock, and the CPU time of the pool's
workers (``getrusage(RUSAGE_CHILDREN)``), whose sum divided by the worker count is the wall time the sweep takes on
otherwise idle cores.
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

import vsp.atlas.runner as runner_module
from vsp._core import estimate_pose
from vsp.atlas.batch import run_batch
from vsp.atlas.engines import run_sweep
from vsp.atlas.runner import SweepRunner
from vsp.atlas.sweep import Sweep, load_sweep, loads_sweep
from vsp.control.registry import make_law
from vsp.control.task import BatchedLaw
from vsp.features.points import point_interaction_matrix
from vsp.geometry import exp_se3, inverse

TARGET = """
name = "bench-target"
scenario = "default"
seed = 99
on_missing_law = "skip"
[overrides]
gain = 1.0
max_iterations = 500
tolerance_px = 0.1
[poses]
count = {poses}
distance_m = [0.35, 1.0]
rotation_deg = [0.0, 180.0]
axis_tilt_deg = [0.0, 60.0]
lateral_m = [0.0, 0.05]
{laws}
"""


def per_law(runs_per_law: int) -> list[dict[str, object]]:
    sweep = load_sweep("comparison")
    runner = SweepRunner(sweep)
    law_time: dict[int, float] = defaultdict(float)
    current = [0]
    make_law = runner_module.make_law

    def timed_make_law(scenario, goal):  # type: ignore[no-untyped-def]
        law = make_law(scenario, goal)
        compute = law.compute

        def timed(obs, t):  # type: ignore[no-untyped-def]
            t0 = time.process_time()
            out = compute(obs, t)
            law_time[current[0]] += time.process_time() - t0
            return out

        law.compute = timed  # type: ignore[method-assign]
        if isinstance(law, BatchedLaw):
            compute_batch = law.compute_batch

            def timed_batch(obs, t, state=None):  # type: ignore[no-untyped-def]
                t0 = time.process_time()
                out = compute_batch(obs, t, state)
                law_time[current[0]] += time.process_time() - t0
                return out

            law.compute_batch = timed_batch
        return law

    runner_module.make_law = timed_make_law  # type: ignore[assignment]
    rows = []
    try:
        n_l, n_e = len(sweep.laws), len(sweep.errors)
        for li, law in enumerate(sweep.laws):
            current[0] = li
            runner.run((0 * n_l + li) * n_e)  # warm-up (imports, caches)
            law_time[li] = 0.0
            iterations, outcomes = 0, Counter()
            t0 = time.process_time()
            for p in range(runs_per_law):
                row = runner.run((p * n_l + li) * n_e)
                iterations += row["iterations"]
                outcomes[row["outcome"]] += 1
            cpu = time.process_time() - t0
            rows.append(
                {
                    "law": law.label,
                    "runs": runs_per_law,
                    "iterations": iterations,
                    "us_per_iter": cpu / iterations * 1e6,
                    "law_us": law_time[li] / iterations * 1e6,
                    "runner_us": (cpu - law_time[li]) / iterations * 1e6,
                    "runs_per_s": runs_per_law / cpu,
                    "iter_per_s": iterations / cpu,
                    "converged": outcomes["converged"] / runs_per_law,
                }
            )
    finally:
        runner_module.make_law = make_law  # type: ignore[assignment]
    return rows


def target_sweep(runs_per_law: int, laws: str) -> Sweep:
    """The target sweep with about ``runs_per_law`` runs of each law."""
    return loads_sweep(TARGET.format(poses=max(1, runs_per_law), laws=laws))


def naive_iterations(runner: SweepRunner, index: int, iterations: int, cMo: np.ndarray) -> None:
    """``iterations`` iterations of run ``index``'s IBVS law from ``cMo`` as a naive per-run numpy loop (the
    reference)."""
    key = runner.sweep.run_key(index)
    scenario = runner.scenario_for(index)
    goal = runner.goal(key.law, key.errors)
    points = goal.target.points
    true, ctrl = scenario.camera.intrinsics, goal.intrinsics
    xy_star = goal.xy_star
    L_star = point_interaction_matrix(xy_star, goal.Z_star)
    gain, dt = float(scenario.gain), scenario.dt
    interaction = scenario.interaction
    cMo = cMo.copy()
    for _ in range(iterations):
        P = points @ cMo[:3, :3].T + cMo[:3, 3]
        uv = true.to_pixels(P[:, :2] / P[:, 2:3])
        xy = ctrl.to_normalized(uv)
        if interaction == "desired":
            L = L_star
        else:
            pose, _ = estimate_pose(points, uv, ctrl.px, ctrl.py, ctrl.u0, ctrl.v0)
            Z = (points @ pose[:3, :3].T + pose[:3, 3])[:, 2]
            L = point_interaction_matrix(xy, Z)
            if interaction == "mean":
                L = 0.5 * (L + L_star)
        v = -gain * np.linalg.pinv(L) @ (xy - xy_star).reshape(-1)
        cMo = inverse(exp_se3(v, dt)) @ cMo


def reference(runs_per_law: int) -> list[dict[str, object]]:
    """Batch engine vs the naive loop, per IBVS variant, same starts and iteration counts, same process.

    The starts are sampled first, untimed, for both (the sweep samples a start once for every law x error model);
    the batch engine (:func:`vsp.atlas.batch.run_batch`: stepping, classification, the runs' outcomes) and the naive
    loop are timed on them. ``run_many`` (the sweep's entry: start sampling, per-run scenarios and seeds, result
    rows, then the engine) is timed too, for the end-to-end rate of one law alone.
    """
    sweep = target_sweep(runs_per_law, IBVS_LAWS)
    runner = SweepRunner(sweep)
    out = []
    for li, law in enumerate(sweep.laws):
        runs = [i for i in range(sweep.n_runs) if sweep.run_key(i).law == li]
        runner.run_many(runs[:8])  # warm-up (goal, imports)
        t0 = time.process_time()
        rows = runner.run_many(runs)
        many_cpu = time.process_time() - t0
        t0 = time.process_time()
        poses = {sweep.run_key(i).pose: runner.pose(sweep.run_key(i).pose) for i in runs}
        sample_cpu = time.process_time() - t0
        valid = [i for i in runs if poses[sweep.run_key(i).pose].valid]
        errors = sweep.run_key(valid[0]).errors
        scenarios = [runner.scenario_for(i) for i in valid]
        starts = [poses[sweep.run_key(i).pose].cMo for i in valid]
        goal = runner.goal(li, errors)
        t0 = time.process_time()
        ends = run_batch(scenarios, goal, starts, make_law, sweep.outcome.local_minimum_ratio,
                         sweep.outcome.local_minimum_patience)
        batch_cpu = time.process_time() - t0
        by_run = {int(r["run"]): r for r in rows}
        assert all(e.iterations == by_run[i]["iterations"] for i, e in zip(valid, ends, strict=True))
        iters = sum(e.iterations for e in ends)
        t0 = time.process_time()
        for i, e, cMo in zip(valid, ends, starts, strict=True):
            naive_iterations(runner, i, e.iterations, cMo)
        naive_cpu = time.process_time() - t0
        batch_rate, naive_rate = iters / batch_cpu, iters / naive_cpu
        out.append({"law": law.label, "runs": len(valid), "iterations": iters, "batch": batch_rate,
                    "naive": naive_rate, "ratio": batch_rate / naive_rate, "many": iters / many_cpu,
                    "sample_ms": 1e3 * sample_cpu / len(poses)})
    return out


def batch_sizes(sizes: list[int], label: str = "ibvs-current", min_runs: int = 200) -> list[dict[str, object]]:
    """Iterations per CPU second of one IBVS variant through the batch engine against the batch size (at least
    ``min_runs`` runs, and at least one full batch)."""
    entries = ["[[laws]]" + e for e in IBVS_LAWS.split("[[laws]]")[1:]]
    laws = "".join(e for e in entries if f'label = "{label}"' in e)
    out = []
    for b in sizes:
        sweep = target_sweep(max(min_runs, b), laws)
        runner = SweepRunner(sweep)
        runs = list(range(sweep.n_runs))
        runner.run_many(runs[:4])
        t0 = time.process_time()
        rows = runner.run_many(runs, batch_size=b)
        cpu = time.process_time() - t0
        iters = sum(int(r["iterations"]) for r in rows)
        out.append({"batch": b, "runs": len(rows), "iterations": iters, "rate": iters / cpu, "us": cpu / iters * 1e6})
    return out


def every_law(runs_per_law: int, batch: int) -> list[dict[str, object]]:
    """Every law variant of ``EVERY_LAW`` through the batch engine, its runs stepped ``batch`` at a time and one at
    a time (batches of one: the per-run cost of the same code), same runs, same process, CPU time."""
    sweep = target_sweep(runs_per_law, EVERY_LAW)
    runner = SweepRunner(sweep)
    out = []
    for li, law in enumerate(sweep.laws):
        runs = [i for i in range(sweep.n_runs) if sweep.run_key(i).law == li]
        runner.run_many(runs[:4])  # warm-up (goal, imports)
        for i in runs:
            runner.pose(sweep.run_key(i).pose)  # starts sampled untimed, once for both
        timed = {}
        for size in (batch, 1):
            t0 = time.process_time()
            rows = runner.run_many(runs, batch_size=size)
            timed[size] = (time.process_time() - t0, rows)
        (cpu_b, rows_b), (cpu_1, rows_1) = timed[batch], timed[1]
        same = sum((a["outcome"], a["iterations"]) == (b["outcome"], b["iterations"])
                   for a, b in zip(rows_b, rows_1, strict=True))
        iters = sum(int(r["iterations"]) for r in rows_b)
        out.append({"law": law.label, "runs": len(rows_b), "iterations": iters, "batched": iters / cpu_b,
                    "alone": iters / cpu_1, "ratio": cpu_1 / cpu_b, "same": same,
                    "converged": sum(r["outcome"] == "converged" for r in rows_b) / max(len(rows_b), 1)})
    return out


def target(runs: int, workers: int | None, laws: str) -> dict[str, object]:
    sweep0 = loads_sweep(TARGET.format(poses=1, laws=laws))
    n_per_pose = len(sweep0.laws) * len(sweep0.errors)
    poses = max(1, runs // n_per_pose)
    sweep = loads_sweep(TARGET.format(poses=poses, laws=laws))
    out = Path(tempfile.mkdtemp(prefix="vsp-bench-atlas-"))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        store, report = run_sweep(sweep, out, workers=workers, progress=sys.stderr.isatty())
        rows = store.rows()
    finally:
        shutil.rmtree(out, ignore_errors=True)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)  # the pool's workers, reaped when the pool closed
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return {
        "runs": len(rows),
        "laws": ", ".join(v.label for v in sweep.laws),
        "workers": report.workers,
        "wall_s": report.wall_s,
        "iterations": report.iterations,
        "mean_iter": report.iterations / max(len(rows), 1),
        "runs_per_s": report.runs_per_s,
        "iter_per_s": report.iterations_per_s,
        "iter_per_s_core": report.iterations_per_s / report.workers,
        "projected_10k_s": report.wall_s * 10000 / max(len(rows), 1),
        "worker_cpu_s": cpu,
        "iter_per_cpu_s": report.iterations / cpu if cpu > 0 else float("nan"),
        "idle_10k_s": cpu / report.workers * 10000 / max(len(rows), 1),
    }


IBVS_LAWS = """
[[laws]]
label = "ibvs-current"
law = "ibvs"
interaction = "current"
[[laws]]
label = "ibvs-desired"
law = "ibvs"
interaction = "desired"
[[laws]]
label = "ibvs-mean"
law = "ibvs"
interaction = "mean"
"""

ALL_LAWS = IBVS_LAWS + """
[[laws]]
label = "ibvs-lines"
law = "ibvs-lines"
[[laws]]
label = "pbvs"
law = "pbvs"
[[laws]]
label = "hybrid"
law = "hybrid"
[[laws]]
label = "hybrid-t"
law = "hybrid-t"
[[laws]]
label = "planned"
law = "planned"
planning = { duration_s = 5.0, final_gain = 1.0 }
"""

#: Every law of the registry with each kind of per-run state (the every-law table).
EVERY_LAW = ALL_LAWS + """
[[laws]]
label = "ibvs-homography"
law = "ibvs"
depth = "homography"
[[laws]]
label = "pbvs-homography"
law = "pbvs"
depth = "homography"
[[laws]]
label = "hybrid-homography"
law = "hybrid"
depth = "homography"
[[laws]]
label = "hybrid-t-homography"
law = "hybrid-t"
depth = "homography"
[[laws]]
label = "ibvs-lines-homography"
law = "ibvs-lines"
depth = "homography"
[[laws]]
label = "planned-planar"
law = "planned"
planning = { target = "planar", duration_s = 5.0, final_gain = 1.0 }
[[laws]]
label = "ibvs-broyden"
law = "ibvs-broyden"
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-law-runs", type=int, default=20)
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--laws", choices=["ibvs", "all", "both"], default="both", help="laws of the target sweep")
    ap.add_argument("--skip-target", action="store_true")
    ap.add_argument("--skip-per-law", action="store_true")
    ap.add_argument("--skip-reference", action="store_true")
    ap.add_argument("--skip-batch-sizes", action="store_true")
    ap.add_argument("--skip-every-law", action="store_true")
    ap.add_argument("--every-law-runs", type=int, default=200, help="runs per law of the every-law table")
    ap.add_argument("--every-law-batch", type=int, default=1024, help="batch size of the every-law table")
    ap.add_argument("--reference-runs", type=int, default=1000, help="runs per IBVS variant against the naive loop")
    ap.add_argument("--batch-sizes", default="1,10,100,1000,10000")
    ap.add_argument("--batch-law", choices=["ibvs-current", "ibvs-desired", "ibvs-mean"], default="ibvs-current",
                    help="the IBVS variant of the batch-size table")
    ap.add_argument("--batch-min-runs", type=int, default=200, help="runs of the batch-size table (at least a batch)")
    args = ap.parse_args()
    print(f"# vsp atlas benchmark ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start)")
    if not args.skip_per_law:
        print(f"\nPer law, serial, CPU time, {args.per_law_runs} runs of the comparison sweep each (no errors):\n")
        print("| law | runs | iterations | us/iter | in the law | in the engine | runs/s/core | iter/s/core "
              "| converged |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in per_law(args.per_law_runs):
            print(
                f"| {r['law']} | {r['runs']} | {r['iterations']} | {r['us_per_iter']:.0f} | {r['law_us']:.0f} | "
                f"{r['runner_us']:.0f} | {r['runs_per_s']:.1f} | {r['iter_per_s']:.0f} | {100 * r['converged']:.0f}% |"
            )
    if not args.skip_reference:
        print(f"\nBatch engine vs naive per-run loop, same starts and iteration counts, {args.reference_runs} runs "
              "per law, serial, CPU time:\n")
        print("| law | runs | iterations | batch engine iter/CPU s | naive loop iter/CPU s | ratio | run_many "
              "iter/CPU s (one law alone, start sampling included) | start sampling ms/start |")
        print("|---|---|---|---|---|---|---|---|")
        for r in reference(args.reference_runs):
            print(f"| {r['law']} | {r['runs']} | {r['iterations']} | {r['batch']:.0f} | {r['naive']:.0f} | "
                  f"{r['ratio']:.1f}x | {r['many']:.0f} | {r['sample_ms']:.2f} |", flush=True)
    if not args.skip_every_law:
        print(f"\nEvery law through the batch engine, {args.every_law_runs} runs each, batched ({args.every_law_batch} "
              "at a time) and alone (batches of one: the same code per run), serial, CPU time:\n")
        print("| law | runs | iterations | batched iter/CPU s | alone iter/CPU s | batched / alone | runs with the "
              "same outcome and iterations | converged |")
        print("|---|---|---|---|---|---|---|---|")
        for r in every_law(args.every_law_runs, args.every_law_batch):
            print(f"| {r['law']} | {r['runs']} | {r['iterations']} | {r['batched']:.0f} | {r['alone']:.0f} | "
                  f"{r['ratio']:.1f}x | {r['same']} / {r['runs']} | {100 * r['converged']:.0f}% |", flush=True)
    if not args.skip_batch_sizes:
        print(f"\n{args.batch_law} through the batch engine against the batch size, serial, CPU time (each row: "
              f"max({args.batch_min_runs}, batch size) runs):\n")
        print("| batch size | runs | iterations | iter/CPU s | us/iter |")
        print("|---|---|---|---|---|")
        for r in batch_sizes([int(x) for x in args.batch_sizes.split(",")], args.batch_law, args.batch_min_runs):
            print(f"| {r['batch']} | {r['runs']} | {r['iterations']} | {r['rate']:.0f} | {r['us']:.1f} |", flush=True)
    if not args.skip_target:
        choices = {"ibvs": [IBVS_LAWS], "all": [ALL_LAWS], "both": [IBVS_LAWS, ALL_LAWS]}[args.laws]
        print(f"\nTarget sweep: {args.runs} runs, up to 500 iterations, process pool, wall clock:\n")
        print("| laws | runs | workers | wall s | mean iter/run | runs/s | iter/s | iter/s/core | 10,000 runs in "
              "| worker CPU s | iter per CPU s | 10,000 runs on idle cores |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|")
        for laws in choices:
            r = target(args.runs, args.workers, laws)
            print(
                f"| {r['laws']} | {r['runs']} | {r['workers']} | {r['wall_s']:.1f} | {r['mean_iter']:.0f} | "
                f"{r['runs_per_s']:.1f} | {r['iter_per_s']:.0f} | {r['iter_per_s_core']:.0f} | "
                f"{r['projected_10k_s']:.0f} s | {r['worker_cpu_s']:.0f} | {r['iter_per_cpu_s']:.0f} | "
                f"{r['idle_10k_s']:.0f} s |",
                flush=True,
            )
    print(f"\nload average at the end: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
