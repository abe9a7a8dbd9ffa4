"""Scenario overrides: ``vsp run --set KEY=VALUE`` and the what-if options of ``vsp replay`` share one parser and
one validation, the scenario file's."""

from __future__ import annotations

import json

import pytest

from vsp.analysis.recording import load_recording
from vsp.cli import main
from vsp.overrides import apply_overrides, nest, override_scenario, parse_assignment
from vsp.scenario import ScenarioError, load_scenario
from vsp.scenarios import resolve


def test_values_are_toml_and_bare_words_are_strings():
    assert parse_assignment("camera.rate_hz=60") == ("camera.rate_hz", 60)
    assert parse_assignment("gain=1.2") == ("gain", 1.2)
    assert parse_assignment("errors.intrinsics_factor=[1.1,0.9,1,1]") == ("errors.intrinsics_factor",
                                                                           [1.1, 0.9, 1, 1])
    assert parse_assignment("adaptive_gain.enabled=true") == ("adaptive_gain.enabled", True)
    assert parse_assignment("law=pbvs") == ("law", "pbvs")
    assert parse_assignment('reference_point="centroid"') == ("reference_point", "centroid")
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_assignment("gain")


def test_dotted_keys_nest_and_create_missing_tables():
    data = {"name": "x", "camera": {"width": 640}}
    out = apply_overrides(data, nest([("camera.rate_hz", 60), ("errors.seed", 3), ("name", "y")]))
    assert out == {"name": "y", "camera": {"width": 640, "rate_hz": 60}, "errors": {"seed": 3}}
    assert data == {"name": "x", "camera": {"width": 640}}  # the input is not changed
    with pytest.raises(ScenarioError, match="gain is not a table"):
        apply_overrides({"gain": 0.5}, {"gain.x": 1})


def test_an_override_is_validated_like_the_file():
    s = load_scenario(resolve("default"))
    changed = override_scenario(s, {"camera.rate_hz": 60, "errors": {"intrinsics_factor": [1.1, 0.9, 1, 1]}})
    assert changed.camera.rate_hz == 60.0 and changed.errors.intrinsics_factor == (1.1, 0.9, 1.0, 1.0)
    assert changed.camera.width == s.camera.width and changed.gain == s.gain
    with pytest.raises(ScenarioError, match=r"camera.rate_hz: must be <= 10000"):
        override_scenario(s, {"camera.rate_hz": 1e6})
    with pytest.raises(ScenarioError, match=r"errors.intrinsics_factor: must have 4 elements"):
        override_scenario(s, {"errors.intrinsics_factor": [1.1, 0.9]})


def test_run_set_reaches_the_run_and_its_recorded_scenario(tmp_path, capsys):
    out = tmp_path / "r.mcap"
    code = main(["run", "default", "--out", str(out), "--json", "--set", "gain=1.2", "--set", "camera.rate_hz=60",
                 "--set", "errors.intrinsics_factor=[1.1,0.9,1,1]", "--set", "max_iterations=5"])
    summary = json.loads(capsys.readouterr().out)
    assert code == 1 and summary["status"] == "max_iterations" and summary["iterations"] == 5
    recorded = load_recording(out).scenario
    assert recorded is not None
    assert recorded["gain"] == 1.2 and recorded["camera"]["rate_hz"] == 60.0 and recorded["max_iterations"] == 5
    assert recorded["errors"]["intrinsics_factor"] == [1.1, 0.9, 1.0, 1.0]
    assert recorded["camera"]["width"] == 640  # the rest is the file's


@pytest.mark.parametrize("setting, named", [
    ("camera.rate_hz=1e6", "camera.rate_hz: must be <= 10000"),
    ("camera.ratehz=60", "camera.ratehz: unknown key"),
    ("gain=-1", "gain: must be > 0"),
    ("law=nope", "law: must be one of"),
    ("errors.intrinsics_factor=[1,1]", "errors.intrinsics_factor: must have 4 elements"),
    ("gain.x=1", "gain is not a table"),
])
def test_a_bad_run_set_is_one_line_naming_the_key_and_creates_no_file(tmp_path, capsys, setting, named):
    out = tmp_path / "sub" / "r.mcap"
    assert main(["run", "default", "--out", str(out), "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and named in err[0] and "--set" in err[0] and "default.toml" in err[0]
    assert not out.exists() and not out.parent.exists()


def test_run_set_without_an_equals_sign_is_a_usage_error(capsys):
    assert main(["run", "default", "--set", "gain"]) == 2
    assert "expected KEY=VALUE" in capsys.readouterr().err
