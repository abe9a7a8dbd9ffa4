"""Real-time rate test of the full loop with recording: the tables of docs/performance.md ("Real-time loop").

    python3 bench/bench_realtime.py                  # the matrix of issue 5 (10 runs of 5 s), Markdown table
    python3 bench/bench_realtime.py --seconds 10 --fifo 50 --json
    python3 bench/bench_realtime.py --cpu-budget     # CPU time per frame of each part, per size (load-insensitive)
    python3 bench/bench_realtime.py --controller-budget   # the controller's CPU per frame outside detection

Without ``--cpu-budget`` this is ``vsp bench`` (every option is passed through; see ``vsp bench --help``). With it,
each part of one loop iteration is timed on its own thread's CPU clock (``time.thread_time``, best of 5 x 100
calls), which other processes on the machine barely disturb: the synthetic camera's render, ``ServoLoop.process``
(tracker, features, law), the ground-truth statistics and the recording job of one frame (run inline). The loop
thread's share is render + process + statistics; the writer thread's share is the recording job.
"""

from __future__ import annotations

import io
import math
import os
import pickle
import sys
import time
from typing import Any, Callable

import numpy as np

from vsp.cli import main
from vsp.cli.bench import MATRIX, bench_scenario
from vsp.ipc.mailbox import CommandMailbox
from vsp.pipeline import ServoLoop, StepResult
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


def controller_budget(supersample: int = 2, frames: int = 200) -> str:
    """Markdown table: the controller's CPU per frame outside detection, with the world and the recorder in their
    own processes (issue 15's budget: features + law + writing the command + handing the frame's record over),
    along a converging run of the default IBVS scenario at 640x480 (thread CPU time, best of 5 per frame)."""
    base = load_scenario(resolve("default"))
    s = bench_scenario(base, 640, 480, 240.0, None)
    loop = ServoLoop(s, None, supersample=supersample)
    box = CommandMailbox.create()
    tap = RecordingTap(Recorder(io.BytesIO()), s, loop.goal, loop.law)
    sink = os.open(os.devnull, os.O_WRONLY)
    parts: dict[str, list[float]] = {"detect": [], "features + law": [], "command": [], "record hand-off": []}
    try:
        for _ in range(frames):
            frame = loop.source.grab()
            assert frame.image is not None
            detect = _cpu_ms(lambda frame=frame: loop.tracker.process(frame), calls=1)
            loop.tracker.reset()
            loop.tracker.process(frame)  # the state the step sees (tracking from the previous frame)
            best = math.inf
            for _ in range(5):
                t0 = time.thread_time()
                step = loop.process(frame)
                best = min(best, (time.thread_time() - t0) * 1e3)
            command = _cpu_ms(lambda v=step.velocity, j=frame.index: box.send(v, j, 1 / 240.0), calls=20)
            stages = {k: 0.0 for k in ("acquire", "detect", "features", "law", "robot", "record")}

            def hand_off(step: StepResult = step, stages: dict[str, float] = stages) -> None:
                record = tap.frame_record(0, step, None, 0, 0, 0.0, stages, 0)
                os.write(sink, pickle.dumps(("frame", record, "world", 0, 1, 0.0), protocol=pickle.HIGHEST_PROTOCOL))

            parts["detect"].append(detect)
            parts["features + law"].append(max(0.0, best - detect))
            parts["command"].append(command)
            parts["record hand-off"].append(_cpu_ms(hand_off, calls=5))
            if step.outcome != "continue":
                break
            loop.robot.send_velocity(step.velocity, s.dt)
    finally:
        os.close(sink)
        box.unlink()
        box.close()
    rows = ["| part | mean ms | p90 ms |", "|---|---|---|"]
    outside = np.zeros(len(parts["detect"]))
    for name, values in parts.items():
        a = np.asarray(values)
        rows.append(f"| {name} | {a.mean():.3f} | {np.percentile(a, 90):.3f} |")
        if name != "detect":
            outside += a
    rows.append(f"| **outside detection** (features + law + command + record hand-off) | **{outside.mean():.3f}** "
                f"| {np.percentile(outside, 90):.3f} |")
    return "\n".join(rows)


if __name__ == "__main__":
    args = sys.argv[1:]
    if "--controller-budget" in args:
        print("controller CPU ms per frame, 640x480 default IBVS (thread CPU time; the world and the recorder in their"
              " own processes)")
        print(controller_budget())
        sys.exit(0)
    if "--cpu-budget" in args:
        print("CPU ms per frame (thread CPU time, best of 5 x 100), synthetic camera supersample 2")
        print(cpu_budget())
        sys.exit(0)
    sys.exit(main(["bench", *args]))
