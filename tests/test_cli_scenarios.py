"""``vsp scenarios``: the listing (text and JSON) and ``--show NAME``, a complete scenario file to start from."""

from __future__ import annotations

import dataclasses
import json
import tomllib
import typing

import pytest

from vsp.cli import main
from vsp.scenario import Scenario, load_scenario, loads_scenario
from vsp.scenarios import builtin_names, resolve

#: Summary fields that depend on the machine, not on the run.
TIMING = {"loop_rate_hz", "recording", "achieved_rate_hz", "latency_ms", "stages_ms", "recorder", "wall_s",
          "duration_s"}


def _keys(cls: typing.Any, prefix: str = "") -> set[str]:
    """Every key of the scenario schema, dotted (sections' keys, not the keys inside arrays of tables)."""
    hints = typing.get_type_hints(cls)
    out: set[str] = set()
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]) and cls is Scenario:
            out |= _keys(hints[f.name], f"{f.name}.")
        else:
            out.add(prefix + f.name)
    return out


def _flat(d: dict, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for k, v in d.items():
        if isinstance(v, dict) and not prefix:
            out |= _flat(v, f"{k}.")
        else:
            out.add(prefix + k)
    return out


def _show(capsys, name: str) -> str:
    assert main(["scenarios", "--show", name]) == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("name", builtin_names())
def test_show_prints_a_complete_file_that_reads_back_as_the_same_scenario(name, capsys):
    text = _show(capsys, name)
    assert set(_flat(tomllib.loads(text))) == _keys(Scenario)  # every key, none unknown
    assert loads_scenario(text, source="shown") == load_scenario(resolve(name))


def test_show_comments_every_key_with_what_it_accepts_and_its_default(capsys):
    lines = [line for line in _show(capsys, "default").splitlines() if "=" in line and not line.startswith("#")]
    assert all("# " in line and ("; default " in line or "; required" in line) for line in lines)
    by_key = {line.split("=")[0].strip(): line for line in lines}
    assert "number in [0.1, 10000]; required" in by_key["rate_hz"]
    assert "default 0.25" in by_key["decode_sharpening"]
    assert '"current" | "desired" | "mean"; default "current"' in by_key["interaction"]


def _summary(capsys, *argv: str) -> dict:
    main(["run", *argv, "--json"])
    s = json.loads(capsys.readouterr().out)
    return {k: v for k, v in s.items() if k not in TIMING}


def test_a_run_of_the_shown_file_gives_the_same_result_as_the_name(tmp_path, capsys):
    shown = tmp_path / "default.toml"
    shown.write_text(_show(capsys, "default"))
    a = _summary(capsys, "default", "--out", str(tmp_path / "a.mcap"), "--set", "max_iterations=40")
    b = _summary(capsys, str(shown), "--out", str(tmp_path / "b.mcap"), "--set", "max_iterations=40")
    assert a["iterations"] == 40 and a == b


def test_show_of_an_unknown_name_is_one_line_and_exit_2(capsys):
    assert main(["scenarios", "--show", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and "built-in" in err[0]


def test_json_lists_every_builtin_with_its_description(capsys):
    assert main(["scenarios", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    assert [s["name"] for s in listing] == builtin_names()
    assert all(s["description"] and s["file"].endswith(".toml") for s in listing)
    default = next(s for s in listing if s["name"] == "default")
    assert default["description"].startswith("The default simulated servo")
