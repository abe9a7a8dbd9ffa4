"""Append-only results of a sweep, the JSON summary and the Markdown report.

Layout of an output folder::

    DIR/sweep.json       the sweep (plain data), its fingerprint, the number of runs (written first)
    DIR/results.csv      one row per finished run (columns: vsp.atlas.runner.COLUMNS), appended as runs finish
    DIR/results.parquet  the same rows sorted by run index (when pyarrow is installed), rewritten at the end
    DIR/summary.json     counts and rates per law x error model (rewritten at the end of every session)
    DIR/report.md        the summary as Markdown tables

``results.csv`` is only ever appended to and flushed after every batch, so a sweep that crashes or is interrupted
keeps every finished run; a torn last line (a crash in the middle of a write) is dropped on resume and its runs
redone. Floats are written with ``repr`` and read back bit for bit.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vsp import __version__
from vsp.atlas.outcome import CONVERGED, INVALID_START, OUTCOMES, canonical_outcome
from vsp.atlas.runner import COLUMNS
from vsp.atlas.sweep import Sweep, SweepError
from vsp.recorder.output import FolderLock, OutputError

log = logging.getLogger(__name__)

_INT_COLUMNS = {"run", "pose", "law_index", "errors_index", "seed", "iterations"}
_STR_COLUMNS = {"law", "errors", "outcome", "reason"}

#: Runs whose camera centres start closer than this to the goal have no meaningful path ratio (left out).
MIN_STRAIGHT_LINE_M = 1e-3

#: Rotation bins (degrees) of the tables; the last one includes 180.
ROTATION_BINS = (0.0, 45.0, 90.0, 135.0, 180.0)


def _parse(row: dict[str, str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k in COLUMNS:
        v = row[k]
        if k in _INT_COLUMNS:
            out[k] = int(v)
        elif k == "outcome":
            out[k] = canonical_outcome(v)  # results of an older vsp: left_image, iteration_limit
        elif k in _STR_COLUMNS:
            out[k] = v
        else:
            out[k] = float(v)
    return out


def _format(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


class ResultStore:
    """The results folder of one sweep.

    Parameters
    ----------
    out_dir:
        The folder (created when missing).
    sweep:
        The sweep; a folder that holds results of a sweep with another fingerprint is refused.
    """

    def __init__(self, out_dir: str | Path, sweep: Sweep) -> None:
        self.dir = Path(out_dir)
        self.sweep = sweep
        self.csv_path = self.dir / "results.csv"
        self.manifest_path = self.dir / "sweep.json"
        self.dir.mkdir(parents=True, exist_ok=True)
        try:  # resuming appends to this folder: one sweep at a time (the documented exception to the output rules)
            self._lock: FolderLock | None = FolderLock(self.dir, "sweep")
        except OutputError as e:
            raise SweepError(str(e)) from None
        self._check_manifest()
        self._rows: dict[int, dict[str, Any]] = {}
        self._load()
        self._file: io.TextIOWrapper | None = None

    def _check_manifest(self) -> None:
        fingerprint = self.sweep.fingerprint
        if self.manifest_path.is_file():
            try:
                old = json.loads(self.manifest_path.read_text())
                old_fp = old["fingerprint"]
            except (OSError, ValueError, KeyError) as e:
                raise SweepError(f"{self.manifest_path}: not a sweep manifest ({e}); choose another --out") from None
            if old_fp != fingerprint:
                raise SweepError(
                    f"{self.dir}: holds results of another sweep (fingerprint {old_fp}, this sweep {fingerprint}); "
                    "choose another --out or remove the folder"
                )
        elif self.csv_path.exists():
            raise SweepError(f"{self.dir}: has results.csv but no sweep.json; choose another --out")
        else:
            manifest = {
                "fingerprint": fingerprint,
                "n_runs": self.sweep.n_runs,
                "vsp_version": __version__,
                "sweep": self.sweep.to_plain(),
            }
            tmp = self.manifest_path.with_suffix(".tmp")
            tmp.write_text(json.dumps(manifest, indent=1))
            os.replace(tmp, self.manifest_path)

    def _load(self) -> None:
        if not self.csv_path.exists():
            return
        data = self.csv_path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data.rfind(b"\n") + 1
            log.warning("%s: dropping a torn last line (%d bytes); its run will be redone", self.csv_path,
                        len(data) - keep)
            with open(self.csv_path, "r+b") as f:
                f.truncate(keep)
            data = data[:keep]
        text = data.decode("utf-8")
        if not text:
            return
        reader = csv.DictReader(io.StringIO(text))
        if tuple(reader.fieldnames or ()) != COLUMNS:
            raise SweepError(
                f"{self.csv_path}: unexpected columns (made by another vsp version?); "
                "choose another --out"
            )
        for line, raw in enumerate(reader, start=2):
            try:
                row = _parse(raw)
            except (TypeError, ValueError, KeyError) as e:
                raise SweepError(f"{self.csv_path}:{line}: unreadable row ({e})") from None
            self._rows[row["run"]] = row

    @property
    def done(self) -> set[int]:
        """Indices of the runs already in the file."""
        return set(self._rows)

    def append(self, rows: Iterable[dict[str, Any]]) -> None:
        """Append finished runs and flush them to disk."""
        rows = list(rows)
        if not rows:
            return
        if self._file is None:
            new = not self.csv_path.exists() or self.csv_path.stat().st_size == 0
            self._file = open(self.csv_path, "a", encoding="utf-8", newline="")
            if new:
                self._file.write(",".join(COLUMNS) + "\n")
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        for row in rows:
            writer.writerow([_format(row[c]) for c in COLUMNS])
            self._rows[int(row["run"])] = {c: row[c] for c in COLUMNS}
        self._file.write(buf.getvalue())
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        if self._lock is not None:
            self._lock.release()
            self._lock = None

    def rows(self) -> list[dict[str, Any]]:
        """Every finished run, sorted by run index."""
        return [self._rows[i] for i in sorted(self._rows)]

    def write_parquet(self) -> Path | None:
        """``results.parquet`` (sorted by run), when pyarrow is installed; else None."""
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            return None
        rows = self.rows()
        table = pa.table({c: [r[c] for r in rows] for c in COLUMNS})
        path = self.dir / "results.parquet"
        pq.write_table(table, path)
        return path


def summarize(sweep: Sweep, rows: Sequence[dict[str, Any]], session: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON summary: per law x error model, counts of every outcome, success rates overall and per rotation bin,
    medians of iterations and of path length over straight-line distance for converged runs."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["law"], r["errors"])].append(r)
    table = []
    for law in sweep.laws:
        for err in sweep.errors:
            g = groups.get((law.label, err.label), [])
            valid = [r for r in g if r["outcome"] != INVALID_START]
            counts = Counter(r["outcome"] for r in valid)
            conv = [r for r in valid if r["outcome"] == CONVERGED]
            by_rotation = []
            for lo, hi in zip(ROTATION_BINS[:-1], ROTATION_BINS[1:], strict=False):
                last = hi == ROTATION_BINS[-1]
                b = [r for r in valid if lo <= r["rotation_deg"] < hi or (last and r["rotation_deg"] == hi)]
                by_rotation.append(
                    {
                        "rotation_deg": [lo, hi],
                        "runs": len(b),
                        "success_rate": _rate(sum(r["outcome"] == CONVERGED for r in b), len(b)),
                    }
                )
            ratios = [
                r["path_ratio"] for r in conv
                if math.isfinite(r["path_ratio"]) and r["straight_line_m"] >= MIN_STRAIGHT_LINE_M
            ]
            table.append(
                {
                    "law": law.label,
                    "errors": err.label,
                    "runs": len(valid),
                    "invalid_starts": len(g) - len(valid),
                    "outcomes": {o: counts.get(o, 0) for o in OUTCOMES},
                    "success_rate": _rate(len(conv), len(valid)),
                    "by_rotation": by_rotation,
                    "median_iterations_converged": _median([r["iterations"] for r in conv]),
                    "median_path_ratio_converged": _median(ratios),
                    "p90_path_ratio_converged": float(np.percentile(ratios, 90)) if ratios else None,
                }
            )
    return {
        "sweep": sweep.name,
        "fingerprint": sweep.fingerprint,
        "vsp_version": __version__,
        "runs_total": sweep.n_runs,
        "runs_done": len(rows),
        "iterations_done": int(sum(r["iterations"] for r in rows)),
        "skipped_laws": list(sweep.skipped_laws),
        "groups": table,
        "last_session": session or {},
    }


def _rate(k: int, n: int) -> float | None:
    return k / n if n else None


def _median(x: Sequence[float]) -> float | None:
    return float(np.median(x)) if len(x) else None


def write_summary(out_dir: str | Path, summary: dict[str, Any]) -> Path:
    path = Path(out_dir) / "summary.json"
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(summary, indent=1))
    os.replace(tmp, path)
    return path


def markdown_report(summary: dict[str, Any]) -> str:
    """Markdown tables of the summary: one table per error model, one row per law."""

    def pct(x: float | None) -> str:
        return "-" if x is None else f"{100.0 * x:.0f}%"

    def num(x: float | None, fmt: str = "{:.2f}") -> str:
        return "-" if x is None else fmt.format(x)

    out = [f"Sweep `{summary['sweep']}` ({summary['runs_done']} of {summary['runs_total']} runs, "
           f"fingerprint `{summary['fingerprint']}`)."]
    if summary["skipped_laws"]:
        out.append(f"Not implemented in this vsp, left out: {', '.join(summary['skipped_laws'])}.")
    errors = list(dict.fromkeys(g["errors"] for g in summary["groups"]))
    for err in errors:
        rows = [g for g in summary["groups"] if g["errors"] == err]
        bins = rows[0]["by_rotation"]
        head = ["law", "runs", "success"] + [f"{b['rotation_deg'][0]:.0f}-{b['rotation_deg'][1]:.0f} deg" for b in bins]
        head += [o.replace("_", " ") for o in OUTCOMES[1:]] + ["median iter.", "median path/line"]
        out.append("")
        out.append(f"Error model `{err}`:")
        out.append("")
        out.append("| " + " | ".join(head) + " |")
        out.append("|" + "---|" * len(head))
        for g in rows:
            n = g["runs"]
            cells = [f"`{g['law']}`", str(n), pct(g["success_rate"])]
            cells += [pct(b["success_rate"]) for b in g["by_rotation"]]
            cells += [pct(_rate(g["outcomes"][o], n)) for o in OUTCOMES[1:]]
            cells += [num(g["median_iterations_converged"], "{:.0f}"), num(g["median_path_ratio_converged"])]
            out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"
