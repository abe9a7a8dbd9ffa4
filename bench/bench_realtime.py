"""Real-time rate test of the full loop with recording: the tables of docs/performance.md ("Real-time loop").

    python3 bench/bench_realtime.py                  # the matrix of issue 5 (10 runs of 5 s), Markdown table
    python3 bench/bench_realtime.py --seconds 10 --fifo 50 --json
    python3 bench/bench_realtime.py --cpu-budget     # CPU time per frame of each part, per size (load-insensitive)

Without ``--cpu-budget`` this is ``vsp bench`` (every option is passed through; see ``vsp bench --help``). With it,
each part of one loop iteration is timed on its own thread's CPU clock (``time.thread_time``, best of 5 x 100
calls), which other processes on the machine barely disturb: the synthetic camera's render, ``ServoLoop.process``
(tracker, features, law), the ground-truth statistics and the recording job of one frame (run inline). The loop
thread's share is render + process + statistics; the writer thread's share is the recording job.
"""

from __future__ import annotations

import io
import sys
import time
from typing import Any, Callable

import numpy as np

from vsp.cli import main
from vsp.cli.bench import MATRIX, bench_scenario
from vsp.pipeline import ServoLoop
from vsp.pipeline.summary import RunStats
from vsp.pipeline.tap import RecordingTap
from vsp.recorder import Recorder
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.frame import Frame


def _cpu_ms(fn: Callable[[], object], calls: int = 100, repeats: int = 5) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.thread_time()
        for _ in range(calls):
            fn()
        best = min(best, (time.thread_time() - t0) / calls * 1e3)
    return best


class _InlineWriter:
    """Runs a recording job at once, on this thread (to time it)."""

    last_lag_ms = 0.0
    last_job_ms = 0.0

    def queued_frames(self) -> int:
        return 0

    def submit(self, job, nbytes: int = 0, frame: bool = False) -> None:  # noqa: ANN001
        steps = job()
        if steps is not None:
            for _ in steps:
                pass


def cpu_budget(supersample: int = 2) -> str:
    """Markdown table: CPU ms per frame of each part, and the loop thread's share of the frame period."""
    base = load_scenario(resolve("default"))
    rows = [
        "| size | render | process (detect + features + law) | statistics | loop thread total | recording job "
        "(writer thread) | loop thread share of the period at the top rate |",
        "|---|---|---|---|---|---|---|",
    ]
    top_rate: dict[tuple[int, int], float] = {}
    for w, h, r in MATRIX:
        if r is not None:
            top_rate[(w, h)] = max(top_rate.get((w, h), 0.0), r)
    for (w, h), rate in top_rate.items():
        rows.append(_budget_row(bench_scenario(base, w, h, rate, None), supersample, rate))
    return "\n".join(rows)


def _budget_row(s: Scenario, supersample: int, rate: float) -> str:
    """One row of :func:`cpu_budget`: the parts of one frame of ``s`` timed on this thread's CPU clock."""
    loop = ServoLoop(s, None, supersample=supersample)
    cMo = s.pose.initial.cMo
    camera = loop._camera  # noqa: SLF001 (the bench times the renderer alone)
    assert camera is not None
    image = camera.render(cMo)
    frame = Frame(0, 0.0, image, cMo, None)
    render = _cpu_ms(lambda: camera.render(cMo))
    process = _cpu_ms(lambda: loop.process(frame))
    run_stats = RunStats()
    stats = _cpu_ms(lambda: run_stats.observe_ground_truth(cMo, loop.true_intrinsics, loop.target))
    tap = RecordingTap(Recorder(io.BytesIO()), s, loop.goal, loop.law)
    tap.recorder.prepare(tap.topics(simulated_source=True))
    step = loop.process(frame)
    stages = {k: 0.0 for k in ("acquire", "detect", "features", "law", "robot")}
    writer: Any = _InlineWriter()
    record = _cpu_ms(lambda: tap.submit_frame(writer, 0, step, np.eye(4), 0, 0, 0.0, stages))
    total = render + process + stats
    w, h = s.camera.intrinsics.width, s.camera.intrinsics.height
    return (
        f"| {w}x{h} | {render:.2f} | {process:.2f} | {stats:.2f} | {total:.2f} | {record:.2f} "
        f"| {100 * total * rate / 1e3:.0f} % of {1e3 / rate:.2f} ms ({rate:g} Hz) |"
    )


if __name__ == "__main__":
    args = sys.argv[1:]
    if "--cpu-budget" in args:
        print("CPU ms per frame (thread CPU time, best of 5 x 100), synthetic camera supersample 2")
        print(cpu_budget())
        sys.exit(0)
    sys.exit(main(["bench", *args]))
