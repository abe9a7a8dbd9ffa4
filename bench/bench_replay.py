#!/usr/bin/env python3
"""Replay and trajectory-extraction speed (issue 6).

    python3 bench/bench_replay.py [--frames 1000] [--repeat 3]

Makes two recordings of the default scene (rendered 640x480 at 30 Hz, one tag; the gain is lowered to 0.05 so
that the runs are still moving when the frame budget ends): a 300-frame one for replay and an N-frame one (default 1,000) for
extraction. Then times, median of ``--repeat`` runs:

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
from vsp.pipeline import run_scenario
from vsp.replay import replay
from vsp.scenario import load_scenario
from vsp.scenarios import resolve


def _record(path: Path, frames: int) -> None:
    s = load_scenario(resolve("default")).replace(name=f"bench{frames}", max_iterations=frames, gain=0.05)
    summary = run_scenario(s, path)
    if summary.iterations != frames:
        raise SystemExit(f"the bench recording ended after {summary.iterations} frames ({summary.status})")


def _median_time(fn: Callable[[], object], repeat: int) -> tuple[float, object]:
    """Median wall-clock seconds of ``fn()`` and its last result (CPU seconds in ``_median_time.cpu``)."""
    times, cpu, last = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        last = fn()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    _median_time.cpu = statistics.median(cpu)  # type: ignore[attr-defined]
    return statistics.median(times), last


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1000, help="frames of the extraction recording")
    parser.add_argument("--replay-frames", type=int, default=300, help="frames of the replay recording")
    parser.add_argument("--repeat", type=int, default=3)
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
            t, r = _median_time(lambda: replay(rec_replay, overrides, out=out), args.repeat)
            assert r is not None
            note = "bit-identical" if getattr(r, "identical", False) else "differs (what-if)"
            cpu_ms = _median_time.cpu / n * 1e3  # type: ignore[attr-defined]
            rows.append((label, f"{n / t:.0f} frames/s = {n / t / rate:.1f}x real time",
                         f"{t * 1e3:.0f} ms wall, {cpu_ms:.2f} CPU-ms/frame, {note}"))
        size_mb = os.path.getsize(rec_extract) / 1e6
        t_load, rec = _median_time(lambda: load_recording(rec_extract), args.repeat)
        rows.append((f"read {args.frames}-frame recording ({size_mb:.1f} MB)", f"{t_load * 1e3:.0f} ms",
                     "arrays, no image decoded"))

        def csvs() -> None:
            r = load_recording(rec_extract)
            write_csv(feature_table(r), d / "points.csv")
            write_csv(pose_table(r), d / "poses.csv")

        t_csv, _ = _median_time(csvs, args.repeat)
        rows.append((f"read + --csv + --poses ({args.frames} frames)", f"{t_csv * 1e3:.0f} ms", "what --csv/--poses cost"))
        t_plot, _ = _median_time(lambda: save_plot(rec, d / "run.png"), args.repeat)  # type: ignore[arg-type]
        rows.append(("--plot (figure only)", f"{t_plot * 1e3:.0f} ms", "matplotlib Agg, 1200x760 px"))
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"bench_replay: 640x480 mono8 at 30 Hz, median of {args.repeat}; {os.cpu_count()} CPU(s), load average "
          f"{load:.1f} at the end; python {sys.version.split()[0]}")
    print(f"| {'what':<{w[0]}} | {'speed':<{w[1]}} | {'notes':<{w[2]}} |")
    print(f"|{'-' * (w[0] + 2)}|{'-' * (w[1] + 2)}|{'-' * (w[2] + 2)}|")
    for r in rows:
        print(f"| {r[0]:<{w[0]}} | {r[1]:<{w[1]}} | {r[2]:<{w[2]}} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
