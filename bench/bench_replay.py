#!/usr/bin/env python3
"""Replay and trajectory-extraction speed (issue 6).

    python3 bench/bench_replay.py [--frames 1000] [--repeat 3]

Makes two recordings of the default scene (rendered 640x480 at 30 Hz, one tag; the gain is lowered to 0.05 so
that the runs are still moving when the frame budget ends): a 300-frame one for replay and an N-frame one (default
1,000) for
extraction. Then times, best and median of ``--repeat`` runs (best: the machine's speed with the least
interference from other processes; median: what a busy machine gives):

- ``vsp replay`` (the recorded law; a what-if with another law; a what-if written to a new MCAP), as frames per
  second and as a multiple of real time (30 Hz);
- the extraction of the N-frame recording: reading it into arrays (no image decoded), the CSV and poses files,
  and the figure.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable

from vsp.analysis import feature_table, load_recording, pose_table, write_csv
from vsp.analysis.plots import save_plot
from vsp.analysis.recording import ReadReport, RecordingHeader, iter_frames
from vsp.pipeline import run_scenario
from vsp.pipeline.loop import ServoLoop
from vsp.replay import replay
from vsp.scenario import load_scenario
from vsp.scenarios import resolve
from vsp.source.frame import Frame


def _record(path: Path, frames: int) -> None:
    s = load_scenario(resolve("default")).replace(name=f"bench{frames}", max_iterations=frames, gain=0.05)
    summary = run_scenario(s, path)
    if summary.iterations != frames:
        raise SystemExit(f"the bench recording ended after {summary.iterations} frames ({summary.status})")


class _Timing:
    """Wall-clock seconds of ``repeat`` calls: best and median, and the median CPU seconds (all threads)."""

    def __init__(self, fn: Callable[[], object], repeat: int) -> None:
        wall, cpu = [], []
        self.result: object = None
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            self.result = fn()
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        self.best, self.median, self.cpu = min(wall), statistics.median(wall), statistics.median(cpu)


def _cpu_budget(path: Path, repeat: int) -> tuple[float, float, float]:
    """Thread CPU ms per frame (best of ``repeat``, load-insensitive): reading a frame (image decoded), the
    pipeline's ``ServoLoop.process`` on it, and a whole single-threaded replay."""
    read, process, whole = [], [], []
    for _ in range(repeat):
        c0 = time.thread_time()
        frames = list(iter_frames(path, ReadReport(str(path), 0), header := RecordingHeader(), images=True))
        read.append((time.thread_time() - c0) / len(frames))
        loop = ServoLoop(load_scenario(resolve("default")).replace(**{
            k: header.scenario[k] for k in ("name", "max_iterations", "gain")}))  # type: ignore[index]
        c0 = time.thread_time()
        for fr in frames:
            loop.process(Frame(fr.index, fr.t, fr.image, fr.cMo_true))
        process.append((time.thread_time() - c0) / len(frames))
        c0 = time.thread_time()
        replay(path, prefetch=False)
        whole.append((time.thread_time() - c0) / len(frames))
    return min(read) * 1e3, min(process) * 1e3, min(whole) * 1e3


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000, help="frames of the extraction recording")
    parser.add_argument("--replay-frames", type=int, default=300, help="frames of the replay recording")
    parser.add_argument("--repeat", type=int, default=5, help="runs per row: best (speed column) and median")
    args = parser.parse_args(argv)
    rows: list[tuple[str, str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        rec_replay, rec_extract = d / "replay.mcap", d / "extract.mcap"
        _record(rec_replay, args.replay_frames)
        _record(rec_extract, args.frames)
        rate = 30.0
        n = args.replay_frames
        for label, overrides, out in (
            ("replay, recorded law (ibvs)", None, None),
            ("what-if --law hybrid", {"law": "hybrid", "depth": "homography"}, None),
            ("what-if --law pbvs --out NEW.mcap", {"law": "pbvs"}, d / "whatif.mcap"),
        ):
            tm = _Timing(lambda overrides=overrides, out=out: replay(rec_replay, overrides, out=out), args.repeat)
            note = "bit-identical" if getattr(tm.result, "identical", False) else "differs (what-if)"
            rows.append((label, f"{n / tm.best:.0f} frames/s = {n / tm.best / rate:.1f}x real time",
                         f"median {n / tm.median / rate:.1f}x; {tm.cpu / n * 1e3:.2f} CPU-ms/frame; {note}"))
        r_ms, p_ms, w_ms = _cpu_budget(rec_replay, args.repeat)
        rows.append(("CPU budget per frame (thread CPU time)",
                     f"{w_ms:.2f} ms = {1e3 / w_ms / rate:.1f}x real time on one core",
                     f"read + decode {r_ms:.2f} ms, ServoLoop.process {p_ms:.2f} ms, replay's own work "
                     f"{w_ms - r_ms - p_ms:.2f} ms (single thread, set-up included)"))
        size_mb = os.path.getsize(rec_extract) / 1e6
        tm = _Timing(lambda: load_recording(rec_extract), args.repeat)
        rec = tm.result
        rows.append((f"read {args.frames}-frame recording ({size_mb:.1f} MB)", f"{tm.best * 1e3:.0f} ms",
                     f"median {tm.median * 1e3:.0f} ms; arrays, no image decoded"))

        def csvs() -> None:
            r = load_recording(rec_extract)
            write_csv(feature_table(r), d / "points.csv")
            write_csv(pose_table(r), d / "poses.csv")

        tm = _Timing(csvs, args.repeat)
        rows.append((f"read + --csv + --poses ({args.frames} frames)", f"{tm.best * 1e3:.0f} ms",
                     f"median {tm.median * 1e3:.0f} ms"))
        tm = _Timing(lambda: save_plot(rec, d / "run.png"), args.repeat)  # type: ignore[arg-type]
        rows.append(("--plot (figure only)", f"{tm.best * 1e3:.0f} ms",
                     f"median {tm.median * 1e3:.0f} ms; matplotlib Agg, 1200x760 px"))
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"bench_replay: 640x480 mono8 at 30 Hz, best of {args.repeat}; {os.cpu_count()} CPU(s), load average "
          f"{load:.1f} at the end; python {sys.version.split()[0]}")
    print(f"| {'what':<{w[0]}} | {'speed':<{w[1]}} | {'notes':<{w[2]}} |")
    print(f"|{'-' * (w[0] + 2)}|{'-' * (w[1] + 2)}|{'-' * (w[2] + 2)}|")
    for r in rows:
        print(f"| {r[0]:<{w[0]}} | {r[1]:<{w[1]}} | {r[2]:<{w[2]}} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
