"""``vsp run SCENARIO [--out FILE.mcap] [--json] [--realtime] [--video F | --images D | --camera DEV]``: run a
scenario on the simulated camera and robot, or on frames from a file, a folder or a live camera.

SIGINT (Ctrl-C) or SIGTERM during the run stops the loop before its next frame: the robot is stopped, the
recording is finished (a valid MCAP file with every frame processed so far), the summary (status
``"interrupted"``) is printed, and the exit code is 128 + the signal number (130, 143). A second signal while
stopping interrupts at once (the recording is still closed).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING

from vsp.cli.options import add_set_option
from vsp.cli.status import StatusLine, run_status
from vsp.ipc.placement import PLACEMENTS
from vsp.overrides import nest, override_scenario
from vsp.pipeline.loop import RunSummary, SetupError, StopRequest, TargetLost
from vsp.pipeline.processes import run_in_processes
from vsp.pipeline.run import run_scenario
from vsp.recorder.output import check_output, default_output
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.base import FrameClock, FrameSource
from vsp.source.camera import CameraSource
from vsp.source.video import ImageFolderSource, VideoFileSource

if TYPE_CHECKING:
    from vsp.live.server import LiveServer


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run a scenario and record it",
        description="Run a scenario (a TOML file, or a built-in name such as 'default') on the simulated camera "
        "and robot; every frame and every command is recorded to MCAP.",
    )
    p.add_argument("scenario", help="scenario file (TOML) or built-in scenario name")
    p.add_argument(
        "--out", type=Path, default=None, help="recording to write (default: out/<scenario name>.mcap)"
    )
    p.add_argument(
        "--force", action="store_true",
        help="replace the recording at --out if it exists (it stays intact until the new one has its first frame)",
    )
    p.add_argument("--json", action="store_true", help="print exactly one JSON object (the summary) on stdout")
    add_set_option(p, "change a scenario key, dotted, e.g. gain=1.2, camera.rate_hz=60, "
                   "errors.intrinsics_factor=[1.1,0.9,1,1] (repeatable; values are TOML; validated like the file)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="pace the synthetic camera (or a video/image folder) by the wall clock at camera.rate_hz, newest frame "
        "wins, dropped frames counted; the simulated world and the recorder run in their own processes "
        "(default: batch, every frame, as fast as possible, deterministic)",
    )
    frames = p.add_mutually_exclusive_group()
    frames.add_argument(
        "--video", type=Path, metavar="FILE",
        help="take the frames from a video file instead of the synthetic camera (no robot moves: the commands are "
        "computed and recorded)",
    )
    frames.add_argument("--images", type=Path, metavar="DIR", help="take the frames from an image folder (sorted)")
    frames.add_argument(
        "--camera", metavar="DEVICE", help="take the frames from a live camera (cv2.VideoCapture index or URL)"
    )
    p.add_argument(
        "--max-duration", type=float, metavar="SECONDS", default=None, help="stop the run after this many seconds"
    )
    p.add_argument(
        "--placement", choices=PLACEMENTS, default="off",
        help="with --realtime: where the processes run; off (default): the scheduler decides; pin: the controller's "
        "loop on one CPU, the recorder on the others at a lower priority; auto: pin when other programs leave the "
        "machine free (docs/realtime.md)",
    )
    p.add_argument(
        "--live", nargs="?", const="127.0.0.1:8765", default=None, metavar="[HOST:]PORT",
        help="stream every recorded message to Foxglove while the run goes (a Foxglove WebSocket server; default "
        "127.0.0.1:8765; open ws://HOST:PORT in the Foxglove app with docs/foxglove-layout.json)",
    )
    p.set_defaults(func=_main)


def _frame_source(args: argparse.Namespace, scenario: Scenario) -> FrameSource | None:
    """The frame source the options name (None: the simulated camera of the scenario)."""
    size = (scenario.camera.width, scenario.camera.height)
    clock = FrameClock(scenario.camera.rate_hz, realtime=args.realtime)
    if args.video is not None:
        return VideoFileSource(args.video, rate_hz=scenario.camera.rate_hz, clock=clock, size=size)
    if args.images is not None:
        return ImageFolderSource(args.images, rate_hz=scenario.camera.rate_hz, clock=clock, size=size)
    if args.camera is not None:
        return CameraSource(args.camera, rate_hz=scenario.camera.rate_hz, size=size)
    return None


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


def _length(x: float) -> str:
    """A length in mm below a metre, in m above."""
    return f"{x * 1e3:.3f} mm" if abs(x) < 1.0 else f"{x:.3f} m"


def format_summary(s: RunSummary) -> str:
    """The readable summary ``vsp run`` prints. A line whose values are all unknown (a video, folder or camera
    source has no ground truth) is left out; a paced run says how it kept real time."""

    def f(x: float | None, unit: str, digits: int = 3) -> str:
        return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f} {unit}"

    lines = [
        f"scenario {s.scenario!r} law {s.law}: {s.status} after {s.iterations} iterations"
        + (f" ({s.reason})" if s.reason else ""),
        f"  final image error     {f(s.final_error_px, 'px')}",
    ]
    if _finite(s.final_translation_error_m) or _finite(s.final_rotation_error_deg):
        t_err = _length(s.final_translation_error_m) if _finite(s.final_translation_error_m) else "n/a"
        lines.append(f"  final pose error      {t_err}, {f(s.final_rotation_error_deg, 'deg')}")
    if _finite(s.min_border_margin_px):
        lines.append(f"  min border margin     {f(s.min_border_margin_px, 'px', digits=1)}")
    if _finite(s.camera_path_length_m):
        lines.append(f"  camera path length    {_length(s.camera_path_length_m)}")
    if _finite(s.min_target_distance_m) or _finite(s.max_target_distance_m):
        lines.append(f"  target distance       {f(s.min_target_distance_m, 'm')} .. {f(s.max_target_distance_m, 'm')}")
    if s.lost_frames:
        lines.append(f"  target lost           {s.lost_frames} frames (zero velocity sent)")
    if s.realtime:
        lines.append(f"  real time             {f(s.achieved_rate_hz, 'Hz', digits=1)} achieved of "
                     f"{f(s.target_rate_hz, 'Hz', digits=1)}; {s.dropped_frames} of {s.frames_captured} frames "
                     "dropped")
        lat = s.latency_ms
        p50, p99, worst = (f(lat.get(k), "ms", 1) for k in ("p50", "p99", "max"))
        lines.append(f"  latency               p50 {p50}, p99 {p99}, max {worst} (frame capture to command)")
    else:
        lines.append(f"  loop rate             {f(s.loop_rate_hz, 'Hz', digits=1)} (batch: as fast as it goes)")
    lines.append(f"  recording             {s.recording}")
    return "\n".join(lines)


_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: The live view's sink factory in the recorder process of a real-time run.
LIVE_SINK = "vsp.live.server:recorder_process_sink"


@contextlib.contextmanager
def stop_on_signals(stop: StopRequest) -> Iterator[dict[str, int]]:
    """While inside, SIGINT and SIGTERM ask ``stop`` to end the run (the first one) or raise KeyboardInterrupt (a
    second one). Yields a dict whose ``"signal"`` entry is the number of the first signal received. Outside the main
    thread (where Python cannot handle signals) nothing is installed."""
    received: dict[str, int] = {}
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handler(signum: int, frame: FrameType | None) -> None:
        if "signal" in received:
            raise KeyboardInterrupt
        received["signal"] = signum
        stop.request(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in _STOP_SIGNALS}
    try:
        yield received
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def _main(args: argparse.Namespace) -> int:
    path = resolve(args.scenario)
    scenario = override_scenario(load_scenario(path), nest(args.settings), f"{path} with --set")
    out = args.out if args.out is not None else default_output(scenario.name)
    check_output(out, force=args.force)  # refused now, before any work: nothing is created or changed
    if args.max_duration is not None and not args.max_duration > 0:
        raise ValueError(f"--max-duration must be > 0 s, got {args.max_duration}")
    live = _start_live(args.live)
    if live is not None and args.realtime:
        # Real time: the server runs in the recorder process, on the port just checked (and printed).
        from vsp.live.server import ADDRESS_ENV

        os.environ[ADDRESS_ENV] = f"{live.host}:{live.port}"
        live.close()
        live = None
    try:
        return _run(args, path, scenario, out, live)
    finally:
        if live is not None:
            live.close()


def _start_live(address: str | None) -> LiveServer | None:
    if address is None:
        return None
    from vsp.live.server import start_for_run

    live = start_for_run(address)
    print(f"vsp run: live view at {live.url} (Foxglove: Open connection, Foxglove WebSocket)", file=sys.stderr,
          flush=True)
    return live


def _run(args: argparse.Namespace, path: Path, scenario: Scenario, out: Path, live: LiveServer | None) -> int:
    source = _frame_source(args, scenario)
    stop = StopRequest()
    line = StatusLine(sys.stderr, enabled=not args.quiet)
    verbose = bool(args.verbose)
    try:
        with stop_on_signals(stop) as received, line:
            try:
                # Real time: the simulated world (or the given frame source) and the recorder in their own
                # processes (docs/realtime.md), the live view streaming from the recorder process at the address
                # checked and printed in _main; batch: one process, deterministic (the faster here).
                progress = (lambda p: line.update(run_status(p, verbose))) if line.enabled else None
                if args.realtime:
                    summary = run_in_processes(
                        scenario, out, realtime=True, stop_request=stop, source=source,
                        max_duration_s=args.max_duration, sinks=(LIVE_SINK,) if args.live is not None else (),
                        force=args.force, progress=progress, placement=args.placement,
                    )
                else:
                    summary = run_scenario(
                        scenario, out, realtime=False, stop_request=stop, source=source,
                        max_duration_s=args.max_duration, sink=live, force=args.force, progress=progress,
                    )
            except TargetLost as e:  # the scenario's desired pose shows too little to teach the goal from
                raise TargetLost(f"{path}: pose.desired: {e}") from None
            except SetupError as e:  # a law or a stage refused the scenario's settings
                raise SetupError(f"{path}: {e}") from None
    finally:
        if source is not None:
            source.close()
    if args.json:
        sys.stdout.write(summary.to_json() + "\n")
    else:
        print(format_summary(summary))
    sys.stdout.flush()
    if summary.status == "interrupted":
        return 128 + received.get("signal", signal.SIGINT)
    return 0 if summary.status == "converged" else 1
