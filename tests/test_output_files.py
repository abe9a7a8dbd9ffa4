"""Output files are never lost or clobbered: a refused command creates and changes nothing, an existing file is
replaced only with --force (and stays intact until the new recording has its first frame), a second writer of the
same output refuses, and a default path built from a scenario name stays under out/."""

from __future__ import annotations

import hashlib
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from vsp.cli import main
from vsp.recorder.mcap_recorder import Recorder
from vsp.recorder.output import OutputError, OutputFile, check_output, default_output
from vsp.recorder.validate import scan
from vsp.scenarios import resolve

DEFAULT = resolve("default").read_text()


def _variant(name: str, features: str = "ideal", iterations: int = 5, **replace: str) -> str:
    """The default scenario, renamed, with ``features`` and ``max_iterations`` set and text replaced."""
    text = DEFAULT.replace('name = "default"', f'name = "{name}"\nfeatures = "{features}"')
    text = text.replace("max_iterations = 600", f"max_iterations = {iterations}")
    for old, new in replace.items():
        assert old in text, old
        text = text.replace(old, new)
    return text


QUICK = _variant("quick")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.fixture
def scenario(tmp_path: Path) -> Path:
    p = tmp_path / "quick.toml"
    p.write_text(QUICK)
    return p


@pytest.fixture
def existing(tmp_path: Path) -> Path:
    """A file at the output path that must survive."""
    p = tmp_path / "run.mcap"
    p.write_bytes(b"precious data that is not to be lost\n" * 100)
    return p


def test_an_existing_output_is_refused_without_force_and_left_as_it_was(scenario, existing, tmp_path, capsys):
    before = _digest(existing), _listing(tmp_path)
    assert main(["run", str(scenario), "--out", str(existing)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(existing) in err[0] and "--force" in err[0]
    assert (_digest(existing), _listing(tmp_path)) == before


def test_with_force_the_existing_output_is_replaced_by_a_valid_recording(scenario, existing, tmp_path):
    assert main(["run", str(scenario), "--out", str(existing), "--force", "--json"]) in (0, 1)
    assert scan(existing).ok
    assert _listing(tmp_path) == sorted(["quick.toml", "run.mcap"])  # no temporary file left


@pytest.mark.parametrize("force", [False, True])
def test_a_run_refused_when_the_law_is_built_leaves_no_file_and_names_the_scenario(tmp_path, existing, force, capsys):
    bad = tmp_path / "pbvs.toml"
    bad.write_text(_variant("pbvs", **{'law = "ibvs"': 'law = "pbvs"\ndepth = "desired"'}))
    before = _digest(existing), _listing(tmp_path)
    new = tmp_path / "new.mcap"
    argv = ["run", str(bad), "--out", str(new)]
    assert main(argv + (["--force"] if force else [])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "depth" in err[0]
    assert not new.exists()
    assert main(["run", str(bad), "--out", str(existing), "--force"]) == 2
    assert (_digest(existing), _listing(tmp_path)) == before


def test_a_desired_view_too_small_to_teach_from_leaves_an_existing_file_intact(tmp_path, existing, capsys):
    bad = tmp_path / "far.toml"
    bad.write_text(_variant("far", features="rendered", **{"t = [0.0, 0.0, 0.5]": "t = [0.0, 0.0, 9.0]"}))
    before = _digest(existing), _listing(tmp_path)
    assert main(["run", str(bad), "--out", str(existing), "--force"]) == 2
    assert "pose.desired" in capsys.readouterr().err
    assert (_digest(existing), _listing(tmp_path)) == before


def test_an_image_folder_with_an_unreadable_image_leaves_no_recording(tmp_path, capsys):
    import cv2

    folder = tmp_path / "frames"
    folder.mkdir()
    cv2.imwrite(str(folder / "000.png"), np.full((480, 640), 128, np.uint8))
    (folder / "001.png").write_bytes(b"not a png")
    scenario = tmp_path / "s.toml"
    scenario.write_text(_variant("s", features="rendered"))
    out = tmp_path / "out" / "s.mcap"
    assert main(["run", str(scenario), "--images", str(folder), "--out", str(out)]) == 2
    assert "001.png" in capsys.readouterr().err
    assert not out.exists() and not out.parent.exists()  # not even the folder it would have made


def test_the_old_file_stays_intact_until_the_new_recording_has_its_first_frame(tmp_path, existing):
    before = _digest(existing)
    rec = Recorder(existing, force=True)
    rec.write_json("/vsp/scenario", 0, {"scenario": {}})  # not a frame yet
    assert _digest(existing) == before
    rec.write_json("/vsp/features", 1, {"frame": 0})  # the first frame: the new recording takes the place
    assert _digest(existing) != before
    rec.close()
    assert _listing(tmp_path) == ["run.mcap"]


def test_a_recorder_aborted_before_its_first_frame_leaves_nothing(tmp_path, existing):
    before = _digest(existing), _listing(tmp_path)
    rec = Recorder(existing, force=True)
    rec.write_json("/vsp/scenario", 0, {"scenario": {}})
    rec.abort()
    assert (_digest(existing), _listing(tmp_path)) == before
    fresh = tmp_path / "deep" / "er" / "new.mcap"
    Recorder(fresh).abort()
    assert not (tmp_path / "deep").exists()


def test_a_second_writer_of_the_same_output_refuses(tmp_path):
    out = tmp_path / "busy.mcap"
    first = OutputFile(out)
    first.open()
    with pytest.raises(OutputError, match="being written by another vsp run"):
        OutputFile(out, force=True)
    first.commit()  # now in place, still locked by the first writer
    with pytest.raises(OutputError, match="being written by another vsp run"):
        check_output(out, force=True)
    first.close()
    check_output(out, force=True)  # free again


def test_two_runs_on_one_output_at_once_leave_one_valid_recording(scenario, tmp_path):
    out = tmp_path / "both.mcap"
    codes: list[int] = []
    barrier = threading.Barrier(2)

    def run() -> None:
        barrier.wait()
        codes.append(main(["run", str(scenario), "--out", str(out), "--json"]))

    threads = [threading.Thread(target=run) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(codes)[1] == 2 and sorted(codes)[0] in (0, 1)
    assert scan(out).ok


@pytest.mark.parametrize("name", ["../../x", "/etc/passwd", "a\x00b", "..", "", "tag/../../../up"])
def test_a_default_output_from_the_scenario_name_stays_under_out(name):
    p = default_output(name)
    assert p.parent == Path("out") and "\x00" not in str(p) and not p.name.startswith(".")
    assert os.path.normpath(p).startswith("out" + os.sep)


def test_a_scenario_name_with_path_separators_writes_under_out(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "evil.toml").write_text(QUICK.replace('name = "quick"', 'name = "../../escape"'))
    assert main(["run", "evil.toml", "--json"]) in (0, 1)
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["_.._escape.mcap"]
    assert not (tmp_path.parent.parent / "escape.mcap").exists()


@pytest.mark.parametrize(
    "out, message",
    [("/dev/full", "exists"), ("DIR", "is a directory"), ("a\x00b.mcap", "NUL byte"),
     ("FILE/x.mcap", "Not a directory")],
)
def test_an_output_that_cannot_be_written_is_refused_in_one_line_naming_it(scenario, tmp_path, out, message, capsys):
    (tmp_path / "DIR").mkdir()
    (tmp_path / "FILE").write_text("x")
    out = out.replace("DIR", str(tmp_path / "DIR")).replace("FILE", str(tmp_path / "FILE"))
    before = _listing(tmp_path)
    assert main(["run", str(scenario), "--out", out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and (out.split("\x00")[0] in err[0]), err
    assert _listing(tmp_path) == before


def test_dev_full_with_force_is_refused_as_not_a_regular_file(scenario, capsys):
    assert main(["run", str(scenario), "--out", "/dev/full", "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/dev/full" in err[0] and "not a regular file" in err[0]


@pytest.fixture(scope="module")
def rendered_recording(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("rendered")
    scenario = folder / "r.toml"
    scenario.write_text(_variant("r", features="rendered", iterations=3))
    out = folder / "r.mcap"
    assert main(["run", str(scenario), "--out", str(out), "--json"]) in (0, 1)
    return out


@pytest.mark.parametrize("command", ["recover", "replay"])
def test_recover_and_replay_out_keep_the_same_rules(rendered_recording, tmp_path, existing, command, capsys):
    argv = [command, str(rendered_recording)] + ([str(existing)] if command == "recover" else ["--out", str(existing)])
    before = _digest(existing), _listing(tmp_path)
    assert main(argv + ["--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(existing) in err[0] and "--force" in err[0]
    assert (_digest(existing), _listing(tmp_path)) == before
    assert main(argv + ["--json", "--force"]) == 0
    assert scan(existing).ok and _listing(tmp_path) == before[1]


def test_a_second_sweep_on_the_same_results_folder_refuses(tmp_path):
    """The documented exception: a sweep resumes into its own folder, under a lock that a second sweep meets."""
    import subprocess
    import sys

    from vsp.atlas.results import ResultStore
    from vsp.atlas.sweep import SweepError, load_sweep

    sweep = load_sweep("smoke")
    folder = tmp_path / "atlas"
    folder.mkdir()
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from vsp.recorder.output import FolderLock; "
         f"FolderLock({str(folder)!r}, 'sweep'); print('held', flush=True); time.sleep(60)"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline().strip() == "held"
        with pytest.raises(SweepError, match="another vsp sweep is writing in this folder"):
            ResultStore(folder, sweep)
    finally:
        holder.kill()
        holder.wait()
    store = ResultStore(folder, sweep)  # free again: the same sweep resumes there
    again = ResultStore(folder, sweep)  # and one process may open its own folder twice
    again.close()
    store.close()


def test_reproduce_regenerates_the_docs_it_owns_only_with_force(tmp_path, capsys):
    doc = tmp_path / "reproductions.md"
    doc.write_text("# the document as it was\n")
    before = _digest(doc), _listing(tmp_path)
    assert main(["reproduce", "--claims", "1", "--out", str(tmp_path), "--quick"]) == 2
    line = capsys.readouterr().err.strip().splitlines()
    assert len(line) == 1 and str(doc) in line[0] and "--force" in line[0]
    assert (_digest(doc), _listing(tmp_path)) == before
