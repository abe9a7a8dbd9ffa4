"""``vsp recover IN.mcap OUT.mcap [--force] [--json]``: copy everything intact of a damaged recording into a new,
valid and indexed MCAP file (as ``mcap recover`` does), and say what was lost."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from vsp.analysis.recording import RawMessage
from vsp.recorder.mcap_recorder import Recorder
from vsp.recorder.output import check_output
from vsp.recorder.reader import McapReader
from vsp.recorder.validate import RECOVERED


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "recover",
        help="copy the intact part of a damaged recording into a new, valid MCAP file",
        description="Read a recording past any damage (every intact chunk; the summary's chunk index where it is "
        "valid, else a scan to the next valid chunk) and write every message read, with its channel, schema, "
        "stamps and sequence number, and the metadata, into a new indexed MCAP file; then say what was lost. Exit "
        "status: 0 when nothing was lost, 1 when the input was damaged (OUT holds what was intact), 2 on bad input.",
    )
    p.add_argument("recording", type=Path, help="the (damaged) MCAP recording")
    p.add_argument("out", type=Path, help="the new MCAP file to write")
    p.add_argument("--force", action="store_true", help="replace OUT if it exists")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.set_defaults(func=_main)


def recover(src: Path, out: Path, force: bool = False) -> dict[str, Any]:
    """Copy the intact messages of ``src`` into ``out``; what was read and lost, as plain data."""
    if src.resolve() == out.resolve():
        raise ValueError(f"{out}: the output must be a new file, not the recording being recovered")
    check_output(out, force=force, option="OUT")
    with McapReader(src) as reader:
        if not reader.is_mcap:
            raise ValueError(f"{src}: not an MCAP file (it does not start with the MCAP magic)")
        reader.index()  # the summary at the end of the file (if valid): its counts say what is lost
        recorder = Recorder(out, force=force)
        try:
            channels: set[int] = set()
            for schema, channel, message in reader.messages():
                channels.add(channel.id)
                recorder.copy(RawMessage(channel, schema, message))
            for name, values in reader.metadata.items():
                recorder.metadata(name, values)
            if reader.damages:  # what ``vsp check`` reads to expect the gaps the damage left
                lost = reader.lost_messages()
                recorder.metadata(RECOVERED, {
                    "from": str(src), "damaged_regions": str(len(reader.damages)),
                    "messages_lost": "unknown" if lost is None else str(lost),
                })
        except BaseException:
            recorder.abort()
            raise
        recorder.close()
        damages = [
            {"kind": d.kind, "offset": d.offset, "resumed_at": d.resumed_at, "reason": d.reason}
            for d in reader.damages
        ]
        skipped = sum(
            (d.resumed_at if d.resumed_at is not None else reader.size) - d.offset for d in reader.damages
        )
        return {
            "recording": str(src),
            "out": str(out),
            "messages": reader.messages_read,
            "chunks": len(reader.chunks),
            "channels": len(channels),
            "metadata": len(reader.metadata),
            "damaged_regions": damages,
            "bytes_lost": skipped,
            "messages_lost": reader.lost_messages() if reader.damages else 0,
            "chunks_lost": reader.lost_chunks() if reader.damages else 0,
            "index_damaged": any(kind in ("crc", "summary") for kind, _ in reader.notes) or not reader.finished,
        }


def format_result(r: dict[str, Any]) -> str:
    """The readable report."""
    lines = [
        f"recovered {r['messages']} messages on {r['channels']} channels from {r['chunks']} intact chunks of "
        f"{r['recording']} into {r['out']}"
    ]
    if not r["damaged_regions"]:
        lines.append("  nothing lost" + (" (the input's index was damaged; OUT has a new one)" if r["index_damaged"]
                                         else ""))
        return "\n".join(lines)
    unknown = "unknown (no valid summary)"
    lines.append(
        f"  lost: {len(r['damaged_regions'])} damaged region(s), {r['bytes_lost']} bytes, messages "
        f"{r['messages_lost'] if r['messages_lost'] is not None else unknown}, chunks "
        f"{r['chunks_lost'] if r['chunks_lost'] is not None else unknown}"
    )
    for d in r["damaged_regions"]:
        lines.append(f"  - {d['kind']}: {d['reason']}")
    return "\n".join(lines)


def _main(args: argparse.Namespace) -> int:
    result = recover(args.recording, args.out, force=args.force)
    if args.json:
        json.dump(result, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_result(result))
    return 1 if result["damaged_regions"] else 0
