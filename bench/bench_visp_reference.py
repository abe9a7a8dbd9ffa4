"""vsp's batch loop with recording against ViSP's own C++ closed loop, the same servo side by side.

    python3 bench/bench_visp_reference.py [--pairs 3] [--iterations 600] [--supersample 2]

Builds bench/visp_reference_loop.cpp (bench/CMakeLists.txt, against the system's ViSP, into build/bench), writes
its texture (tag36h11 id 0 with a one-cell white margin, 1000 x 1000 px), then runs ``--pairs`` pairs: vsp in
batch with recording to MCAP (``run_scenario``: lock-step, the recorder in its own process), then the C++ loop, each for
the same 600 iterations of the same servo (640x480, f = 800 px, one 16 cm tag, IBVS with the current interaction
matrix, lambda 0.5, period 1/30 s, from 15 cm and 25 deg off). The ratio is loop iterations per second, vsp over
ViSP, per pair; the verdict uses the median of the pairs (target: at least 4x). Both sides time the loop only
(no start-up).

The machine must hold still for a pair to mean anything (a host that takes CPU time from the virtual machine slows
both sides, but not alike: vsp uses two CPUs, ViSP's loop one). So each pair brackets the vsp run between two runs
of the C++ loop: the ratio is vsp over their mean, and the pair is *steady* when the two ViSP runs agree within
``--steady`` (5 %). The verdict is the median of the steady pairs when there are at least three (the median of all
pairs is printed next to it); with fewer, the run is not judged (say so, and re-run on a quieter machine).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

from vsp.pipeline import run_scenario
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.synthetic import tag_bits

ROOT = Path(__file__).resolve().parent.parent
BUILD = ROOT / "build" / "bench"
TARGET_RATIO = 4.0


def reference_scenario(iterations: int) -> Scenario:
    """The servo the C++ loop runs, as a vsp scenario (the same poses, camera, tag, law and gain)."""
    base = load_scenario(resolve("default"))
    d = base.to_dict()
    camera = {**d["camera"], "width": 640, "height": 480, "px": 800.0, "py": 800.0, "u0": 319.5, "v0": 239.5,
              "rate_hz": 30.0}
    pose = {
        "initial": {"t": [0.07, -0.05, 0.62], "tu_deg": [12.0, -10.0, 20.0]},
        "desired": {"t": [0.0, 0.0, 0.5], "tu_deg": [0.0, 0.0, 0.0]},
    }
    # Never "converged": exactly `iterations` frames, as in C++. Once the camera is still the rendered frame stops
    # changing and the error is exactly 0 (375 frames in), so the features get 1e-6 px of noise: the error stays
    # above the 1e-9 px tolerance and vsp runs every iteration (the noise draw is vsp's cost, a few us a frame).
    return base.replace(
        name="visp-reference", law="ibvs", gain=0.5, interaction="current", depth="pose", camera=camera, pose=pose,
        max_iterations=iterations, tolerance_px=1e-9, errors={**d["errors"], "pixel_noise_std": 1e-6},
        tracker={**d["tracker"], "quad_decimate": 1.0, "threads": 1},
    )


def write_texture(path: Path) -> None:
    """tag36h11 id 0 (8 x 8 cells with its black border) and a one-cell white margin, 100 px a cell."""
    bits = tag_bits("tag36h11", 0)
    cells = np.pad(bits, 1, constant_values=255)
    image = np.kron(cells, np.ones((100, 100), np.uint8)).astype(np.uint8)
    cv2.imwrite(str(path), image)


def build() -> Path:
    exe = BUILD / "visp_reference_loop"
    subprocess.run(["cmake", "-S", str(ROOT / "bench"), "-B", str(BUILD), "-DCMAKE_BUILD_TYPE=Release"],
                   check=True, stdout=subprocess.DEVNULL)
    subprocess.run(["cmake", "--build", str(BUILD)], check=True, stdout=subprocess.DEVNULL)
    return exe


def run_visp(exe: Path, texture: Path, iterations: int) -> tuple[dict[str, float], str]:
    out = subprocess.run([str(exe), str(texture), str(iterations)], check=True, capture_output=True, text=True).stdout
    result = json.loads(out.split("result:", 1)[1])
    return result, out.split("result:", 1)[0].strip()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--pairs", type=int, default=3)
    p.add_argument("--iterations", type=int, default=600)
    p.add_argument("--supersample", type=int, default=2, help="vsp's renderer: samples per pixel and axis")
    p.add_argument("--steady", type=float, default=0.05,
                   help="a pair is steady when its two ViSP runs differ by at most this fraction (default 0.05)")
    args = p.parse_args(argv)
    exe = build()
    s = reference_scenario(args.iterations)
    rows = []
    settings = ""
    with tempfile.TemporaryDirectory(prefix="vsp-visp-ref-") as tmp:
        texture = Path(tmp) / "tag36h11_0_1000px.pgm"
        write_texture(texture)
        for k in range(args.pairs):
            before, settings = run_visp(exe, texture, args.iterations)
            summary = run_scenario(s, Path(tmp) / f"vsp_{k}.mcap", supersample=args.supersample)
            after, _ = run_visp(exe, texture, args.iterations)
            b0, b1 = before["iterations_per_s"], after["iterations_per_s"]
            visp_rate = 0.5 * (b0 + b1)
            steady = abs(b0 - b1) <= args.steady * visp_rate
            rows.append((summary.loop_rate_hz, visp_rate, b0, b1, steady, summary, after))
            print(f"  pair {k + 1}: vsp {summary.loop_rate_hz:.1f} it/s, ViSP {b0:.1f} / {b1:.1f} it/s"
                  f"{'' if steady else ' (not steady)'}", file=sys.stderr, flush=True)
    print(settings)
    print(f"vsp: run_scenario batch with recording to MCAP (the recorder in its own process), supersample "
          f"{args.supersample}, tracker decimate 1, depth from vpPose; {os.cpu_count()} CPUs, load average "
          f"{os.getloadavg()[0]:.2f} at the end")
    print("| pair | vsp it/s | vsp final error px | ViSP it/s before / after (render / detect / control ms) "
          "| ViSP final error px | steady | ratio |")
    print("|---|---|---|---|---|---|---|")
    for k, (a, b, b0, b1, steady, summary, visp) in enumerate(rows):
        print(f"| {k + 1} | {a:.1f} | {summary.final_error_px:.3f} | {b0:.1f} / {b1:.1f} ({visp['render_ms']:.2f} / "
              f"{visp['detect_ms']:.2f} / {visp['control_ms']:.3f}) | {visp['final_error_px']:.3f} "
              f"| {'yes' if steady else 'no'} | {a / b:.2f}x |")
    ratios = [a / b for a, b, *_ in rows]
    steady_ratios = [a / b for a, b, _, _, steady, *_ in rows if steady]
    everything = f"median of all {len(ratios)} pairs {statistics.median(ratios):.2f}x"
    if len(steady_ratios) >= 3:
        median = statistics.median(steady_ratios)
        print(f"median ratio of the {len(steady_ratios)} steady pairs {median:.2f}x (target >= {TARGET_RATIO:g}x): "
              f"{'met' if median >= TARGET_RATIO else 'NOT met'}; {everything}")
    else:
        print(f"not judged: {len(steady_ratios)} steady pair(s) of {len(rows)} (the machine did not hold still; "
              f"re-run when it does); {everything}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
