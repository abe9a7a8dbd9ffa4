"""Where the ViSP build is absent (e.g. a laptop reading recordings), vsp still reads recordings: ``import vsp``
loads the native module only when something needs it."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from vsp.pipeline import run_scenario
from vsp.scenario import load_scenario
from vsp.scenarios import resolve

#: Runs the code after it with ``vsp._core`` unimportable, as on a machine without the native build.
BLOCKER = """
import importlib.abc, sys

class NoNative(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path, target=None):
        if name == "vsp._core":
            raise ImportError("no ViSP build here (vsp._core blocked by the test)")
        return None

sys.meta_path.insert(0, NoNative())
"""


def _run_without_native(code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", BLOCKER + code], capture_output=True, text=True, timeout=120)


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("nonative") / "ideal.mcap"
    s = load_scenario(resolve("default")).replace(name="nonative", features="ideal", max_iterations=6)
    run_scenario(s, path)
    return path


def test_import_vsp_does_not_load_the_native_module():
    out = subprocess.run(
        [sys.executable, "-c", "import sys, vsp; print(vsp.__version__, 'vsp._core' in sys.modules)"],
        capture_output=True, text=True, timeout=60, check=True,
    ).stdout.split()
    assert out[1] == "False" and out[0] not in ("", "0+unknown")


def test_the_version_is_the_installed_distributions():
    from importlib.metadata import version

    import vsp

    assert vsp.__version__ == version("vsp")


def test_analysis_info_check_and_trajectories_work_without_the_native_module(recording, tmp_path):
    csv, png = tmp_path / "t.csv", tmp_path / "t.png"
    code = f"""
import json
from vsp.analysis import load_recording
from vsp.cli import main

rec = load_recording({str(recording)!r})
codes = [main(["info", {str(recording)!r}]), main(["check", {str(recording)!r}]),
         main(["trajectories", {str(recording)!r}, "--csv", {str(csv)!r}, "--plot", {str(png)!r}])]
print(json.dumps({{"frames": rec.n_frames, "codes": codes, "native": "vsp._core" in sys.modules}}))
"""
    done = _run_without_native(code)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result == {"frames": 6, "codes": [0, 0, 0], "native": False}
    assert csv.stat().st_size > 0 and png.stat().st_size > 0


def test_what_needs_the_native_module_says_so_when_it_is_absent():
    done = _run_without_native("import vsp\nvsp.estimate_pose\n")
    assert done.returncode != 0 and "no ViSP build here" in done.stderr
