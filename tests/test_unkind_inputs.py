"""The bad inputs that used to slip through: each now ends with one line naming the file, key or value and exit 2,
or is accepted; never a traceback, a pile of warnings or a signal."""

from __future__ import annotations

import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from vsp.cli import main
from vsp.pipeline import memory
from vsp.scenario import load_scenario
from vsp.scenarios import resolve

DEFAULT = resolve("default").read_text()


def _write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _quick(**replace: str) -> str:
    text = DEFAULT.replace('name = "default"', 'name = "q"\nfeatures = "ideal"').replace(
        "max_iterations = 600", "max_iterations = 5"
    )
    for old, new in replace.items():
        assert old in text
        text = text.replace(old, new)
    return text


def _one_line(capsys) -> str:  # type: ignore[no-untyped-def]
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("gain", ["1e300", "1e4", "1.7e308"])
def test_an_absurd_gain_is_refused_naming_the_key(tmp_path, gain, capsys):
    path = _write(tmp_path, _quick(**{"gain = 0.8": f"gain = {gain}"}))
    assert main(["run", str(path), "--out", str(tmp_path / "o.mcap")]) == 2
    line = _one_line(capsys)
    assert str(path) in line and "gain: must be <= 1000" in line
    assert not (tmp_path / "o.mcap").exists()


def test_a_large_but_valid_gain_ends_without_warnings(tmp_path, capsys):
    path = _write(tmp_path, _quick(**{"gain = 0.8": "gain = 1000"}))
    assert main(["run", str(path), "--out", str(tmp_path / "o.mcap")]) in (0, 1)
    captured = capsys.readouterr()
    assert captured.err == "" and "nan" not in captured.out


def test_arrays_nested_5000_deep_are_refused_naming_the_file(tmp_path, capsys):
    path = _write(tmp_path, 'name = "x"\ngain = ' + "[" * 5000 + "]" * 5000 + "\n")
    assert main(["run", str(path)]) == 2
    line = _one_line(capsys)
    assert str(path) in line and "nested too deeply" in line and "recursion" not in line


def test_a_one_pixel_image_blames_the_camera_size(tmp_path, capsys):
    path = _write(tmp_path, _quick(**{"width = 640": "width = 1", "height = 480": "height = 1"}))
    assert main(["run", str(path)]) == 2
    line = _one_line(capsys)
    assert line.startswith(f"vsp run: error: {path}: camera.width, camera.height: a 1 x 1 image is too small")


def test_a_directory_given_as_the_scenario_says_so(tmp_path, capsys):
    assert main(["run", str(tmp_path)]) == 2
    assert f"{tmp_path}: is a directory, not a scenario file" in _one_line(capsys)


def test_a_utf8_byte_order_mark_is_accepted(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + _quick().encode())
    assert load_scenario(path).name == "q"
    assert main(["run", str(path), "--out", str(tmp_path / "o.mcap"), "--json"]) in (0, 1)


def test_the_desired_view_hint_does_not_contradict_itself(tmp_path, capsys):
    text = _quick(**{"t = [0.0, 0.0, 0.5]": "t = [0.0, 0.0, 9.0]"}).replace('features = "ideal"', "")
    path = _write(tmp_path, text)
    assert main(["run", str(path), "--out", str(tmp_path / "o.mcap")]) == 2
    line = _one_line(capsys)
    side = float(line.split("the smallest tag is ")[1].split(" px")[0])
    assert side < 20 and "often missed" in line and "needs about 10 px or more" not in line


def test_a_run_too_large_for_the_memory_is_refused_before_it_starts(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(memory, "available", lambda: (8 << 30, "address-space limit 8.6 GB"))
    text = _quick(**{"width = 640": "width = 32767", "height = 480": "height = 32767"}).replace(
        'features = "ideal"', ""
    )
    path = _write(tmp_path, text)
    out = tmp_path / "big.mcap"
    assert main(["run", str(path), "--out", str(out)]) == 2
    line = _one_line(capsys)
    assert str(path) in line and "32767 x 32767" in line and "more than fits here" in line
    assert not out.exists()


def test_the_memory_estimate_lets_ordinary_runs_through():
    s = load_scenario(resolve("default"))
    need = memory.estimate(s)
    assert need.total < 200e6  # a VGA rendered run: well under what any machine has
    memory.check_fits(s)


def _limit_address_space() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))


def test_the_largest_accepted_image_under_an_8_gb_address_space_limit_ends_in_one_line_not_a_signal(tmp_path):
    text = _quick(**{"width = 640": "width = 32767", "height = 480": "height = 32767"}).replace(
        'features = "ideal"', ""
    )
    path = _write(tmp_path, text)
    out = tmp_path / "big.mcap"
    r = subprocess.run(
        [sys.executable, "-m", "vsp", "run", str(path), "--out", str(out)], preexec_fn=_limit_address_space,
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 2, r.stderr  # not a negative (signal) status
    assert len(r.stderr.strip().splitlines()) == 1 and "more than fits here" in r.stderr
    assert not out.exists()


def test_ctrl_c_while_the_native_module_loads_exits_130_with_one_line(tmp_path):
    path = _write(tmp_path, _quick())
    p = subprocess.Popen(
        [sys.executable, "-m", "vsp", "run", str(path), "--out", str(tmp_path / "o.mcap")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 60
    maps = Path(f"/proc/{p.pid}/maps")
    while time.monotonic() < deadline and p.poll() is None:  # until the native module is being mapped
        try:
            if "_core" in maps.read_text():
                break
        except OSError:
            break
        time.sleep(0.001)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "Traceback" not in err
    assert err.strip().splitlines() == ["vsp: interrupted"]


@pytest.mark.parametrize("device", ["99", "rtsp://127.0.0.1:9/none"])
def test_a_camera_that_does_not_open_gives_vsps_line_only(tmp_path, device):
    path = _write(tmp_path, _quick().replace('features = "ideal"', ""))
    r = subprocess.run(
        [sys.executable, "-m", "vsp", "run", str(path), "--camera", device, "--out", str(tmp_path / "o.mcap")],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [f"vsp run: error: camera {device if device == '99' else repr(device)}: "
                                             "OpenCV cannot open it"]
