"""Where a batch frame's time goes: the reference servo of bench_visp_reference.py, stage by stage, in thread CPU.

    python3 bench/bench_batch_budget.py [--iterations 600] [--runs 3] [--supersample 2] [--recorder process,thread,none]

Runs the scenario ``bench_visp_reference.py`` runs (640x480, one tag, IBVS, 600 iterations) in batch, recorded as
``--recorder`` says (a comma-separated list, run interleaved, a column each): ``process`` as ``run_scenario`` does
(the world in this process, the recorder in its own: ``ProcessServoLoop(world_process=False)``), ``thread`` (the
recording thread: ``ServoLoop`` + the MCAP ``Recorder``), ``none`` (not recorded), the stages wrapped to add up
their loop-thread CPU time
(``time.thread_time``, which the other programs on the machine barely disturb): the render (inside acquire),
acquire's rest (the robot advancing, the frame ring's slot), detect, features, law, the robot command, and the
driver's own (the rest of the loop thread: statistics, bookkeeping, handing the frame to the recorder). The writer
thread's CPU is the process's CPU less the loop thread's (0 with the recorder process, whose CPU is its own). From
the loop thread's scheduler statistics (``/proc/thread-self/schedstat``): the time it was ready but waiting for a
CPU (the machine's load: other programs, the writer thread) and the time it was blocked (wall - CPU - waiting for a
CPU: the interpreter lock held by the writer thread, a full recording queue, and the wait for the recorder to
finish at the end). The table gives the median of the runs for each way, then the loop's iterations per second
(the driver's, without the processes' start and the file's closing).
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
from vsp.pipeline.processes import ProcessServoLoop  # noqa: E402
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


RECORDERS = ("process", "thread", "none")


def one_run(iterations: int, supersample: int, recorder: str, out: Path) -> dict[str, float]:
    """CPU ms per frame of each part, the loop thread, the writer thread(s), and the loop's it/s."""
    s = reference_scenario(iterations)
    loop: ServoLoop = (
        ProcessServoLoop(s, out, world_process=False, supersample=supersample, chunk_size=chunk_size(s))
        if recorder == "process" else ServoLoop(s, None, supersample=supersample)
    )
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
    if recorder == "thread":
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
    row["other threads (writer)"] = max(proc - thread, 0.0) / n * 1e3
    row["loop thread waiting for a CPU"] = (rq1 - rq0) / n * 1e3
    row["loop thread blocked (lock, queue, end)"] = (wall - thread - (rq1 - rq0)) / n * 1e3
    row["wall per frame"] = 1e3 / summary.loop_rate_hz
    row["it/s"] = summary.loop_rate_hz
    return row


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iterations", type=int, default=600)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--supersample", type=int, default=2)
    p.add_argument("--recorder", default="process,thread,none",
                   help=f"comma-separated, run interleaved: {', '.join(RECORDERS)} (default: all three)")
    args = p.parse_args(argv)
    ways = [w.strip() for w in args.recorder.split(",") if w.strip()]
    bad = [w for w in ways if w not in RECORDERS]
    if bad or not ways:
        p.error(f"--recorder: {', '.join(bad) or 'nothing given'}: expected some of {', '.join(RECORDERS)}")
    rows: dict[str, list[dict[str, float]]] = {w: [] for w in ways}
    loads = []
    with tempfile.TemporaryDirectory(prefix="vsp-budget-") as tmp:
        for k in range(args.runs):
            for w in ways:
                rows[w].append(one_run(args.iterations, args.supersample, w, Path(tmp) / f"{w}{k}.mcap"))
            loads.append(os.getloadavg()[0])
    print(f"batch budget, reference servo 640x480, supersample {args.supersample}, {args.iterations} iterations, "
          f"median of {args.runs} interleaved runs; load average {', '.join(f'{x:.2f}' for x in loads)} after each "
          f"round")
    print("| ms per frame (thread CPU) | " + " | ".join(f"recorder: {w}" for w in ways) + " |")
    print("|---|" + "---|" * len(ways))
    for key in rows[ways[0]][0]:
        fmt = ".1f" if key == "it/s" else ".3f"
        meds = [statistics.median(r[key] for r in rows[w]) for w in ways]
        print(f"| {key} | " + " | ".join(f"{v:{fmt}}" for v in meds) + " |")
    print("it/s of each run: " + "; ".join(f"{w} " + ", ".join(f"{r['it/s']:.0f}" for r in rows[w]) for w in ways))
    return 0


if __name__ == "__main__":
    sys.exit(main())
