"""``vsp bench [--size WxH] [--rate HZ] [--seconds N] [--json]``: the real-time rate test.

Runs the full loop (synthetic camera -> AprilTag tracker -> features -> IBVS -> simulated robot) with recording to
MCAP, paced by the wall clock at each rate, for N seconds of frames, and prints one row per configuration: achieved
rate, dropped frames, capture-to-command latency, per-stage milliseconds, CPU use and recording throughput. Without
``--size``/``--rate`` it runs the matrix of issue 5 and checks its targets.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from vsp.ipc.placement import PLACEMENTS
from vsp.pipeline.loop import ServoLoop
from vsp.pipeline.processes import ProcessServoLoop
from vsp.recorder import Recorder
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.pacing_probe import FrameTimes, StallWatch, drops_in_stalls, frames_clear_of_stalls, probe_pacing

# (width, height, rate) of the matrix; None = batch (as fast as possible).
MATRIX: list[tuple[int, int, float | None]] = [
    (640, 480, 30.0), (640, 480, 60.0), (640, 480, 120.0), (640, 480, 240.0),
    (1280, 720, 30.0), (1280, 720, 60.0), (1280, 720, 120.0),
    (1920, 1080, 30.0), (1920, 1080, 60.0),
    (640, 480, None),
]
# Real-time targets: zero drops and p99 latency under one period. Batch target: loop iterations per second.
REALTIME_TARGETS = {(640, 480, 240.0), (1280, 720, 120.0), (1920, 1080, 60.0)}
BATCH_TARGET_HZ = {(640, 480): 400.0}
# Simulated time step of batch runs (only the servo's speed per iteration depends on it).
BATCH_FRAME_RATE_HZ = 240.0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="real-time rate test of the full loop with recording",
        description="Run the full loop with recording on synthetic video at given sizes and rates and print "
        "achieved rate, dropped frames, latency (p50/p99/max), per-stage ms, CPU use and recording MB/s. "
        "Without --size/--rate: the standard matrix (640x480 at 30/60/120/240 Hz, 1280x720 at 30/60/120 Hz, "
        "1920x1080 at 30/60 Hz, 640x480 batch) with its targets.",
    )
    p.add_argument("--size", action="append", default=None, metavar="WxH", help="image size (repeatable)")
    p.add_argument(
        "--rate", action="append", default=None, metavar="HZ",
        help="camera rate in Hz, or 'batch' for as fast as possible (repeatable)",
    )
    p.add_argument("--seconds", type=float, default=5.0, help="seconds of frames per configuration (default 5)")
    p.add_argument("--json", action="store_true", help="print the rows as one JSON array instead of a table")
    p.add_argument(
        "--supersample", type=int, default=2,
        help="synthetic-camera samples per pixel and axis (default 2; the renderer's cost, not the pipeline's)",
    )
    p.add_argument(
        "--decimate", type=float, default=None,
        help="AprilTag quad_decimate (default: 1 up to 640 px wide, 2 above)",
    )
    p.add_argument("--out-dir", type=Path, default=None, help="keep the recordings here (default: a temp dir)")
    p.add_argument("--scenario", default="default", help="scenario the runs are derived from (default: default)")
    p.add_argument("--strict", action="store_true", help="exit 1 when a target is missed")
    p.add_argument(
        "--fifo", type=int, default=None, metavar="PRIORITY",
        help="run the loop and its writer thread under SCHED_FIFO at this priority (1-99; needs root or "
        "CAP_SYS_NICE), as a real-time servo would be deployed; default: the normal scheduler",
    )
    p.add_argument(
        "--no-probe", action="store_true",
        help="skip the machine measurements of each real-time configuration: the empty paced loop run before it "
        "and the stall watch during it (which attributes drops and latency to the machine's stalls)",
    )
    p.add_argument(
        "--in-process", action="store_true",
        help="the recorder in this process (a thread records; in real time the loop thread also renders), as "
        "before issue 15; default: the recorder in its own process (and in real time the world in its own)",
    )
    p.add_argument(
        "--placement", choices=PLACEMENTS, default="off",
        help="where a real-time run's processes run (vsp run --placement): off (default: the scheduler decides), "
        "pin (the controller's loop on one CPU, the recorder on the others at a lower priority) or auto (pin when "
        "other programs leave the machine free)",
    )
    p.set_defaults(func=_main)


def parse_size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--size: expected WIDTHxHEIGHT such as 640x480, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ValueError(f"--size: {w}x{h} is outside 16..8192 pixels")
    return w, h


def parse_rate(text: str) -> float | None:
    if text.strip().lower() == "batch":
        return None
    try:
        rate = float(text)
    except ValueError:
        raise ValueError(f"--rate: expected a number of Hz or 'batch', got {text!r}") from None
    if not (math.isfinite(rate) and 0 < rate <= 10_000):
        raise ValueError(f"--rate: must be in (0, 10000] Hz, got {text!r}")
    return rate


def bench_scenario(base: Scenario, width: int, height: int, rate_hz: float, decimate: float | None) -> Scenario:
    """``base`` at another image size (focal length scaled with the width, principal point centred) and rate, with a
    gain low enough that the servo is still moving after the run (0.2 /s), never stopping on convergence early."""
    scale = width / base.camera.width
    camera = dataclasses.replace(
        base.camera, width=width, height=height, px=base.camera.px * scale, py=base.camera.py * scale,
        u0=(width - 1) / 2.0, v0=(height - 1) / 2.0, rate_hz=rate_hz,
    )
    tracker = dataclasses.replace(
        base.tracker, quad_decimate=decimate if decimate is not None else (1.0 if width <= 640 else 2.0)
    )
    return base.replace(camera=camera, tracker=tracker, gain=0.2, max_iterations=10_000_000, name="bench")


@contextlib.contextmanager
def _scheduler(fifo: int | None) -> Iterator[None]:
    """Run the block under SCHED_FIFO at priority ``fifo`` (threads started inside inherit it), then restore."""
    if fifo is None:
        yield
        return
    if not 1 <= fifo <= 99:
        raise ValueError(f"--fifo: priority must be in 1..99, got {fifo}")
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))
    except PermissionError:
        raise PermissionError("--fifo: SCHED_FIFO needs root or CAP_SYS_NICE") from None
    try:
        yield
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def _cpu_seconds() -> float:
    """CPU seconds of this process and of its reaped children (the world and recorder processes of a run are
    reaped when it ends; the stall watch after the measurement)."""
    total = 0.0
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        total += r.ru_utime + r.ru_stime
    return total


def run_one(
    base: Scenario, width: int, height: int, rate_hz: float | None, seconds: float, supersample: int,
    decimate: float | None, out_dir: Path, fifo: int | None = None, probe: bool = True, in_process: bool = False,
    placement: str = "off",
) -> dict[str, Any]:
    """One configuration; returns its row.

    With ``probe`` (real time only), an empty loop paced at the same rate runs for the same time just before, under
    the same scheduler: its drops and lateness are the machine's, not the pipeline's (``idle_*`` fields); and a
    :class:`~vsp.source.pacing_probe.StallWatch` records the machine's stalls during the run itself, which say how
    many of the run's drops fell in at least a frame period of stalls (``dropped_in_stalls``, ``stalls*``), how many
    processed frames had a stall between capture and command (``frames_hit_by_stalls``) and the p99 latency of the
    others (``latency_p99_clear_ms``: the pipeline's own, on a machine that does not stall).
    """
    realtime = rate_hz is not None
    idle = None
    if rate_hz is not None and probe:
        with _scheduler(fifo):
            idle = probe_pacing(rate_hz, seconds)
    s = bench_scenario(base, width, height, rate_hz if rate_hz is not None else BATCH_FRAME_RATE_HZ, decimate)
    if not realtime:
        s = s.replace(max_iterations=max(200, int(round(seconds * 500))))
    path = out_dir / f"bench_{width}x{height}_{'batch' if not realtime else f'{rate_hz:g}hz'}.mcap"
    processes = not in_process  # as vsp run: the recorder in its own process (batch: the world here, lock-step)
    recorder = None if processes else Recorder(path)
    try:
        with _scheduler(fifo):  # the world and recorder processes inherit the scheduler
            loop: ServoLoop
            if processes and realtime:
                loop = ProcessServoLoop(
                    s, path, realtime=True, max_duration_s=seconds, supersample=supersample, placement=placement
                )
            elif processes:
                loop = ProcessServoLoop(s, path, world_process=False, supersample=supersample)
            else:
                loop = ServoLoop(
                    s, recorder, realtime=realtime, max_duration_s=seconds if realtime else None,
                    supersample=supersample,
                )
        times = FrameTimes.attach(loop)
        watch = StallWatch() if (realtime and probe) else None
        with _scheduler(fifo), (watch if watch is not None else contextlib.nullcontext()):
            cpu0, wall0 = _cpu_seconds(), time.perf_counter()
            summary = loop.run()
            wall, cpu = time.perf_counter() - wall0, _cpu_seconds() - cpu0
    finally:
        if recorder is not None:
            recorder.close()
    in_stalls, p99_clear, hit = None, None, None
    index, captured, commanded = times.arrays()
    if watch is not None and rate_hz is not None and len(index):
        in_stalls = drops_in_stalls(index, captured, 1.0 / rate_hz, watch.gaps)
        clear = frames_clear_of_stalls(captured, commanded, watch.gaps)
        ok = np.isfinite(commanded)
        hit = int(np.sum(ok & ~clear))
        if np.any(ok & clear):
            p99_clear = float(np.percentile(1e3 * (commanded - captured)[ok & clear], 99))
    size_mb = path.stat().st_size / 1e6
    lat, st = summary.latency_ms, summary.stages_ms
    row: dict[str, Any] = {
        "size": f"{width}x{height}",
        "mode": "realtime" if realtime else "batch",
        # The names of the run summary's fields (RunSummary): target_rate_hz, achieved_rate_hz, frames, ...
        "target_rate_hz": rate_hz,
        "achieved_rate_hz": summary.achieved_rate_hz if realtime else summary.loop_rate_hz,
        "frames": summary.frames,
        "frames_captured": summary.frames_captured,
        "dropped_frames": summary.dropped_frames,
        "latency_ms": {k: lat.get(k) for k in ("p50", "p99", "max")},
        "stages_ms": {k: dict(v) for k, v in st.items()},
        "latency_world_ms": {k: summary.latency_world_ms.get(k) for k in ("p50", "p99")},
        "latency_controller_ms": {k: summary.latency_controller_ms.get(k) for k in ("p50", "p99")},
        "processes": "world, recorder" if processes else "one",
        "watchdog_trips": (summary.world or {}).get("watchdog_trips"),
        "dropped_world_late": (summary.world or {}).get("frames_skipped_late"),
        "placement": (summary.world or {}).get("placement"),
        "cpu_percent": 100.0 * cpu / wall if wall > 0 else math.nan,
        "cpu_ms_per_frame": 1e3 * cpu / summary.frames if summary.frames else math.nan,
        "record_mb_s": size_mb / wall if wall > 0 else math.nan,
        "recording_mb": size_mb,
        "writer_max_lag_ms": (summary.recorder or {}).get("max_lag_ms"),
        "writer_blocked_ms": (summary.recorder or {}).get("blocked_ms"),
        "status": summary.status,
        "supersample": supersample,
        "quad_decimate": s.tracker.quad_decimate,
        "wall_s": wall,
        "scheduler": "normal" if fifo is None else f"SCHED_FIFO {fifo}",
        "dropped_in_stalls": in_stalls,
        "frames_hit_by_stalls": hit,
        "latency_p99_clear_ms": p99_clear,
        "stalls": None if watch is None else len(watch.gaps),
        "stalls_total_ms": None if watch is None else 1e3 * watch.total_s,
        "stalls_longest_ms": None if watch is None else 1e3 * watch.longest_s,
        "stall_watch_fifo": None if watch is None else watch.realtime,
        "idle_dropped": None if idle is None else idle.dropped,
        "idle_late_p99_ms": None if idle is None else idle.late_p99_ms,
        "idle_late_max_ms": None if idle is None else idle.late_max_ms,
    }
    row["target"], row["met"] = _target(row, width, height, rate_hz)
    return row


def _target(row: dict[str, Any], width: int, height: int, rate_hz: float | None) -> tuple[str | None, bool | None]:
    if rate_hz is None:
        goal = BATCH_TARGET_HZ.get((width, height))
        if goal is None:
            return None, None
        return f">= {goal:g} it/s", bool(row["achieved_rate_hz"] >= goal)
    if (width, height, rate_hz) not in REALTIME_TARGETS:
        return None, None
    period_ms = 1e3 / rate_hz
    p99 = row["latency_ms"]["p99"]
    met = row["dropped_frames"] == 0 and p99 is not None and p99 < period_ms
    return f"0 drops, p99 < {period_ms:.2f} ms", bool(met)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a Markdown table (what docs/performance.md shows)."""

    def f(x: Any, digits: int = 1) -> str:
        return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"

    head = (
        "| size | target Hz | achieved Hz | processed | dropped (in machine stalls; world late) "
        "| machine stalls: n, total / longest ms | empty loop: dropped, late p99 / max ms "
        "| latency p50 / p99 / max ms | world / controller p99 ms | p99 ms of frames clear of stalls (frames hit) "
        "| acquire | detect | features | law | robot | record ms | CPU % | CPU ms/frame | rec MB/s | target | met |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        st = {k: v.get("mean") for k, v in r["stages_ms"].items()}
        lat = r["latency_ms"]
        met = "" if r["met"] is None else ("yes" if r["met"] else "**no**")
        in_stalls = r.get("dropped_in_stalls")
        late = r.get("dropped_world_late")
        notes = [f"{x}" for x in (in_stalls,) if x is not None] + ([f"world {late}"] if late is not None else [])
        dropped = f"{r['dropped_frames']}" + (f" ({'; '.join(notes)})" if notes else "")
        stalls = (
            "-" if r.get("stalls") is None
            else f"{r['stalls']}, {f(r['stalls_total_ms'], 0)} / {f(r['stalls_longest_ms'], 1)}"
        )
        clear = (
            "-" if r.get("latency_p99_clear_ms") is None
            else f"{f(r['latency_p99_clear_ms'], 2)} ({r['frames_hit_by_stalls']})"
        )
        idle = (
            "-" if r.get("idle_dropped") is None
            else f"{r['idle_dropped']}, {f(r['idle_late_p99_ms'], 2)} / {f(r['idle_late_max_ms'], 2)}"
        )
        lines.append(
            f"| {r['size']} | {'batch' if r['target_rate_hz'] is None else f(r['target_rate_hz'], 0)} "
            f"| {f(r['achieved_rate_hz'])} | {r['frames']} | {dropped} | {stalls} | {idle} "
            f"| {f(lat['p50'], 2)} / {f(lat['p99'], 2)} / {f(lat['max'], 2)} "
            f"| {f(r['latency_world_ms'].get('p99'), 2)} / {f(r['latency_controller_ms'].get('p99'), 2)} | {clear} "
            f"| {f(st['acquire'], 2)} | {f(st['detect'], 2)} | {f(st['features'], 2)} | {f(st['law'], 2)} "
            f"| {f(st['robot'], 2)} | {f(st['record'], 2)} | {f(r['cpu_percent'], 0)} | {f(r['cpu_ms_per_frame'], 2)} "
            f"| {f(r['record_mb_s'], 1)} "
            f"| {r['target'] or ''} | {met} |"
        )
    return "\n".join(lines)


def _main(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= 3600):
        raise ValueError(f"--seconds: must be in (0, 3600], got {args.seconds}")
    if args.supersample < 1:
        raise ValueError(f"--supersample: must be >= 1, got {args.supersample}")
    if args.size is None and args.rate is None:
        configs = list(MATRIX)
    else:
        sizes = [parse_size(x) for arg in (args.size or ["640x480"]) for x in arg.split(",")]
        rates = [parse_rate(x) for arg in (args.rate or ["30"]) for x in arg.split(",")]
        configs = [(w, h, r) for (w, h) in sizes for r in rates]
    base = load_scenario(resolve(args.scenario))
    rows = []
    with tempfile.TemporaryDirectory(prefix="vsp-bench-") as tmp:
        out_dir = args.out_dir if args.out_dir is not None else Path(tmp)
        out_dir.mkdir(parents=True, exist_ok=True)
        for w, h, r in configs:
            if not args.json:
                print(f"running {w}x{h} {'batch' if r is None else f'{r:g} Hz'} ...", file=sys.stderr, flush=True)
            rows.append(run_one(base, w, h, r, args.seconds, args.supersample, args.decimate, out_dir, args.fifo,
                                  probe=not args.no_probe, in_process=args.in_process,
                                placement=args.placement))
    if args.json:
        json.dump(_finite_or_none(rows), sys.stdout)
        sys.stdout.write("\n")
    else:
        load = os.getloadavg()[0]
        print(
            f"vsp bench: {args.seconds:g} s per configuration, synthetic camera supersample {args.supersample}, "
            f"{os.cpu_count()} CPUs (load average {load:.2f} at the end), scheduler "
            f"{'normal' if args.fifo is None else f'SCHED_FIFO {args.fifo}'}; stage columns are means, latency is "
            "frame capture to command; machine stalls = late wake-ups over 2 ms of a 1 kHz watcher process "
            "(SCHED_FIFO when allowed) during the run, and in brackets the drops that fell in at least a frame "
            "period of them, then the frame times the world itself let pass ('world late'; the rest were captured "
            "while the controller was still busy); 'empty loop' = the same pacing with no work, run just before "
            "(the machine's own drops and lateness)"
        )
        placements = sorted({r["placement"] for r in rows if r.get("placement")})
        if placements:
            print(f"placement of the processes: {'; '.join(placements)}")
        print(format_table(rows))
    missed = [r for r in rows if r["met"] is False]
    return 1 if (missed and args.strict) else 0


def _finite_or_none(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_finite_or_none(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
