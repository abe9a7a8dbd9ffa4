"""Long runs stay flat: a 30-minute run at 60 Hz keeps its memory bounded and its loop rate steady (optional soak).

Not part of ``make test`` (marker ``long``, deselected by the default ``-m "not long"``). Run it with

    python3 -m pytest -q -m long tests/test_long_run.py -s                      # 30 minutes
    VSP_LONG_RUN_S=300 python3 -m pytest -q -m long tests/test_long_run.py -s   # 5 minutes

The run is the full pipeline in real time: the synthetic camera paced by the wall clock at 60 Hz (640x480,
supersample 2), the AprilTag tracker, IBVS with 1 px of feature noise (it never converges, it keeps servoing around
the goal), the recording thread writing every message to an MCAP stream that discards the bytes (so the disk does not
fill up; the writer's queue and serialisation are exercised as in a real run). The process's resident memory is
sampled every second and the loop rate counted in 10-second windows; the measurements are printed (``-s``) and
reported in docs/reliability.md.
"""

from __future__ import annotations

import io
import os
import threading
import time
from typing import Any

import numpy as np
import pytest

from vsp.pipeline.loop import ServoLoop
from vsp.recorder import Recorder
from vsp.scenarios import resolve

pytestmark = pytest.mark.long

DURATION_S = float(os.environ.get("VSP_LONG_RUN_S", "1800"))
RATE_HZ = 60.0
WARM_UP_S = 30.0
WINDOW_S = 10.0


class DiscardingSink(io.RawIOBase):
    """A binary stream that counts the bytes written to it and keeps none."""

    def __init__(self) -> None:
        self.written = 0

    def writable(self) -> bool:
        return True

    def write(self, b: Any) -> int:
        n = len(memoryview(b))
        self.written += n
        return n

    def tell(self) -> int:
        return self.written


def rss_mb() -> float:
    """Resident set size of this process (MB), from /proc/self/statm."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def test_a_long_real_time_run_keeps_memory_bounded_and_the_rate_steady():
    text = resolve("default").read_text()
    text = text.replace("max_iterations = 600", "max_iterations = 100000000").replace("rate_hz = 30.0",
                                                                                      "rate_hz = 60.0")
    text = text.replace("tolerance_px = 0.02", "tolerance_px = 0.000001")
    from vsp.scenario import loads_scenario

    scenario = loads_scenario(text + "\n[errors]\npixel_noise_std = 1.0\n")
    sink = DiscardingSink()
    recorder = Recorder(sink)
    loop = ServoLoop(scenario, recorder, realtime=True, max_duration_s=DURATION_S, supersample=2)

    frame_times: list[float] = []
    process = loop.process

    def timed(frame):  # type: ignore[no-untyped-def]
        frame_times.append(time.perf_counter())
        return process(frame)

    loop.process = timed  # type: ignore[method-assign]
    samples: list[tuple[float, float]] = []
    done = threading.Event()

    def sample() -> None:
        t0 = time.perf_counter()
        while not done.wait(1.0):
            samples.append((time.perf_counter() - t0, rss_mb()))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        summary = loop.run()
    finally:
        done.set()
        sampler.join()
        recorder.close()

    t = np.asarray(frame_times) - frame_times[0]
    edges = np.arange(0.0, t[-1], WINDOW_S)
    rates = np.histogram(t, bins=np.append(edges, edges[-1] + WINDOW_S))[0][:-1] / WINDOW_S  # full windows
    st = np.asarray(samples)
    after_warm_up = st[st[:, 0] >= WARM_UP_S]
    growth_mb = float(after_warm_up[-1, 1] - after_warm_up[0, 1])
    # Linear trend of the memory after the warm-up (MB per minute): flat means bounded.
    slope_mb_per_min = float(np.polyfit(after_warm_up[:, 0] / 60.0, after_warm_up[:, 1], 1)[0])
    report = {
        "duration_s": round(float(t[-1]), 1),
        "status": summary.status,
        "frames": summary.frames,
        "frames_captured": summary.frames_captured,
        "dropped_frames": summary.dropped_frames,
        "achieved_rate_hz": round(summary.achieved_rate_hz, 2),
        "window_rate_hz min/median/max": [round(float(x), 1) for x in (rates.min(), np.median(rates), rates.max())],
        "window_rate_hz median first/last third": [round(float(np.median(r)), 2) for r in
                                                   (rates[: max(1, len(rates) // 3)], rates[-max(1,
                                                                                                 len(rates) // 3):])],
        "windows below 95% of 60 Hz": int(np.sum(rates < 0.95 * RATE_HZ)),
        "windows": len(rates),
        "latency_ms": summary.latency_ms,
        "rss_mb start/after warm-up/end/max": [round(x, 1) for x in (st[0, 1], after_warm_up[0, 1], st[-1, 1],
                                                                     st[:, 1].max())],
        "rss_growth_after_warm_up_mb": round(growth_mb, 1),
        "rss_trend_mb_per_min": round(slope_mb_per_min, 3),
        "recorded_mb": round(sink.written / 1e6, 1),
        "recorder": {k: summary.recorder.get(k) for k in ("max_queue_frames", "max_lag_ms", "blocked_count",
                                                           "fell_behind")} if summary.recorder else None,
        "load_average": os.getloadavg(),
    }
    print("\nlong run:", report)
    assert summary.status == "max_duration"
    assert summary.frames_captured >= 0.99 * DURATION_S * RATE_HZ and summary.frames >= 0.8 * summary.frames_captured
    # Memory: what a run keeps per frame by design is the MCAP chunk index (the file's summary, ~200 B/frame at 3
    # rendered frames per chunk) and the loop's timing arrays (56 B/frame), ~0.9 MB per minute at 60 Hz (measured
    # with tracemalloc: 246 B/frame). Bound: 2.5 MB/min of trend after the warm-up, 80 MB in all (30 min).
    assert slope_mb_per_min < 2.5 and growth_mb < 80.0, report
    # Rate: steady, i.e. the last third of the 10-s windows as fast as the first third (within 2 %), and no window
    # under half the rate. (The absolute rate depends on the machine: sleeps overshooting on a shared VM drop frames
    # at every rate, see docs/performance.md; it is reported, not asserted.)
    third = max(1, len(rates) // 3)
    assert abs(np.median(rates[-third:]) - np.median(rates[:third])) < 0.02 * RATE_HZ, report
    assert rates.min() > 0.5 * RATE_HZ, report
