#!/usr/bin/env python3
"""Export speeds and what the live view costs a paced run (issue 17).

    python3 bench/bench_live.py [--frames 300] [--repeat 3] [--seconds 10] [--rate 30] [--part export|live|all]

Export: makes a recording of the default scene (rendered 640x480, one tag, N frames; the gain is lowered so that the
run is still moving when the frame budget ends) and an image-less one (ideal features), then times ``vsp export
ros2`` and ``vsp export video`` on each: frames per second, best and median of ``--repeat`` (best: the machine with
the least interference; median: what a busy machine gives).

Live: paced runs (rendered, ``--rate`` Hz, ``--seconds`` each) in four configurations: no live view; the live
server with no client; one client subscribed to every topic; that client plus a stalled one (subscribes, never
reads). Each row: frames processed, dropped, the dropped frames that fell in a stall of the machine (a 1 kHz stall
watch runs alongside, :mod:`vsp.source.pacing_probe`), p99 capture-to-command latency, and the image and command
messages the reading client received.
"""

from __future__ import annotations

import argparse
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

from vsp.export.ros2 import export_ros2
from vsp.export.video import export_video
from vsp.layout import topics
from vsp.live.client import FoxgloveClient
from vsp.live.server import LiveServer, start_for_run
from vsp.pipeline import run_scenario
from vsp.pipeline.loop import ServoLoop
from vsp.recorder import Recorder
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.pacing_probe import FrameTimes, StallWatch, drops_in_stalls


def _best_median(fn: Callable[[], Any], repeat: int) -> tuple[float, float, Any]:
    wall = []
    result = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        wall.append(time.perf_counter() - t0)
    return min(wall), statistics.median(wall), result


def bench_export(frames: int, repeat: int, tmp: Path) -> None:
    base = load_scenario(resolve("default")).replace(max_iterations=frames, gain=0.05)
    cases = {"rendered": base.replace(name="rendered"), "ideal (no images)": base.replace(name="ideal",
                                                                                         features="ideal")}
    print(f"| recording ({frames} frames) | export | best frames/s | median frames/s | output MB |")
    print("|---|---|---|---|---|")
    for label, s in cases.items():
        src = tmp / f"{s.name}.mcap"
        run_scenario(s, src)
        for kind, suffix, fn in (("ros2", ".mcap", export_ros2), ("video", ".mp4", export_video)):
            out = tmp / f"{s.name}_{kind}{suffix}"
            def export(fn: Callable[..., Any] = fn, out: Path = out, src: Path = src) -> Any:
                return fn(src, out, force=True)

            best, median, r = _best_median(export, repeat)
            print(f"| {label} | {kind} | {r.frames / best:.0f} | {r.frames / median:.0f} | "
                  f"{out.stat().st_size / 1e6:.1f} |")
        sys.stdout.flush()


def _endless(rate: float) -> Scenario:
    s = load_scenario(resolve("default"))
    camera = dict(s.to_dict()["camera"], rate_hz=rate)
    return s.replace(name="live", camera=camera, max_iterations=10**6, tolerance_px=1e-9, gain=0.05)


def _paced(s: Scenario, seconds: float, out: Path, server: LiveServer | None) -> tuple[Any, int]:
    with Recorder(out) as rec:
        if server is not None:
            rec.sinks.append(server)
        loop = ServoLoop(s, rec, realtime=True, max_duration_s=seconds)
        times = FrameTimes.attach(loop)
        with StallWatch() as watch:
            summary = loop.run()
    index, captured, _ = times.arrays()
    return summary, drops_in_stalls(index, captured, 0.5 / s.camera.rate_hz, watch.gaps)


def bench_live(seconds: float, rate: float, tmp: Path) -> None:
    s = _endless(rate)
    print(f"| {rate:g} Hz, {seconds:g} s, rendered 640x480 | status | captured | processed | dropped | "
          "dropped in stalls | p99 latency ms | images / commands received |")
    print("|---|---|---|---|---|---|---|---|")
    for label in ("no live view", "live server, no client", "one client", "one client + one stalled client"):
        clients: list[FoxgloveClient] = []
        server = None if label == "no live view" else start_for_run("127.0.0.1:0")
        try:
            if server is not None and "client" in label and "no client" not in label:
                clients.append(FoxgloveClient(server.url))
                if "stalled" in label:
                    clients.append(FoxgloveClient(server.url, stalled=True))
                for c in clients:
                    c.subscribed.wait(10)
            summary, in_stalls = _paced(s, seconds, tmp / "live.mcap", server)
            time.sleep(0.5)
        finally:
            for c in clients:
                c.close()
            if server is not None:
                server.close()
        got = (f"{clients[0].count(topics.IMAGE)} / {clients[0].count(topics.COMMAND)}" if clients else "-")
        print(f"| {label} | {summary.status} | {summary.frames_captured} | {summary.frames} | "
              f"{summary.dropped_frames} | {in_stalls} | {summary.latency_ms['p99']:.1f} | {got} |")
        sys.stdout.flush()


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=300)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=30.0)
    p.add_argument("--part", choices=("export", "live", "all"), default="all")
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    load = os.getloadavg()
    print(f"load average {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on {os.cpu_count()} cores\n")
    with tempfile.TemporaryDirectory() as d:
        if args.part in ("export", "all"):
            bench_export(args.frames, args.repeat, Path(d))
            print()
        if args.part in ("live", "all"):
            bench_live(args.seconds, args.rate, Path(d))
    return 0


if __name__ == "__main__":
    sys.exit(main())
