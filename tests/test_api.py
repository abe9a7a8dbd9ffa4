"""The top-level Python API: ``vsp.load_scenario``, ``vsp.run``, ``vsp.load_recording``, ``vsp.replay``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import vsp
from vsp.analysis.recording import iter_messages

README = Path(__file__).resolve().parent.parent / "README.md"


def test_every_name_of_all_resolves():
    for name in vsp.__all__:
        assert getattr(vsp, name) is not None, name
    assert {"load_scenario", "run", "load_recording", "replay", "RunSummary", "StopRequest"} <= set(vsp.__all__)
    assert callable(vsp.replay) and callable(vsp.run)


def test_import_vsp_does_not_load_the_pipeline():
    code = "import sys, vsp; print(sorted(m for m in ('vsp.pipeline.loop', 'vsp.api', 'mcap') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_load_scenario_applies_and_validates_overrides_when_given(tmp_path):
    s = vsp.load_scenario("default", gain=1.2, camera={"rate_hz": 60}, **{"errors.seed": 3})
    assert (s.gain, s.camera.rate_hz, s.errors.seed, s.camera.width) == (1.2, 60.0, 3, 640)
    with pytest.raises(vsp.ScenarioError, match=r"camera.rate_hz: must be <= 10000"):
        vsp.load_scenario("default", camera={"rate_hz": 1e6})
    with pytest.raises(vsp.ScenarioError, match="nope: unknown key"):
        vsp.load_scenario("default", nope=1)
    with pytest.raises(FileNotFoundError):
        vsp.load_scenario(tmp_path / "none.toml")
    assert vsp.load_scenario(s, gain=0.5).gain == 0.5  # a Scenario is accepted too


def test_run_returns_a_summary_whose_dict_is_the_recorded_one_and_json_its_text(tmp_path):
    out = tmp_path / "r.mcap"
    summary = vsp.run(vsp.load_scenario("default", max_iterations=20), out=out)
    assert isinstance(summary, vsp.RunSummary) and summary.iterations == 20
    d = summary.to_dict()
    assert isinstance(d, dict) and d["status"] == "max_iterations"
    text = summary.to_json()
    assert isinstance(text, str) and json.loads(text) == d
    recorded = [json.loads(m.data) for m in iter_messages(out) if m.channel.topic == "/vsp/summary"]
    assert recorded == [d]
    rec = vsp.load_recording(out)
    assert rec.n_frames == 20 and rec.velocity.shape == (20, 6) and np.isfinite(rec.uv).all()


def test_run_refuses_an_existing_output_unless_forced(tmp_path):
    out = tmp_path / "r.mcap"
    out.write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="r.mcap"):
        vsp.run("default", out=out)
    assert out.read_bytes() == b"precious"
    vsp.run("default", out=out, force=True, max_duration_s=0.2)
    assert out.read_bytes()[:8] != b"precious"


def test_a_stop_request_ends_the_run_as_interrupted(tmp_path):
    stop = vsp.StopRequest()
    stop.request("test")
    summary = vsp.run("default", out=tmp_path / "r.mcap", stop=stop)
    assert summary.status == "interrupted" and summary.reason == "test"


def test_replay_takes_options_and_what_if_keys_as_keywords(tmp_path):
    out = tmp_path / "r.mcap"
    vsp.run(vsp.load_scenario("default", max_iterations=15), out=out)
    plain = vsp.replay(out)
    assert plain.matches and plain.identical and not plain.what_if
    assert json.loads(plain.to_json()) == plain.to_dict()
    what_if = vsp.replay(out, law="pbvs", tolerance=0.0, out=tmp_path / "pbvs.mcap")
    assert what_if.what_if and what_if.law == "pbvs" and not what_if.matches
    assert (tmp_path / "pbvs.mcap").is_file()
    with pytest.raises(vsp.ScenarioError, match="camera.px cannot be changed"):
        vsp.replay(out, camera={"px": 300.0})


def test_the_readme_python_example_runs(tmp_path, monkeypatch):
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## Python\n"):]
    code = re.search(r"```python\n(.*?)```", section, re.S)
    assert code is not None
    monkeypatch.chdir(tmp_path)
    exec(compile(code.group(1), "README.md", "exec"), {})  # noqa: S102  (the documented example, as users run it)
    assert (tmp_path / "run.mcap").is_file() and (tmp_path / "pbvs.mcap").is_file()
