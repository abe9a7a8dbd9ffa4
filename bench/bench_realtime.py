"""Real-time rate test of the full loop with recording: the table of docs/performance.md ("Real-time loop").

    python3 bench/bench_realtime.py              # the matrix of issue 5 (10 runs of 5 s), Markdown table
    python3 bench/bench_realtime.py --seconds 10 --fifo 50 --json

Same as ``vsp bench`` (every option is passed through); see ``vsp bench --help``.
"""

from __future__ import annotations

import sys

from vsp.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
