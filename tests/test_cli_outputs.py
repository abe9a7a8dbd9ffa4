"""Small outputs people read: ``vsp trajectories`` without an output option, ``vsp info --json`` rates."""

from __future__ import annotations

import json
from pathlib import Path

from vsp.cli import main
from vsp.cli.info import round_rate

RECORDINGS = Path(__file__).resolve().parent.parent / "recordings"


def test_trajectories_without_an_output_option_prints_a_point_table_and_names_the_options(capsys):
    assert main(["trajectories", str(RECORDINGS / "hybrid.mcap")]) == 0
    out = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(out) if "first (u, v) px" in line)
    points = out[header + 1:header + 5]
    assert len(points) == 4 and all(p.split()[2] == "251" for p in points)  # tag, corner, frames measured
    assert [p.split()[1] for p in points] == ["0", "1", "2", "3"]
    assert all(float(p.split()[-1]) < 0.05 for p in points)  # the converged run ends on its desired pixels
    assert any("--csv" in line and "--poses" in line and "--plot" in line for line in out)


def test_trajectories_with_an_output_option_prints_no_table(tmp_path, capsys):
    assert main(["trajectories", str(RECORDINGS / "hybrid.mcap"), "--csv", str(tmp_path / "p.csv")]) == 0
    assert "first (u, v) px" not in capsys.readouterr().out


def test_rates_are_rounded_to_what_a_nanosecond_clock_over_the_span_can_tell():
    assert round_rate(30.0000000012, 8.333) == 30.0  # 1 ns over 8.3 s: ~4e-9 Hz, so 8 decimals, which are 0
    assert round_rate(29.987654321, 1e-3) == 29.9877  # 1 ms span: the rate is known to ~3e-5 Hz, 4 decimals
    assert round_rate(None, 1.0) is None


def test_info_json_channel_rates_are_rounded(capsys):
    assert main(["info", str(RECORDINGS / "ibvs.mcap"), "--json"]) == 0
    rates = {c["topic"]: c["rate_hz"] for c in json.loads(capsys.readouterr().out)["channels"]}
    assert rates["/camera/image"] == 30.0 and rates["/vsp/command"] == 30.0
