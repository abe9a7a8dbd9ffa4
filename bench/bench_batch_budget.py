"""Where a batch frame's time goes: the reference servo of bench_visp_reference.py, stage by stage, in thread CPU.

    python3 bench/bench_batch_budget.py [--iterations 600] [--runs 3] [--supersample 2] [--no-record]

Runs the scenario ``bench_visp_reference.py`` runs (640x480, one tag, IBVS, 600 iterations) in batch with recording
(``ServoLoop`` + the MCAP recorder, as ``run_scenario``), the stages wrapped to add up their loop-thread CPU time
(``time.thread_time``, which the other programs on the machine barely disturb): the render (inside acquire),
acquire's rest (the robot advancing), detect, features, law, the robot command, and the driver's own (the rest of
the loop thread: statistics, bookkeeping, handing the frame to the recorder). The writer thread's CPU is the
process's CPU less the loop thread's. From the loop thread's scheduler statistics (``/proc/thread-self/schedstat``):
the time it was ready but waiting for a CPU (the machine's load: other programs, the writer thread) and the time it
was blocked (wall - CPU - waiting for a CPU: in batch, the interpreter lock held by the writer thread, or a full
recording queue). Prints a table per run with the load average, then the loop's iterations per second (wall).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_visp_reference import reference_scenario  # noqa: E402

from vsp.pipeline.loop import ServoLoop  # noqa: E402
from vsp.pipeline.tap import chunk_size  # noqa: E402
from vsp.recorder import Recorder  # noqa: E402

PARTS = ("render", "acquire (rest)", "detect", "features", "law", "robot")


def _schedstat() -> tuple[float, float]:
    """(s on a CPU, s ready but waiting for one) of this thread so far (Linux; zeros elsewhere)."""
    try:
        with open("/proc/thread-self/schedstat") as f:
            on_cpu, waiting, _ = f.read().split()
    except OSError:
        return 0.0, 0.0
    return int(on_cpu) / 1e9, int(waiting) / 1e9


def _timed(acc: dict[str, float], name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        t0 = time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[name] += time.thread_time() - t0

    return wrapped


def one_run(iterations: int, supersample: int, record: bool, out: Path) -> dict[str, float]:
    """CPU ms per frame of each part, the loop thread, the writer thread(s), and the loop's it/s."""
    s = reference_scenario(iterations)
    loop = ServoLoop(s, None, supersample=supersample)
    acc = dict.fromkeys(("grab", *PARTS), 0.0)
    camera: Any = loop._camera  # noqa: SLF001 (the bench times the renderer inside the source)
    camera.render = _timed(acc, "render", camera.render)
    source: Any = loop.source
    source.grab = _timed(acc, "grab", source.grab)
    step: Any = loop.step
    step.tracker.process = _timed(acc, "detect", step.tracker.process)
    step.features.observe = _timed(acc, "features", step.features.observe)
    step.compute = _timed(acc, "law", step.compute)
    robot: Any = loop.robot
    robot.send_velocity = _timed(acc, "robot", robot.send_velocity)
    if record:
        loop.recorder = Recorder(out, chunk_size=chunk_size(s))
    t_thread, t_proc, t_wall = time.thread_time(), time.process_time(), time.perf_counter()
    _, rq0 = _schedstat()
    try:
        summary = loop.run()
    finally:
        if loop.recorder is not None:
            loop.recorder.close()
    thread = time.thread_time() - t_thread
    proc = time.process_time() - t_proc
    wall = time.perf_counter() - t_wall
    _, rq1 = _schedstat()
    n = summary.iterations
    row = {k: acc[k] / n * 1e3 for k in PARTS}
    row["acquire (rest)"] = (acc["grab"] - acc["render"]) / n * 1e3
    row["driver (rest of the loop thread)"] = thread / n * 1e3 - sum(row.values())
    row["loop thread"] = thread / n * 1e3
    row["other threads (writer)"] = (proc - thread) / n * 1e3
    row["loop thread waiting for a CPU"] = (rq1 - rq0) / n * 1e3
    row["loop thread blocked (lock, queue)"] = (wall - thread - (rq1 - rq0)) / n * 1e3
    row["wall per frame"] = 1e3 / summary.loop_rate_hz
    row["it/s"] = summary.loop_rate_hz
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iterations", type=int, default=600)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--supersample", type=int, default=2)
    p.add_argument("--no-record", action="store_true", help="no recorder (the loop thread alone)")
    args = p.parse_args(argv)
    rows = []
    loads = []
    with tempfile.TemporaryDirectory(prefix="vsp-budget-") as tmp:
        for k in range(args.runs):
            rows.append(one_run(args.iterations, args.supersample, not args.no_record, Path(tmp) / f"{k}.mcap"))
            loads.append(os.getloadavg()[0])
    print(f"batch budget, reference servo 640x480, supersample {args.supersample}, "
          f"{'no recording' if args.no_record else 'recording'}, {args.iterations} iterations; "
          f"load average {', '.join(f'{x:.2f}' for x in loads)} after each run")
    print("| ms per frame (thread CPU) | " + " | ".join(f"run {k + 1}" for k in range(len(rows))) + " | median |")
    print("|---|" + "---|" * (len(rows) + 1))
    for key in rows[0]:
        vals = [r[key] for r in rows]
        fmt = ".1f" if key == "it/s" else ".3f"
        print(f"| {key} | " + " | ".join(f"{v:{fmt}}" for v in vals) + f" | {statistics.median(vals):{fmt}} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
