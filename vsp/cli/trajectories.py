"""``vsp trajectories FILE.mcap [--csv OUT.csv] [--poses OUT.csv] [--plot OUT.png] [--json]``: image-plane
trajectories, camera poses and the run's figure, extracted from a recording."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vsp.analysis.recording import SOURCE_TOPICS, load_recording
from vsp.analysis.trajectories import feature_table, pose_table, write_csv


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "trajectories",
        help="extract image-plane trajectories, poses and figures from a recording",
        description="Read a vsp recording (MCAP) and write the feature points' image-plane trajectories (--csv), "
        "the camera poses and velocities (--poses) and the run's figure (--plot). A truncated or corrupted "
        "recording gives what could be read, says where reading stopped, and exits 1.",
    )
    p.add_argument("recording", type=Path, help="the recording (MCAP) to read")
    p.add_argument("--csv", type=Path, default=None, metavar="OUT.csv",
                   help="one row per frame and point: t, frame, tag_id, corner, u, v, u_star, v_star "
                   "(+ u_plan, v_plan when the run was planned)")
    p.add_argument("--poses", type=Path, default=None, metavar="OUT.csv",
                   help="one row per frame: camera pose wMc and target pose cMo (t, theta-u) and the velocity sent")
    p.add_argument("--plot", type=Path, default=None, metavar="OUT.png",
                   help="image-plane paths, feature error and the six velocity components against the iteration")
    p.add_argument("--source", choices=sorted(SOURCE_TOPICS), default="recorded",
                   help="'recorded' (default): what the run recorded; 'replay': what `vsp replay --out` added")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    rec = load_recording(args.recording, source=args.source)
    out: dict[str, Any] = {
        "recording": str(args.recording),
        "frames": rec.n_frames,
        "points": rec.n_points,
        "complete": rec.report.complete,
        "read": rec.report.to_json(),
    }
    if args.csv is not None:
        out["csv"] = {"path": str(args.csv), "rows": write_csv(feature_table(rec), args.csv)}
    if args.poses is not None:
        out["poses"] = {"path": str(args.poses), "rows": write_csv(pose_table(rec), args.poses)}
    if args.plot is not None:
        from vsp.analysis.plots import save_plot  # matplotlib only when a figure is asked for

        w, h = save_plot(rec, args.plot)
        out["plot"] = {"path": str(args.plot), "width": w, "height": h}
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(rec.report.describe())
        for key in ("csv", "poses"):
            if key in out:
                print(f"  {key:6s} {out[key]['path']} ({out[key]['rows']} rows)")
        if "plot" in out:
            print(f"  plot   {out['plot']['path']} ({out['plot']['width']}x{out['plot']['height']} px)")
    if not rec.report.intact:
        print(f"vsp trajectories: {rec.report.note()}", file=sys.stderr)
        return 1
    return 0
