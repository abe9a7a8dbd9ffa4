"""``vsp check FILE.mcap [--json]``: validate a recording (exit 0 when valid, 1 when not)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vsp.recorder.validate import McapReport, describe, scan


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "check",
        help="validate a recording (CRCs, schemas, timestamps, counts)",
        description="Validate an MCAP recording without the mcap CLI: framing and footer (truncation), chunk, data "
        "and summary CRCs, every message decoded with its schema, log times monotonic and sequence numbers "
        "gap-free per topic, statistics and indexes against the data, and for vsp recordings one message per "
        "processed frame on every per-frame topic. Exit status 0: valid; 1: problems found (listed).",
    )
    p.add_argument("files", type=Path, nargs="+", metavar="FILE", help="MCAP recordings")
    p.add_argument("--json", action="store_true", help="print one JSON object per file (one per line)")
    p.set_defaults(func=_main)


def verdict(report: McapReport) -> str:
    """The one-line verdict, then one line per problem."""
    if report.ok:
        line = (
            f"{report.path}: OK: {report.messages} messages on {len(report.channels)} channels in {report.chunks} "
            f"chunks; CRCs, schemas ({report.decoded} messages decoded), timestamps and counts verified"
        )
        if report.recovered is not None:
            line += (f" (recovered from {report.recovered.get('from')}: "
                     f"{report.recovered.get('messages_lost')} messages lost, so frames are missing)")
        return line
    if not report.is_mcap:
        head = "NOT MCAP"
    elif report.corrupted:  # wrong bytes somewhere (the file may also end early): not just cut short
        head = "CORRUPTED"
    elif report.truncated:
        head = "TRUNCATED"
    else:
        head = "CORRUPTED" if any("CRC" in p or "corrupt" in p for p in report.problems) else "INVALID"
    lines = [f"{report.path}: {head}: {len(report.problems)} problem(s)"]
    lines += [f"  - {p}" for p in report.problems]
    return "\n".join(lines)


def _main(args: argparse.Namespace) -> int:
    failed = 0
    for path in args.files:
        report = scan(path, decode=True)
        failed += not report.ok
        if args.json:
            d = describe(report)
            d["verdict"] = "ok" if report.ok else "failed"
            json.dump(d, sys.stdout, default=str)
            sys.stdout.write("\n")
        else:
            print(verdict(report))
    return 1 if failed else 0
