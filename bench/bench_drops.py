"""Why a paced run drops frames: which process was late, and what the controller was doing.

    python3 bench/bench_drops.py [--size 640x480] [--rate 240] [--seconds 10] [--runs 2] [--placement pin off]

Runs the paced pipeline (world and recorder in their own processes, recording on, as ``vsp bench``) with the
world's per-frame trace on, and notes per processed frame the controller's times (grab called and returned, the
step's wall and thread-CPU time, the command and record hand-off). Each gap in the frame indices the controller saw
is then put in one class:

* **world late**: the missing frame was never captured (the world woke after its time, ``world.frames_skipped_late``);
* **controller working**: the controller's previous frame took more than a period of CPU (work, or a collection);
* **controller preempted**: the previous frame's step or hand-off took a period of wall time but little CPU (the
  controller waited for a CPU: another process ran on it);
* **controller woke late**: the controller asked for its next frame in time but got it late (its wake-up waited).

Each dropped frame is printed (stderr) with its class and the controller's previous frame: its CPU and wall time and
whether the tracker searched the whole frame. Also printed per run: the controller's involuntary context switches per
1,000 frames (how often another process took its CPU: the measure that does not depend on the machine's load as the
drops do), the controller's garbage collections, the world's wake-up lateness and render time, the controller's CPU
time (step and record hand-off) of frames 0, 1 and 2 against the median frame after them, and how long the target's
acquisition took (frame 0 answered before the world's clock started, docs/realtime.md), and the recorder's time on
frame 0 against its median (``/vsp/timing``'s ``writer_ms``). Wall-clock numbers depend on
the machine's load: say it next to them.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from vsp.cli.bench import bench_scenario, parse_size
from vsp.ipc.placement import PLACEMENTS
from vsp.pipeline.processes import ProcessServoLoop, ProcessTap
from vsp.scenario import load_scenario
from vsp.scenarios import resolve


def _nivcsw() -> int:
    return resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw


def _or_nan(x: float | None) -> float:
    return math.nan if x is None else float(x)


def _writer_ms(path: Path) -> list[float]:
    """The recorder's time per frame (``/vsp/timing``'s ``writer_ms``), in frame order."""
    from mcap.reader import make_reader

    out = []
    with open(path, "rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/vsp/timing"]):
            out.append(float(json.loads(m.data)["writer_ms"]))
    return out


def run(width: int, height: int, rate: float, seconds: float, placement: str, tmp: Path) -> dict[str, Any]:
    s = bench_scenario(load_scenario(resolve("default")), width, height, rate, None)
    name = f"{placement}_{len(list(tmp.iterdir()))}"
    trace = tmp / f"world_{name}.npy"
    loop = ProcessServoLoop(s, tmp / f"drops_{name}.mcap", realtime=True, max_duration_s=seconds,
                            supersample=2, placement=placement, world_trace=str(trace))
    rows: list[dict[str, float]] = []
    cur: dict[str, float] = {}
    collections: list[float] = []
    grab, process, tap_frame = loop.source.grab, loop.process, ProcessTap.frame

    def noted_grab() -> Any:
        t_call = time.perf_counter()
        frame = grab()
        if frame is not None:
            cur.clear()
            cur.update(index=frame.index, t_call=t_call, t_got=time.perf_counter(),
                       capture=frame.capture_wall if frame.capture_wall is not None else math.nan)
        return frame

    def noted_process(frame: Any) -> Any:
        t0, c0 = time.perf_counter(), time.thread_time()
        step = process(frame)
        cur.update(step_wall=time.perf_counter() - t0, step_cpu=time.thread_time() - c0,
                   full_search=step.detections.path == "full")
        return step

    def noted_frame(self: ProcessTap, *args: Any, **kwargs: Any) -> float:
        c0 = time.thread_time()
        ms = tap_frame(self, *args, **kwargs)
        cur.update(done=time.perf_counter(), tap_cpu=time.thread_time() - c0)
        rows.append(dict(cur))
        return ms

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            collections.append(time.perf_counter())

    loop.source.grab = noted_grab  # type: ignore[method-assign]
    loop.process = noted_process  # type: ignore[method-assign]
    ProcessTap.frame = noted_frame  # type: ignore[method-assign]
    gc.callbacks.append(on_gc)
    try:
        switches0 = _nivcsw()
        summary = loop.run()
        switches = _nivcsw() - switches0
    finally:
        gc.callbacks.remove(on_gc)
        ProcessTap.frame = tap_frame  # type: ignore[method-assign]
    world = np.load(trace)
    writer_ms = _writer_ms(tmp / f"drops_{name}.mcap")
    captured = {int(r[0]) for r in world}
    period = 1.0 / rate
    kinds = {"world late": 0, "controller working": 0, "controller preempted": 0, "controller woke late": 0}
    gc_in_gaps = 0
    dropped_at: list[int] = []
    notes: list[str] = []
    for prev, this in zip(rows[:-1], rows[1:], strict=True):
        missing = [m for m in range(int(prev["index"]) + 1, int(this["index"]))]
        if not missing:
            continue
        dropped_at.extend(missing)
        for m in missing:
            if m not in captured:
                kind = "world late"
            elif prev["step_cpu"] + prev["tap_cpu"] > period:
                kind = "controller working"
            elif (prev["done"] - prev["t_call"]) > period:
                kind = "controller preempted"
            else:
                kind = "controller woke late"
            kinds[kind] += 1
            search = "full-frame search" if prev["full_search"] else "ROI"
            notes.append(f"{m} ({kind}; frame {int(prev['index'])}: {1e3 * (prev['step_cpu'] + prev['tap_cpu']):.2f} ms"
                         f" CPU, {1e3 * (prev['done'] - prev['t_call']):.2f} ms wall, {search})")
        gc_in_gaps += any(prev["t_call"] <= t <= this["t_got"] for t in collections)
    late = world[:, 2] - world[:, 1]
    render = world[:, 4] - world[:, 3]
    step_cpu = np.array([r["step_cpu"] for r in rows])
    return {
        "placement": (summary.world or {}).get("placement", placement), "frames": summary.frames,
        "captured": summary.frames_captured, "dropped": summary.dropped_frames, **kinds,
        "gc_in_gaps": gc_in_gaps, "collections": len(collections), "dropped_at": dropped_at,
        "notes": notes,
        "switches_per_1000": 1e3 * switches / max(1, summary.frames),
        "world_late_p99_ms": 1e3 * float(np.percentile(late, 99)),
        "render_p99_ms": 1e3 * float(np.percentile(render, 99)),
        "render_cpu_p99_ms": 1e3 * float(np.percentile(world[:, 5], 99)),
        "step_cpu_p99_ms": 1e3 * float(np.percentile(step_cpu, 99)), "latency_p99_ms": summary.latency_ms.get("p99"),
        "first_cpu_ms": [1e3 * (r["step_cpu"] + r["tap_cpu"]) for r in rows[:3]],
        "after_cpu_ms": 1e3 * float(np.median([r["step_cpu"] + r["tap_cpu"] for r in rows[3:]] or [math.nan])),
        "acquisition_ms": _or_nan((summary.world or {}).get("acquisition_ms")),
        "writer_first_ms": writer_ms[0] if writer_ms else math.nan,
        "writer_median_ms": float(np.median(writer_ms)) if writer_ms else math.nan,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", default="640x480")
    p.add_argument("--rate", type=float, default=240.0)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--runs", type=int, default=2, help="runs per placement, interleaved")
    p.add_argument("--placement", nargs="+", choices=PLACEMENTS, default=["pin", "off"])
    args = p.parse_args(argv)
    w, h = parse_size(args.size)
    results = []
    with tempfile.TemporaryDirectory(prefix="vsp-drops-") as tmp:
        for _ in range(args.runs):
            for placement in args.placement:
                r = run(w, h, args.rate, args.seconds, placement, Path(tmp))
                results.append(r)
                at = "; ".join(r["notes"][:12])
                print(f"  {placement}: {r['dropped']} dropped" + (f" (frames {at})" if at else ""), file=sys.stderr,
                      flush=True)
    print(f"{w}x{h} at {args.rate:g} Hz, {args.seconds:g} s a run, recording on; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f} at the end")
    print("| placement | frames | dropped | world late | controller working | controller preempted | controller woke "
          "late | runs of drops with a GC | controller involuntary switches / 1000 frames | world wake-up late p99 ms "
          "| render p99 ms (CPU p99) | step CPU p99 ms | latency p99 ms | controller CPU of frames 0 / 1 / 2 ms ("
          "median after) | acquisition ms | recorder ms of frame 0 (median) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['placement']} | {r['frames']} | {r['dropped']} | {r['world late']} | {r['controller working']} "
              f"| {r['controller preempted']} | {r['controller woke late']} | {r['gc_in_gaps']} "
              f"| {r['switches_per_1000']:.0f} | {r['world_late_p99_ms']:.2f} | {r['render_p99_ms']:.2f} "
              f"({r['render_cpu_p99_ms']:.2f}) | {r['step_cpu_p99_ms']:.2f} | {r['latency_p99_ms']:.2f} "
              f"| {' / '.join(f'{c:.2f}' for c in r['first_cpu_ms'])} ({r['after_cpu_ms']:.2f}) "
              f"| {r['acquisition_ms']:.1f} | {r['writer_first_ms']:.2f} ({r['writer_median_ms']:.2f}) |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
