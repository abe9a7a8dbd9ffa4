"""Property: whatever scenario file and command line, ``vsp run`` ends with exit 0/1 and a valid recording, or with
exit 2, one line on stderr and no file created or changed; never a traceback (exit 3), never a signal.

Scenario files are the default scenario with generated changes (keys set to valid, out-of-range, wrong-typed and
non-finite values; the text cut, prefixed with a BOM or garbage); command lines add --out variants (new file, new
folder, an existing file with and without --force, a directory, a path under a file), --max-duration and --json. Runs
use ideal features and a few iterations, in process (``main(argv)``), so that a hundred cases take seconds; a few
go through a real process to see the exit status a signal would give.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vsp.cli import main
from vsp.recorder.validate import scan
from vsp.scenarios import resolve

DEFAULT = resolve("default").read_text()
#: More examples for a longer search: ``VSP_PROPERTY_SCALE=20`` (docs/reliability.md gives the figures).
SCALE = max(1, int(os.environ.get("VSP_PROPERTY_SCALE", "1")))

_NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["0", "-1", "1e300", "-1e300", "nan", "inf", "1e-300", "2.5", "1000", "1001"]),
    st.integers(-10, 10_000).map(str),
)
_VALUES = st.one_of(
    _NUMBERS.map(str),
    st.sampled_from(['"ibvs"', '"pbvs"', '"hybrid"', '"planned"', '"telepathy"', '""', "true", "[]", "[1, 2]", "{}"]),
)
#: (key as written in the default file's text, its line's prefix) -> a new value.
_KEYS = ["gain", "max_iterations", "tolerance_px", "law", "width", "height", "px", "py", "u0", "v0", "rate_hz"]
_EXTRA = st.sampled_from([
    "", "", "", "", "", 'depth = "desired"', 'depth = "homography"', 'interaction = "mean"', 'interaction = "sideways"',
    "[errors]\npixel_noise_std = 0.5", "[errors]\ndepth_factor = -1", "[safety]\nmax_condition_number = 1",
    "[planning]\nmargin_px = 1e9", "unknown_key = 3", '[pose]\ninitial = { t = [0.0, 0.0, -1.0] }',
])


@st.composite
def scenario_texts(draw: st.DrawFn) -> bytes:
    text = DEFAULT.replace('name = "default"', 'name = "prop"\nfeatures = "ideal"')
    text = text.replace("max_iterations = 600", f"max_iterations = {draw(st.integers(1, 4))}")
    lines = text.splitlines()
    n_changes = draw(st.sampled_from([0, 0, 0, 1, 1, 2, 3]))  # about half the files keep every key valid
    for key in draw(st.lists(st.sampled_from(_KEYS), min_size=n_changes, max_size=n_changes, unique=True)):
        value = draw(_VALUES)
        lines = [f"{key} = {value}" if line.split("=")[0].strip() == key else line for line in lines]
    extra = draw(_EXTRA)
    if extra.startswith("["):
        section, _, body = extra.partition("\n")
        # a section the file already has is extended in place; TOML refuses a table defined twice
        lines = [line + ("\n" + body if line.strip() == section else "") for line in lines]
        if section not in text:
            lines.append(extra)
    elif extra:
        lines.insert(3, extra)
    data = "\n".join(lines).encode()
    damage = draw(st.sampled_from(["none"] * 7 + ["cut", "bom", "garbage"]))
    if damage == "cut":
        data = data[: draw(st.integers(0, len(data)))]
    elif damage == "bom":
        data = b"\xef\xbb\xbf" + data
    elif damage == "garbage":
        data = draw(st.binary(max_size=16)) + data
    return data


@st.composite
def plausible_texts(draw: st.DrawFn) -> bytes:
    """Scenario files a user would write: every value in range (the law may still refuse a combination)."""
    text = DEFAULT.replace('name = "default"', 'name = "prop"\nfeatures = "ideal"')
    text = text.replace("max_iterations = 600", f"max_iterations = {draw(st.integers(1, 4))}")
    law = draw(st.sampled_from(["ibvs", "ibvs-lines", "pbvs", "hybrid", "hybrid-t", "planned"]))
    gain = draw(st.floats(0.01, 1000.0))
    interaction = draw(st.sampled_from(["current", "desired", "mean"]))
    text = text.replace('law = "ibvs"', f'law = "{law}"\ninteraction = "{interaction}"')
    text = text.replace("gain = 0.8", f"gain = {gain!r}")
    return text.encode()


_OUTS = st.sampled_from(["new", "new", "new-folder", "existing", "existing-force", "directory", "under-a-file",
                         "default", "default"])


def _listing(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
        for p in sorted(folder.rglob("*"))
    }


def _case(folder: Path, scenario: bytes, out_kind: str, extra: list[str]) -> tuple[list[str], Path | None]:
    path = folder / "s.toml"
    path.write_bytes(scenario)
    (folder / "existing.mcap").write_bytes(b"a file that must survive\n")
    (folder / "a-directory").mkdir()
    (folder / "a-file").write_text("x")
    out: Path | None = {
        "new": folder / "new.mcap",
        "new-folder": folder / "deep" / "er" / "new.mcap",
        "existing": folder / "existing.mcap",
        "existing-force": folder / "existing.mcap",
        "directory": folder / "a-directory",
        "under-a-file": folder / "a-file" / "x.mcap",
        "default": None,
    }[out_kind]
    argv = ["run", str(path)] + (["--out", str(out)] if out is not None else [])
    if out_kind == "existing-force":
        argv.append("--force")
    return argv + extra, out


def _check(folder: Path, code: int, out: Path | None, err: str, before: dict[str, str]) -> None:
    assert "Traceback" not in err, err
    assert code in (0, 1, 2), (code, err)
    if code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("vsp run: error: "), err
        assert _listing(folder) == before, "a refused run changed the folder"
        return
    recording = out if out is not None else folder / "out" / "prop.mcap"
    report = scan(recording)
    assert report.ok, report.problems


_EXTRA_ARGS = st.lists(st.sampled_from([["--json"], ["--max-duration", "0.5"], ["--max-duration", "-1"]]),
                       max_size=2).map(lambda xs: [a for x in xs for a in x])


@settings(max_examples=60 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario=scenario_texts(), out_kind=_OUTS, extra=_EXTRA_ARGS)
def test_every_run_ends_in_a_valid_recording_or_one_line_and_no_change(scenario, out_kind, extra):
    with tempfile.TemporaryDirectory(prefix="vsp-prop-") as d:
        folder = Path(d)
        argv, out = _case(folder, scenario, out_kind, extra)
        before = _listing(folder)
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.chdir(folder), contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = main(argv)
        _check(folder, code, out, stderr.getvalue(), before)


@settings(max_examples=25 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario=plausible_texts(), out_kind=st.sampled_from(["new", "new-folder", "existing-force", "default"]))
def test_plausible_scenarios_record_or_refuse_cleanly(scenario, out_kind):
    with tempfile.TemporaryDirectory(prefix="vsp-prop-") as d:
        folder = Path(d)
        argv, out = _case(folder, scenario, out_kind, ["--json"])
        before = _listing(folder)
        stdout, stderr = io.StringIO(), io.StringIO()
        with contextlib.chdir(folder), contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
            code = main(argv)
        _check(folder, code, out, stderr.getvalue(), before)


@settings(max_examples=4 * SCALE, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario=scenario_texts(), out_kind=_OUTS)
def test_in_a_real_process_no_case_ends_by_a_signal(scenario, out_kind):
    with tempfile.TemporaryDirectory(prefix="vsp-prop-") as d:
        folder = Path(d)
        argv, out = _case(folder, scenario, out_kind, [])
        before = _listing(folder)
        r = subprocess.run([sys.executable, "-m", "vsp", *argv], cwd=folder, capture_output=True, text=True,
                           timeout=300)
        assert r.returncode >= 0, f"ended by signal {-r.returncode}"
        _check(folder, r.returncode, out, r.stderr, before)
