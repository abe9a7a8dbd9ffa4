"""``vsp trajectories FILE.mcap [--csv OUT.csv] [--poses OUT.csv] [--plot OUT.png] [--json]``: image-plane
trajectories, camera poses and the run's figure, extracted from a recording."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from vsp.analysis.recording import SOURCE_TOPICS, Recording, load_recording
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


def _replay_title(rec: Recording) -> str:
    """The figure title of a what-if replay's side: the replayed law and changes, not the recorded run's."""
    sc = rec.scenario or {}
    meta = rec.header.metadata.get("replay", {})
    status = (rec.header.summary or {}).get("status", "no summary")
    changes = meta.get("overrides", "")
    what = f" ({changes})" if changes and changes != "{}" else ""
    of = meta.get("replay_of", "")
    return (f"{sc.get('name', rec.path.stem)}: what-if replay{' of ' + Path(of).name if of else ''}, law "
            f"{sc.get('law', '?')}{what}, {rec.n_frames} frames, {status}")


def point_table(rec: Recording) -> str:
    """One line per target point: frames measured, first and last measured pixel, desired pixel, last error."""
    lines = [f"  {'tag':>4} {'corner':>6} {'frames':>6}  {'first (u, v) px':>18}  {'last (u, v) px':>18}  "
             f"{'desired (u, v) px':>18}  {'last |s - s*| px':>16}"]

    def uv(x: np.ndarray) -> str:
        return f"({x[0]:7.2f}, {x[1]:7.2f})" if np.all(np.isfinite(x)) else f"{'-':>18}"

    seen = rec.seen
    for j in range(rec.n_points):
        rows = np.flatnonzero(seen[:, j])
        first = rec.uv[rows[0], j] if len(rows) else np.full(2, np.nan)
        last = rec.uv[rows[-1], j] if len(rows) else np.full(2, np.nan)
        star = rec.uv_star[rows[-1], j] if len(rows) else np.full(2, np.nan)
        err = float(np.max(np.abs(last - star))) if len(rows) else float("nan")
        lines.append(f"  {rec.point_tag_id[j]:>4} {rec.point_corner[j]:>6} {len(rows):>6}  {uv(first)}  {uv(last)}  "
                     f"{uv(star)}  {err:16.3f}")
    return "\n".join(lines)


_HINT = ("every frame: --csv OUT.csv (points), --poses OUT.csv (camera and target poses, velocities), "
         "--plot OUT.png (the run's figure)")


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

        w, h = save_plot(rec, args.plot, title=_replay_title(rec) if args.source == "replay" else None)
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
        if not any(key in out for key in ("csv", "poses", "plot")):
            if rec.n_frames:
                print(point_table(rec))
            print(f"  {_HINT}")
    if not rec.report.intact:
        print(f"vsp trajectories: {rec.report.note()}", file=sys.stderr)
        return 1
    return 0
