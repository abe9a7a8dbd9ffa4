"""``vsp replay FILE.mcap [--json] [--out NEW.mcap] [--law ..] [--interaction ..] [--tracker K=V] [--errors K=V]``:
re-run tracker, features and law on a recording's frames and compare with the recorded commands."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vsp.analysis.recording import ReadReport
from vsp.cli.options import add_set_option, assignment
from vsp.control.registry import INTERACTIONS
from vsp.overrides import nest
from vsp.replay.replay import DEFAULT_TOLERANCE, ReplayResult, replay


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="re-run the pipeline on a recording's frames and compare with the recorded commands",
        description="Replay a recording open loop: every recorded frame goes through tracker -> features -> law "
        "again (the live loop's code), and each recomputed velocity is compared with the recorded one: within "
        "--tolerance of the run's largest |v| component (rounding), and bit for bit (reported separately). "
        "With what-if options (--law, --interaction, --depth, --gain, --tracker, --errors, --set) the same frames "
        "go through another configuration; --out writes the recorded messages and the replayed ones (/replay/*) "
        "to a new MCAP. Exit status: 0 when the replay matches within the tolerance (or a what-if ran) on a complete "
        "recording, 1 when a plain replay differs beyond it or the recording is truncated/corrupted, 2 on bad input.",
    )
    p.add_argument("recording", type=Path, help="the recording (MCAP) to replay")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--out", type=Path, default=None, metavar="NEW.mcap",
                   help="write the recorded messages plus the replayed features/error/command on /replay/*")
    p.add_argument("--force", action="store_true", help="replace the file at --out if it exists")
    p.add_argument("--tolerance", type=float, default=DEFAULT_TOLERANCE, metavar="REL",
                   help="commands match when every component is within REL times the run's largest recorded |v| "
                   f"component (default {DEFAULT_TOLERANCE:g}: rounding of another build; 0: bit for bit)")
    p.add_argument("--goal-image", type=Path, default=None, metavar="IMAGE",
                   help="desired image to teach the goal from (recordings of a camera or video source; default: "
                   "the rendered desired view, as simulated runs do)")
    p.add_argument("--law", default=None, help="what-if: another control law (e.g. ibvs, pbvs, hybrid)")
    p.add_argument("--interaction", default=None, choices=INTERACTIONS,
                   help="what-if: the interaction matrix the law inverts")
    p.add_argument("--depth", default=None, help="what-if: depth source (true, pose, homography, desired)")
    p.add_argument("--gain", type=float, default=None, help="what-if: the law's gain lambda")
    p.add_argument("--tracker", type=assignment, action="append", default=[], metavar="KEY=VALUE",
                   help="what-if: a [tracker] setting, e.g. quad_decimate=2 (repeatable)")
    p.add_argument("--errors", type=assignment, action="append", default=[], metavar="KEY=VALUE",
                   help="what-if: an [errors] setting of the controller, e.g. pixel_noise_std=0.5 (repeatable)")
    add_set_option(p, "what-if: any other replayable scenario key, dotted, e.g. safety.max_condition_number=1e4 "
                   "(repeatable; values are TOML)")
    p.add_argument("--live", nargs="?", const="127.0.0.1:8765", default=None, metavar="[HOST:]PORT",
                   help="instead of replaying: stream the recording to Foxglove at its own rate (a Foxglove "
                   "WebSocket server, default 127.0.0.1:8765); a what-if written with --out streams the same way")
    p.add_argument("--rate", type=float, default=1.0, metavar="R",
                   help="with --live: R times the recording's own speed (default 1)")
    p.set_defaults(func=_main)


def overrides_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """The nested override dict the options describe."""
    out: dict[str, Any] = {}
    for key in ("law", "interaction", "depth", "gain"):
        value = getattr(args, key)
        if value is not None:
            out[key] = value
    pairs = [(f"tracker.{k}", v) for k, v in args.tracker] + [(f"errors.{k}", v) for k, v in args.errors]
    out.update(nest(pairs + list(args.settings)))
    return out


def format_result(r: ReplayResult) -> str:
    """The readable report."""
    names = ("vx", "vy", "vz", "wx", "wy", "wz")
    kind = "what-if replay" if r.what_if else "replay"
    bound = f"{r.tolerance:g} x max |v| = {r.tolerance * r.velocity_scale:.3g}"
    lines = [f"{kind} of {r.recording} (law {r.law}): {r.frames_replayed} frames replayed, "
             f"{r.commands_compared} commands compared"]
    if r.what_if:
        lines.append(f"  overrides             {json.dumps(r.overrides)}")
    if r.commands_compared == 0:
        lines.append("  commands              none recorded to compare with")
    elif r.matches:
        lines.append(f"  commands              match the recorded ones (within {bound})")
    else:
        lines.append(f"  commands              differ beyond {bound}; first at frame {r.first_frame_beyond_tolerance}")
    if r.commands_compared:
        bits = ("identical" if r.identical else f"not identical; first difference at frame {r.first_differing_frame}")
        lines.append(f"  bit for bit           {bits}")
    if r.max_diff > 0:
        rel = f" = {r.max_diff_relative:.3g} x max |v|" if r.max_diff_relative is not None else ""
        where = f"{r.max_diff_component}, frame {r.max_diff_frame}"
        lines.append(f"  largest difference    {r.max_diff:.3g}{rel} ({where})")
    per_component = "  ".join(f"{n} {d:.3g}" for n, d in zip(names, r.max_abs_diff, strict=True))
    lines.append(f"  max |replayed - rec.| {per_component}")
    lines.append("  features              " + ("identical" if r.features_identical
                                                else f"differ; first at frame {r.first_features_differing_frame}"))
    if r.first_stop is not None:
        lines.append(f"  would stop            at frame {r.first_stop['frame']}: {r.first_stop['outcome']}"
                     + (f" ({r.first_stop['reason']})" if r.first_stop.get("reason") else ""))
    lines.append(f"  speed                 {r.frames_per_s:.0f} frames/s = {r.realtime_factor:.1f}x real time")
    if r.out:
        lines.append(f"  written               {r.out}")
    for note in r.notes:
        lines.append(f"  note: {note}")
    return "\n".join(lines)


def _goal_image(path: Path | None) -> Any:
    if path is None:
        return None
    import cv2

    if not path.is_file():
        raise FileNotFoundError(f"--goal-image {path}: no such file")
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f"--goal-image {path}: not an image OpenCV can read")
    return image


def _main(args: argparse.Namespace) -> int:
    if args.live is not None:
        return _stream(args)
    if not (args.tolerance >= 0.0 and args.tolerance < float("inf")):
        raise ValueError(f"--tolerance: must be a finite number >= 0, got {args.tolerance}")
    result = replay(args.recording, overrides_from_args(args), out=args.out, goal_image=_goal_image(args.goal_image),
                    tolerance=args.tolerance, force=args.force)
    if args.json:
        sys.stdout.write(result.to_json() + "\n")
    else:
        print(format_result(result))
    read = ReadReport.from_json(result.read)
    if not result.complete or not read.intact:
        print(f"vsp replay: {read.note()}", file=sys.stderr)
        return 1
    if not result.what_if and not result.matches:
        return 1
    return 0


def _stream(args: argparse.Namespace) -> int:
    """``--live``: stream the recording as it is (no replay)."""
    from vsp.live.replay import recording_channels, stream_recording
    from vsp.live.server import LiveServer, parse_address

    if overrides_from_args(args) or args.out is not None or args.goal_image is not None:
        raise ValueError("--live streams the recording as it is: write a what-if with --out first, then stream "
                         "that file with --live")
    if not (args.rate > 0 and args.rate < float("inf")):
        raise ValueError(f"--rate must be > 0, got {args.rate}")
    recording_channels(args.recording)  # refuse a damaged or non-vsp file before listening
    host, port = parse_address(args.live)
    with LiveServer(host, port) as server:
        print(f"vsp replay: streaming {args.recording} at {args.rate:g}x on {server.url}", file=sys.stderr,
              flush=True)
        result = stream_recording(args.recording, server, rate=args.rate)
    summary = {"recording": str(args.recording), "url": server.url, "rate": args.rate, "messages": result.counts,
               "span_s": result.span_s, "seconds": result.seconds}
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"streamed {sum(result.counts.values())} messages on {len(result.counts)} topics "
              f"({result.span_s:.2f} s of recording in {result.seconds:.2f} s)")
    return 0
