#!/usr/bin/env python3
"""Regenerate the example recordings and their reference values.

    python3 recordings/regenerate.py            # every example
    python3 recordings/regenerate.py ibvs       # one of them

Each example NAME is ``vsp run recordings/NAME.toml --out recordings/NAME.mcap --force``. The reference values the tests
compare the extraction with (``recordings/reference.json``) are read here with the plain ``mcap`` library and
``json``, independently of :mod:`vsp.analysis`, so that a reader bug cannot hide in its own reference.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
EXAMPLES = ("ibvs", "hybrid", "planned")
REFERENCE = HERE / "reference.json"


def reference_values(path: Path) -> dict[str, Any]:
    """Values a correct reader must find in ``path``, read with the mcap library directly."""
    from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
    from mcap.reader import make_reader

    features: list[dict[str, Any]] = []
    commands: list[dict[str, Any]] = []
    cMo_t: list[list[float]] = []
    summary: dict[str, Any] = {}
    planned: list[dict[str, Any]] = []
    images = 0
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            topic = channel.topic
            if topic == "/vsp/features":
                features.append(json.loads(message.data))
            elif topic == "/vsp/command":
                commands.append(json.loads(message.data))
            elif topic == "/vsp/summary":
                summary = json.loads(message.data)
            elif topic == "/tf/target":
                tr = FrameTransform.FromString(message.data).translation
                cMo_t.append([tr.x, tr.y, tr.z])
            elif topic == "/camera/image":
                images += 1
            elif topic == "/vsp/tracking":
                planned.append(json.loads(message.data))
    velocities = [c["velocity"] for c in commands]
    return {
        "file": path.name,
        "size": path.stat().st_size,
        "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        "frames": len(features),
        "images": images,
        "status": summary.get("status"),
        "iterations": summary.get("iterations"),
        "csv_rows": sum(len(f["indices"]) for f in features),
        "first_frame": features[0]["frame"],
        "last_frame": features[-1]["frame"],
        "first_uv": features[0]["uv"],
        "last_uv": features[-1]["uv"],
        "uv_star": features[0]["uv_star"],
        "first_velocity": velocities[0],
        "last_velocity": velocities[-1],
        "sum_abs_velocity": [sum(abs(v[j]) for v in velocities) for j in range(6)],
        "first_cMo_t": cMo_t[0],
        "last_cMo_t": cMo_t[-1],
        "has_plan": bool(planned),
        "first_uv_plan": planned[0]["uv_planned"] if planned else None,
        "last_uv_plan": planned[-1]["uv_planned"] if planned else None,
    }


def regenerate(name: str) -> dict[str, Any]:
    from vsp.cli import main

    scenario = HERE / f"{name}.toml"
    out = HERE / f"{name}.mcap"
    with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):  # the run's JSON summary
        code = main(["run", str(scenario), "--out", str(out), "--json", "--force"])  # it regenerates its own files
    if code not in (0, 1):
        raise SystemExit(f"vsp run {scenario} failed (exit {code})")
    return reference_values(out)


def main_(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", default=[], metavar="NAME",
                        help=f"examples to regenerate (default: all of {', '.join(EXAMPLES)})")
    args = parser.parse_args(argv)
    names = args.names or list(EXAMPLES)
    unknown = sorted(set(names) - set(EXAMPLES))
    if unknown:
        parser.error(f"unknown example(s) {', '.join(unknown)}; known: {', '.join(EXAMPLES)}")
    reference = json.loads(REFERENCE.read_text()) if REFERENCE.exists() else {}
    for name in names:
        if not (HERE / f"{name}.toml").exists():
            print(f"skip {name}: no {name}.toml", file=sys.stderr)
            continue
        ref = regenerate(name)
        reference[name] = ref
        print(f"{name}: {ref['frames']} frames, {ref['status']}, {ref['size'] / 1e6:.2f} MB", file=sys.stderr)
    REFERENCE.write_text(json.dumps(reference, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main_())
