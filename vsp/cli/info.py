"""``vsp info FILE.mcap [--json]``: what a recording holds: channels, counts, duration, rates and the scenario."""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from pathlib import Path
from typing import Any

from vsp.recorder.validate import McapReport, describe, scan


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "info",
        help="describe a recording: channels, counts, duration, rates, scenario",
        description="Print a recording's channels (topic, schema, encoding, message count, rate), its duration, "
        "the scenario and the run summary it holds. Works on unfinished or truncated files too (what is readable "
        "is described and the damage named); use 'vsp check' to validate a file.",
    )
    p.add_argument("file", type=Path, help="the MCAP recording")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.set_defaults(func=_main)


def _f(x: Any, digits: int = 3, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}{unit}"


def format_info(report: McapReport) -> str:
    """The text ``vsp info`` prints."""
    d = describe(report)
    lines = [f"file        {report.path} ({report.size_bytes / 1e6:.2f} MB), written by {report.library or '?'}"]
    if not report.is_mcap:
        lines.append("            not an MCAP file")
        return "\n".join(lines)
    state = "finished" if report.finished else ("TRUNCATED (see vsp check)" if report.truncated else "damaged")
    if report.finished and report.problems:
        state = "finished, but DAMAGED (see vsp check)"
    lines.append(f"state       {state}")
    vsp_meta = report.metadata.get("vsp", {})
    scenario = d["scenario"]
    if scenario is not None:
        cam = scenario.get("camera", {})
        lines.append(
            f"scenario    {scenario.get('name')!r}: law {scenario.get('law')}, features {scenario.get('features')}, "
            f"camera {cam.get('width')}x{cam.get('height')} at {cam.get('rate_hz')} Hz"
        )
    if vsp_meta:
        lines.append(
            f"software    vsp {vsp_meta.get('vsp_version')}, ViSP {vsp_meta.get('visp_version')}, "
            f"OpenCV {vsp_meta.get('opencv_version')}, Python {vsp_meta.get('python_version')}"
        )
        lines.append(f"run         {vsp_meta.get('mode')} from {vsp_meta.get('source')}; clock {vsp_meta.get('clock')}")
    start, end = report.start_ns, report.end_ns
    if str(vsp_meta.get("clock", "")).startswith("wall") and start is not None and end is not None:
        stamp = lambda ns: datetime.datetime.fromtimestamp(ns * 1e-9, datetime.timezone.utc).isoformat()  # noqa: E731
        lines.append(f"time        {stamp(start)} .. {stamp(end)} (duration {_f(report.duration_s, unit=' s')})")
    else:
        lines.append(
            f"time        {_f(start * 1e-9 if start is not None else None)} .. "
            f"{_f(end * 1e-9 if end is not None else None)} s (duration {_f(report.duration_s, unit=' s')})"
        )
    lines.append(
        f"messages    {report.messages} on {len(report.channels)} channels in {report.chunks} chunks "
        f"({', '.join(sorted(report.compressions)) or 'none'})"
    )
    width = max([len(c["topic"]) for c in d["channels"]] + [7])
    swidth = max([len(c["schema"]) for c in d["channels"]] + [6])
    lines.append("")
    lines.append(f"  {'channel':<{width}}  {'schema':<{swidth}}  {'encoding':<8}  {'messages':>8}  {'rate Hz':>8}")
    for c in d["channels"]:
        lines.append(
            f"  {c['topic']:<{width}}  {c['schema']:<{swidth}}  {c['encoding']:<8}  {c['messages']:>8}  "
            f"{_f(c['rate_hz'], 2):>8}"
        )
    summary = report.summary
    if summary is not None:
        lines.append("")
        lines.append(
            f"summary     {summary.get('status')} after {summary.get('iterations')} iterations"
            + (f" ({summary['reason']})" if summary.get("reason") else "")
            + f"; final error {_f(summary.get('final_error_px'))} px"
        )
        lat = summary.get("latency_ms") or {}
        if lat:
            lines.append(
                f"real time   {'paced' if summary.get('realtime') else 'batch'}: target "
                f"{_f(summary.get('target_rate_hz'), 1)} Hz, achieved {_f(summary.get('achieved_rate_hz'), 1)} Hz, "
                f"{summary.get('frames')} frames processed, {summary.get('dropped_frames')} dropped; latency "
                f"p50 {_f(lat.get('p50'), 2)} / p99 {_f(lat.get('p99'), 2)} / max {_f(lat.get('max'), 2)} ms"
            )
        rec = summary.get("recorder") or {}
        if rec:
            lines.append(
                f"recorder    {'FELL BEHIND' if rec.get('fell_behind') else 'kept up'}: max queue "
                f"{rec.get('max_queue_frames')} frames ({_f(rec.get('max_queue_mb'), 1)} MB), max lag "
                f"{_f(rec.get('max_lag_ms'), 1)} ms, loop blocked {rec.get('blocked_count')} times "
                f"({_f(rec.get('blocked_ms'), 1)} ms)"
            )
    elif report.is_mcap:
        lines.append("")
        lines.append("summary     none (the run did not finish)")
    if report.truncated or report.problems:
        lines.append("")
        lines.append(f"damage      {report.problems[0] if report.problems else 'truncated'}")
    return "\n".join(lines)


#: Resolution of MCAP log times: 1 ns.
_CLOCK_RESOLUTION_S = 1e-9


def round_rate(rate_hz: float | None, span_s: float) -> float | None:
    """``rate_hz``, measured as (n - 1) / span over ``span_s`` of 1 ns log times, rounded to the decimals the clock
    can tell: the span is known to ~1 ns, so the rate to ``rate * 1 ns / span``; digits below that are noise (a
    30 Hz channel over 8 s reads 30.0, not 30.0000000012)."""
    if rate_hz is None or not (span_s > 0 and math.isfinite(rate_hz)):
        return rate_hz
    uncertainty = rate_hz * _CLOCK_RESOLUTION_S / span_s
    decimals = max(0, math.floor(-math.log10(uncertainty))) if uncertainty > 0 else 0
    return round(rate_hz, decimals)


def _json(report: McapReport) -> dict[str, Any]:
    """``describe(report)`` with the channel rates rounded to what the clock can mean."""
    d = describe(report)
    spans = {c.topic: ((c.last_ns or 0) - (c.first_ns or 0)) * 1e-9 for c in report.channels.values()}
    for c in d["channels"]:
        c["rate_hz"] = round_rate(c["rate_hz"], spans.get(c["topic"], math.nan))
    return d


def _main(args: argparse.Namespace) -> int:
    report = scan(args.file, decode=False)
    if args.json:
        json.dump(_json(report), sys.stdout, allow_nan=False, default=str)
        sys.stdout.write("\n")
    else:
        print(format_info(report))
    return 0 if report.is_mcap else 1
