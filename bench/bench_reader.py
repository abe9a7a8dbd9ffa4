#!/usr/bin/env python3
"""Reading speed of the one MCAP record reader (issue 14 item 5, issue 16).

    python3 bench/bench_reader.py [--repeat 7] [FILE.mcap ...]

For each recording (default: ``recordings/*.mcap``), best and median of ``--repeat`` runs of: every message through
:class:`vsp.recorder.reader.McapReader`; the same file with 16 bytes zeroed in its middle (one damaged chunk,
reading resumes after it); ``vsp check``'s validation (every message decoded with its schema); and
``load_recording`` (the arrays of ``vsp trajectories``). Prints a table (times in ms).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from vsp.analysis.recording import load_recording
from vsp.recorder.reader import McapReader
from vsp.recorder.validate import scan

ROOT = Path(__file__).resolve().parent.parent


def _messages(path: Path) -> int:
    with McapReader(path) as reader:
        return sum(1 for _ in reader.messages())


def _time(fn: Callable[[], object], repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    files = args.files or sorted((ROOT / "recordings").glob("*.mcap"))
    print(f"{'file':<16} {'MB':>6} {'messages':>8}  {'read':>13}  {'read damaged':>13}  {'check':>13}  {'arrays':>13}")
    with tempfile.TemporaryDirectory() as d:
        for path in files:
            data = bytearray(path.read_bytes())
            m = len(data) // 2
            data[m : m + 16] = bytes(16)
            damaged = Path(d) / path.name
            damaged.write_bytes(bytes(data))
            cells = [
                _time(lambda p=path: _messages(p), args.repeat),
                _time(lambda p=damaged: _messages(p), args.repeat),
                _time(lambda p=path: scan(p), args.repeat),
                _time(lambda p=path: load_recording(p), args.repeat),
            ]
            row = "  ".join(f"{best:6.1f}/{med:6.1f}" for best, med in cells)
            print(f"{path.name:<16} {len(data) / 1e6:6.2f} {_messages(path):8d}  {row}")
    print("(best/median ms)")


if __name__ == "__main__":
    main()
