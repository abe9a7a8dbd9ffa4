"""Benchmark of the convergence atlas (issue 9): cost per ideal-feature iteration of every law, and a full sweep.

    python3 bench/bench_atlas.py                      # per-law table + the 10,000-run target sweep (about 5 min)
    python3 bench/bench_atlas.py --runs 1000          # a shorter target sweep
    python3 bench/bench_atlas.py --skip-target        # per-law table only

Per-law table: serial runs of the shipped ``comparison`` sweep (no calibration errors), timed with the process CPU
clock (robust to other load on the machine): microseconds per iteration in total, inside ``law.compute`` and in the
runner around it; runs and iterations per second per core.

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

import vsp.atlas.runner as runner_module
from vsp.atlas.engines import run_sweep
from vsp.atlas.runner import SweepRunner
from vsp.atlas.sweep import load_sweep, loads_sweep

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


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-law-runs", type=int, default=20)
    ap.add_argument("--runs", type=int, default=10000)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--laws", choices=["ibvs", "all", "both"], default="both", help="laws of the target sweep")
    ap.add_argument("--skip-target", action="store_true")
    ap.add_argument("--skip-per-law", action="store_true")
    args = ap.parse_args()
    print(f"# vsp atlas benchmark ({os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start)")
    if not args.skip_per_law:
        print(f"\nPer law, serial, CPU time, {args.per_law_runs} runs of the comparison sweep each (no errors):\n")
        print("| law | runs | iterations | us/iter | in law.compute | in runner | runs/s/core | iter/s/core "
              "| converged |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in per_law(args.per_law_runs):
            print(
                f"| {r['law']} | {r['runs']} | {r['iterations']} | {r['us_per_iter']:.0f} | {r['law_us']:.0f} | "
                f"{r['runner_us']:.0f} | {r['runs_per_s']:.1f} | {r['iter_per_s']:.0f} | {100 * r['converged']:.0f}% |"
            )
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
