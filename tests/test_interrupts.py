"""Interrupted runs keep their data.

SIGINT or SIGTERM during ``vsp run`` stops the loop before its next frame: the MCAP file is finished (``vsp check``
OK) with every frame processed so far, the summary (status "interrupted") is printed, the exit code is 128 + the
signal. After a SIGKILL of ``vsp run`` alone its recorder process still finishes the file (tests/test_processes.py);
after a SIGKILL of both (the machine's power, the OOM killer) nothing can be finished: ``vsp check``, ``vsp replay``
and ``vsp trajectories`` read everything in the complete chunks, exit 1 and say where the data stops and what is
missing.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from vsp.analysis import load_recording
from vsp.cli import main
from vsp.cli.run import stop_on_signals
from vsp.pipeline.loop import ServoLoop, StopRequest
from vsp.recorder import Recorder
from vsp.recorder.validate import scan
from vsp.replay import replay
from vsp.scenarios import resolve

#: A run that never converges (1 px of feature noise, a 1e-6 px tolerance) and would last a long time.
ENDLESS = {"max_iterations = 600": "max_iterations = 1000000", "tolerance_px = 0.02": "tolerance_px = 0.000001"}


def endless_scenario(tmp_path: Path, features: str = "rendered") -> Path:
    text = resolve("default").read_text()
    for old, new in ENDLESS.items():
        assert old in text
        text = text.replace(old, new)
    text = text.replace('law = "ibvs"', f'law = "ibvs"\nfeatures = "{features}"')
    path = tmp_path / f"endless-{features}.toml"
    path.write_text(text + "\n[errors]\npixel_noise_std = 1.0\n")
    return path


def start_run(scenario: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    """``vsp run`` in a child process (a session of its own, with its recorder process); returns once its recording
    has its first chunk on disk (the loop runs)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "vsp", "run", str(scenario), "--out", str(out), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not (out.exists() and out.stat().st_size > 200_000):
        if proc.poll() is not None:
            raise AssertionError(f"vsp run ended early ({proc.returncode}): {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("vsp run wrote nothing in 120 s")
        time.sleep(0.05)
    time.sleep(0.5)  # a few more frames, some of them still queued for the recorder
    return proc


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sigint_and_sigterm_finish_the_recording_with_every_processed_frame_and_print_the_summary(tmp_path, sig):
    out = tmp_path / "run.mcap"
    proc = start_run(endless_scenario(tmp_path), out, "--json")
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + sig, stderr
    summary = json.loads(stdout)  # the summary is printed, as one JSON object
    assert summary["status"] == "interrupted" and summary["reason"] == signal.Signals(sig).name
    n = summary["iterations"]
    assert n > 10 and "Traceback" not in stderr
    report = scan(out, decode=True)
    assert report.ok, report.problems  # a finished MCAP: footer, summary section, CRCs
    rec = load_recording(out)
    assert rec.report.complete and len(rec.frame) == n  # every processed frame is in it
    np.testing.assert_array_equal(rec.frame, np.arange(n))
    assert np.all(np.isfinite(rec.velocity))
    assert rec.header.summary is not None and rec.header.summary["status"] == "interrupted"  # and the summary
    assert rec.header.summary["iterations"] == n
    assert main(["check", str(out)]) == 0


def test_the_readable_summary_is_printed_on_sigint(tmp_path):
    out = tmp_path / "run.mcap"
    proc = start_run(endless_scenario(tmp_path, "ideal"), out)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130
    first = stdout.splitlines()[0]
    assert "interrupted after" in first and "(SIGINT)" in first and f"recording             {out}" in stdout
    assert scan(out, decode=True).ok


def _csv_frames(path: Path) -> list[int]:
    with open(path, newline="") as f:
        return sorted({int(row["frame"]) for row in csv.DictReader(f)})


def test_after_sigkill_check_replay_and_trajectories_recover_the_complete_chunks_and_say_what_is_lost(
    tmp_path, capsys
):
    out = tmp_path / "killed.mcap"
    proc = start_run(endless_scenario(tmp_path), out)
    os.killpg(proc.pid, signal.SIGKILL)  # vsp run and its recorder process at once: nobody finishes the file
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    capsys.readouterr()

    assert main(["check", str(out)]) == 1
    text = capsys.readouterr().out
    assert "TRUNCATED" in text and "no footer: the recording was not finished" in text
    assert "no /vsp/summary: the run did not finish" in text

    rec = load_recording(out)
    n = len(rec.frame)
    assert n > 10 and not rec.report.complete
    np.testing.assert_array_equal(rec.frame, np.arange(n))  # every frame up to the damage, none skipped
    assert rec.report.last_frame == n - 1

    result = replay(out)
    assert result.frames_replayed >= n - 1 and result.identical  # the recovered commands are the real ones
    assert main(["replay", str(out)]) == 1
    text = capsys.readouterr()
    assert "recording incomplete" in text.out + text.err and "truncated" in text.out + text.err

    table = tmp_path / "t.csv"
    assert main(["trajectories", str(out), "--csv", str(table)]) == 1
    text = capsys.readouterr()
    assert f"read {n} frame(s) (last: frame {n - 1}" in text.out + text.err
    assert _csv_frames(table) == list(range(n))


def test_a_kill_in_the_middle_of_a_chunk_write_loses_only_that_chunk(tmp_path, capsys):
    """A SIGKILL while a chunk is being written leaves part of it: the tools stop before it and say so."""
    out = tmp_path / "whole.mcap"
    s = endless_scenario(tmp_path, "ideal").read_text().replace("max_iterations = 1000000", "max_iterations = 3000")
    (tmp_path / "short.toml").write_text(s)
    assert main(["run", str(tmp_path / "short.toml"), "--out", str(out)]) == 1
    whole = load_recording(out)
    report = scan(out)
    assert report.ok and report.chunks >= 3
    cut = tmp_path / "cut.mcap"
    data = out.read_bytes()
    cut.write_bytes(data[: len(data) // 2])  # somewhere inside a chunk of the data section
    capsys.readouterr()
    assert main(["check", str(cut)]) == 1
    assert "TRUNCATED" in capsys.readouterr().out
    rec = load_recording(cut)
    assert 0 < len(rec.frame) < len(whole.frame)
    # What is read is exact; only a frame whose messages straddle the cut chunk (the last one, or the one after it,
    # of which only some messages were read) is incomplete.
    cut_frames = rec.report.incomplete_frames
    assert all(f >= rec.frame[-1] for f in cut_frames) and len(cut_frames) <= 2
    n = int(np.sum(~np.isin(rec.frame, cut_frames)))
    np.testing.assert_array_equal(rec.velocity[:n], whole.velocity[:n])
    assert "stopped at byte" in rec.report.describe()


def test_a_stop_request_from_another_thread_ends_the_run_as_interrupted_with_a_valid_recording(tmp_path):
    from vsp.scenario import load_scenario

    scenario = load_scenario(endless_scenario(tmp_path, "ideal"))
    stop = StopRequest()
    out = tmp_path / "r.mcap"
    rec = Recorder(out)
    loop = ServoLoop(scenario, rec, stop_request=stop)
    timer = threading.Timer(0.5, stop.request, args=("operator stop",))
    timer.start()
    try:
        summary = loop.run()
    finally:
        rec.close()
        timer.cancel()
    assert summary.status == "interrupted" and summary.reason == "operator stop" and summary.iterations > 0
    assert scan(out, decode=True).ok and len(load_recording(out).frame) == summary.iterations


def test_a_second_signal_interrupts_at_once():
    # Whatever the handlers were (a shell starts background jobs with SIGINT ignored), they are put back.
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    stop = StopRequest()
    with pytest.raises(KeyboardInterrupt):
        with stop_on_signals(stop) as received:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.01)  # the handler runs between bytecodes
            assert stop.reason == "SIGTERM" and received["signal"] == signal.SIGTERM
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.01)
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before
