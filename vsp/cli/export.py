"""``vsp export ros2 IN.mcap OUT.mcap`` and ``vsp export video IN.mcap OUT.mp4 [--fps F]``: a recording for other
tools (a ROS 2 bag; an annotated video). Bad input or output: one line, exit 2, no file created or changed."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export a recording: a ROS 2 bag (MCAP) or an annotated video",
        description="Export a vsp recording for other tools. Both exports read the whole recording and refuse a "
        "damaged or non-vsp file; the output appears only when the export succeeded, and an existing output is "
        "refused unless --force.",
    )
    kinds = p.add_subparsers(dest="kind", metavar="KIND")
    kinds.required = True

    ros2 = kinds.add_parser(
        "ros2", help="a ROS 2 bag (MCAP, ros2 profile), for ros2 bag play and ROS tools",
        description="Write the recording as a ROS 2 MCAP bag: sensor_msgs/Image (mono8), sensor_msgs/CameraInfo, "
        "tf2_msgs/TFMessage on /tf, geometry_msgs/TwistStamped on /vsp/velocity, and every vsp JSON topic as "
        "std_msgs/String; header stamps are the frame times (docs/export.md).",
    )
    ros2.add_argument("recording", type=Path, help="the vsp recording (MCAP)")
    ros2.add_argument("out", type=Path, help="the ROS 2 bag to write (MCAP)")
    ros2.set_defaults(func=_ros2)

    video = kinds.add_parser(
        "video", help="an annotated video (features, desired features, trajectories, text overlay)",
        description="Write the camera images with the detected corners, the desired features, the image "
        "trajectories so far, the planned paths (law planned) and a text overlay, one video frame per recorded "
        "frame (.mp4: MPEG-4, .avi: Motion JPEG).",
    )
    video.add_argument("recording", type=Path, help="the vsp recording (MCAP)")
    video.add_argument("out", type=Path, help="the video to write (.mp4 or .avi)")
    video.add_argument("--fps", type=float, default=None, help="frames per second (default: the recording's rate)")
    video.set_defaults(func=_video)

    for q in (ros2, video):
        q.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
        q.add_argument("--json", action="store_true", help="print exactly one JSON object (what was written)")


def _print(args: argparse.Namespace, data: dict[str, object], text: str) -> None:
    if args.json:
        json.dump(data, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(text)


def _ros2(args: argparse.Namespace) -> int:
    from vsp.export.ros2 import export_ros2

    r = export_ros2(args.recording, args.out, force=args.force)
    total = sum(r.counts.values())
    _print(args, r.to_json(), f"wrote {args.out}: ROS 2 bag, {r.frames} frames, {total} messages on "
           f"{len(r.counts)} topics ({r.frames_per_s:.0f} frames/s)")
    return 0


def _video(args: argparse.Namespace) -> int:
    from vsp.export.video import export_video

    r = export_video(args.recording, args.out, fps=args.fps, force=args.force)
    _print(args, r.to_json(), f"wrote {args.out}: {r.frames} frames, {r.size[0]}x{r.size[1]} at {r.fps:g} fps "
           f"({r.codec}; {r.frames_per_s:.0f} frames/s)")
    return 0
