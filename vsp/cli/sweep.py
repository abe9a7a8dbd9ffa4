"""``vsp sweep SWEEP.toml [--out DIR] [--workers N] [--ray ADDRESS]``: a convergence atlas (see docs/atlas.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from vsp.atlas.engines import run_sweep
from vsp.atlas.results import markdown_report, summarize, write_summary
from vsp.atlas.sweep import load_sweep


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a convergence atlas: many seeded ideal-feature runs",
        description="Run every run of a sweep file (initial poses x laws x error models) in ideal-feature mode, "
        "append each result to DIR/results.csv (an interrupted sweep resumes where it stopped), then write "
        "DIR/summary.json, DIR/report.md and the plots. SWEEP is a file or a shipped sweep name (e.g. 'smoke').",
    )
    p.add_argument("sweep", help="sweep file (TOML) or shipped sweep name")
    p.add_argument("--out", type=Path, default=None, help="results folder (default: out/atlas/<sweep name>)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: every core); 1 = in this process")
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        default=None,
        help="run on Ray: 'local' (a private instance on this machine), 'auto' (the running cluster) or an address",
    )
    p.add_argument("--limit", type=int, default=None, help="run at most N of the missing runs, then stop")
    p.add_argument("--chunk-size", type=int, default=None, help="runs per task (default: automatic)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    sweep = load_sweep(args.sweep)
    out = args.out if args.out is not None else Path("out") / "atlas" / sweep.name
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: must be >= 1, got {args.workers}")
    if args.chunk_size is not None and args.chunk_size < 1:
        raise ValueError(f"--chunk-size: must be >= 1, got {args.chunk_size}")
    if sweep.skipped_laws:
        print(f"vsp sweep: not implemented, left out: {', '.join(sweep.skipped_laws)}", file=sys.stderr)
    interrupted = False
    try:
        store, report = run_sweep(
            sweep, out, workers=args.workers, ray=args.ray, progress=not args.quiet, chunk_size=args.chunk_size,
            limit=args.limit,
        )
        session = report.to_json()
    except KeyboardInterrupt:
        interrupted = True
        from vsp.atlas.results import ResultStore

        store, session = ResultStore(out, sweep), {"interrupted": True}
    rows = store.rows()
    summary = summarize(sweep, rows, session)
    write_summary(out, summary)
    (out / "report.md").write_text(markdown_report(summary))
    store.write_parquet()
    if not args.no_plots and rows:
        from vsp.atlas.plots import all_plots

        all_plots(sweep, rows, out)
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(markdown_report(summary), end="")
        if not interrupted and session["runs"] == 0:
            print(f"\nall {sweep.n_runs} runs were already done; results in {out}")
        elif not interrupted:
            print(
                f"\n{session['runs']} runs this session ({session['already_done']} already done) in "
                f"{session['wall_s']:.1f} s on {session['engine']} x{session['workers']}: "
                f"{session['runs_per_s']:.1f} runs/s, {session['iterations_per_s']:.0f} iterations/s; results in {out}"
            )
    if interrupted:
        print(
            f"vsp sweep: interrupted with {len(rows)} of {sweep.n_runs} runs done; run the same command to resume",
            file=sys.stderr,
        )
        return 130
    return 0
