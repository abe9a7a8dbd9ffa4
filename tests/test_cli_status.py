"""The live status line: on a terminal's stderr a few times a second (``vsp run``: frame, error, rate, drops;
``vsp reproduce``: n of N), nothing when stderr is not a terminal or with ``-q``; common options after the
subcommand."""

from __future__ import annotations

import io
import os
import pty
import subprocess
import sys
import time
from pathlib import Path

import pytest

import vsp.cli.reproduce as reproduce_cli
from vsp.cli import main
from vsp.cli.status import StatusLine, Ticker, run_status
from vsp.pipeline.driver import Progress

ERASE = "\r\x1b[K"
ROOT = Path(__file__).resolve().parent.parent


def _vsp_with_stderr_on_a_terminal(*argv: str) -> tuple[int, str, str]:
    """Run ``python -m vsp ARGV`` with stderr on a pseudo-terminal and stdout on a pipe."""
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "vsp", *argv], stdout=subprocess.PIPE, stderr=slave,
                            stdin=subprocess.DEVNULL, cwd=ROOT)
    os.close(slave)
    err = bytearray()
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # EIO: the child closed the terminal
            break
        if not data:
            break
        err += data
    os.close(master)
    assert proc.stdout is not None
    out = proc.stdout.read().decode()
    return proc.wait(timeout=120), out, err.decode(errors="replace")


def test_run_on_a_terminal_shows_a_status_line_and_erases_it_before_the_summary(tmp_path):
    code, out, err = _vsp_with_stderr_on_a_terminal(
        "run", "default", "--set", "max_iterations=60", "--out", str(tmp_path / "r.mcap"))
    assert code == 1, err  # max_iterations
    assert ERASE + "frame " in err and " px" in err and "drops 0" in err
    assert err.rstrip("\n").endswith(ERASE)  # erased: the terminal is left clean
    assert "frame " not in out and out.startswith("scenario 'default'")


def test_run_with_quiet_on_a_terminal_shows_nothing(tmp_path):
    code, out, err = _vsp_with_stderr_on_a_terminal(
        "run", "default", "--set", "max_iterations=30", "--out", str(tmp_path / "r.mcap"), "-q")
    assert code == 1 and "frame " not in err and ERASE not in err
    assert out.startswith("scenario 'default'")


def test_run_with_stderr_not_a_terminal_shows_no_status(tmp_path, capsys):
    assert main(["run", "default", "--set", "max_iterations=30", "--out", str(tmp_path / "r.mcap")]) == 1
    assert capsys.readouterr().err == ""


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_status_line_redraws_at_most_every_interval_and_not_at_all_off_a_terminal():
    term = _Terminal()
    line = StatusLine(term, interval_s=10.0)
    line.update("a")
    line.update("b")  # within the interval: not drawn
    line.update("c", force=True)
    line.clear()
    assert term.getvalue() == ERASE + "a" + ERASE + "c" + ERASE
    pipe = io.StringIO()
    StatusLine(pipe).update("a")
    StatusLine(_Terminal(), enabled=False).update("a")
    assert pipe.getvalue() == ""


def test_run_status_names_frame_error_rate_and_drops_and_more_when_verbose():
    p = Progress(iterations=31, max_iterations=600, frame=30, t=1.0, error_px=4.567, dropped_frames=2,
                 lost_frames=0, wall_s=1.0)
    assert run_status(p) == "frame 30  error 4.57 px  30.0 Hz  drops 2"
    assert run_status(p, verbose=True).endswith("t 1.00 s  lost 0  iteration 31/600")


def test_reproduce_counts_its_claims_on_the_status_line(tmp_path, monkeypatch):
    from vsp.reproduce.result import ClaimResult

    def slow_claim(n, mode, figures, quick, workers):  # the claims' work, replaced by a wait
        time.sleep(0.35)
        return ClaimResult(n, f"claim{n}", f"claim {n}", mode)

    term = _Terminal()
    monkeypatch.setattr(reproduce_cli, "reproduce_claim", slow_claim)
    monkeypatch.setattr(reproduce_cli, "save_record", lambda record, out: None)
    monkeypatch.setattr(reproduce_cli, "claim_record", lambda n, results, elapsed: {})
    monkeypatch.setattr(reproduce_cli, "write_report", lambda out: out / "reproductions.md")
    monkeypatch.setattr(sys, "stderr", term)
    assert main(["reproduce", "--claims", "2,5", "--out", str(tmp_path)]) == 0
    text = term.getvalue()
    assert "1 of 2: claim 2 (ideal)" in text and "2 of 2: claim 5 (ideal)" in text


def test_ticker_stops_and_erases_when_the_work_ends():
    term = _Terminal()
    with Ticker(StatusLine(term, interval_s=0.05), lambda: "working"):
        time.sleep(0.12)
    text = term.getvalue()
    assert text.count(ERASE + "working") >= 2 and text.endswith(ERASE)


@pytest.mark.parametrize("argv", [["scenarios", "--debug"], ["--debug", "scenarios"], ["scenarios", "-v"],
                                  ["scenarios", "-q"], ["-q", "scenarios"]])
def test_common_options_are_accepted_before_or_after_the_subcommand(argv, capsys):
    assert main(argv) == 0
    assert "default" in capsys.readouterr().out


def test_debug_after_the_subcommand_shows_the_traceback(capsys):
    assert main(["run", "no-such-scenario", "--debug"]) == 2
    assert "Traceback" in capsys.readouterr().err
    assert main(["run", "no-such-scenario"]) == 2
    assert "Traceback" not in capsys.readouterr().err
