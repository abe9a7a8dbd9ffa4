"""``vsp replay FILE.mcap [--json] [--out NEW.mcap] [--law ..] [--interaction ..] [--tracker K=V] [--errors K=V]``:
re-run tracker, features and law on a recording's frames and compare with the recorded commands."""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from pathlib import Path
from typing import Any

from vsp.analysis.recording import ReadReport
from vsp.control.registry import INTERACTIONS
from vsp.replay.replay import ReplayResult, replay


def _value(text: str) -> Any:
    """A TOML value (number, boolean, string, array); bare words are strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _assignment(text: str) -> tuple[str, Any]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    return key.strip(), _value(value.strip())


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="re-run the pipeline on a recording's frames and compare with the recorded commands",
        description="Replay a recording open loop: every recorded frame goes through tracker -> features -> law "
        "again (the live loop's code), and each recomputed velocity is compared bit for bit with the recorded one. "
        "With what-if options (--law, --interaction, --depth, --gain, --tracker, --errors, --set) the same frames "
        "go through another configuration; --out writes the recorded messages and the replayed ones (/replay/*) "
        "to a new MCAP. Exit status: 0 when the replay matches (or a what-if ran) on a complete recording, 1 when "
        "a plain replay differs or the recording is truncated/corrupted, 2 on bad input.",
    )
    p.add_argument("recording", type=Path, help="the recording (MCAP) to replay")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--out", type=Path, default=None, metavar="NEW.mcap",
                   help="write the recorded messages plus the replayed features/error/command on /replay/*")
    p.add_argument("--force", action="store_true", help="replace the file at --out if it exists")
    p.add_argument("--goal-image", type=Path, default=None, metavar="IMAGE",
                   help="desired image to teach the goal from (recordings of a camera or video source; default: "
                   "the rendered desired view, as simulated runs do)")
    p.add_argument("--law", default=None, help="what-if: another control law (e.g. ibvs, pbvs, hybrid)")
    p.add_argument("--interaction", default=None, choices=INTERACTIONS,
                   help="what-if: the interaction matrix the law inverts")
    p.add_argument("--depth", default=None, help="what-if: depth source (true, pose, homography, desired)")
    p.add_argument("--gain", type=float, default=None, help="what-if: the law's gain lambda")
    p.add_argument("--tracker", type=_assignment, action="append", default=[], metavar="KEY=VALUE",
                   help="what-if: a [tracker] setting, e.g. quad_decimate=2 (repeatable)")
    p.add_argument("--errors", type=_assignment, action="append", default=[], metavar="KEY=VALUE",
                   help="what-if: an [errors] setting of the controller, e.g. pixel_noise_std=0.5 (repeatable)")
    p.add_argument("--set", type=_assignment, action="append", default=[], metavar="KEY=VALUE", dest="settings",
                   help="what-if: any other replayable scenario key, dotted, e.g. safety.max_condition_number=1e4")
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
    for section, pairs in (("tracker", args.tracker), ("errors", args.errors)):
        for k, v in pairs:
            out.setdefault(section, {})[k] = v
    for k, v in args.settings:
        node = out
        parts = k.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = v
    return out


def format_result(r: ReplayResult) -> str:
    """The readable report."""
    names = ("vx", "vy", "vz", "wx", "wy", "wz")
    kind = "what-if replay" if r.what_if else "replay"
    lines = [f"{kind} of {r.recording} (law {r.law}): {r.frames_replayed} frames replayed, "
             f"{r.commands_compared} commands compared"]
    if r.what_if:
        lines.append(f"  overrides             {json.dumps(r.overrides)}")
    if r.identical:
        lines.append("  commands              identical to the recorded ones, bit for bit")
    else:
        lines.append(f"  commands              differ; first at frame {r.first_differing_frame}")
    lines.append("  max |replayed - rec.| " + "  ".join(f"{n} {d:.3g}" for n, d in zip(names, r.max_abs_diff,
                                                                                       strict=False)))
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
    result = replay(args.recording, overrides_from_args(args), out=args.out, goal_image=_goal_image(args.goal_image),
                    force=args.force)
    if args.json:
        json.dump(result.to_json(), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_result(result))
    read = ReadReport.from_json(result.read)
    if not result.complete or not read.intact:
        print(f"vsp replay: {read.note()}", file=sys.stderr)
        return 1
    if not result.what_if and not result.identical:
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
