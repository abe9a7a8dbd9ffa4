"""Convergence atlas (issue 9): outcome classes on runs whose outcome is known, engine-independent results, resume,
and clear errors for bad sweep files."""

from __future__ import annotations

import csv
import importlib.util
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from vsp.atlas import SweepError, loads_sweep
from vsp.atlas.engines import run_sweep
from vsp.atlas.outcome import OutcomeClassifier
from vsp.atlas.runner import COLUMNS, RunOutcome, SweepRunner, run_ideal, teach_goal
from vsp.atlas.sampling import sample_pose
from vsp.atlas.sweep import load_sweep
from vsp.cli import main
from vsp.geometry import pose_error
from vsp.pipeline.loop import ServoLoop
from vsp.scenario import Scenario

# A small seeded sweep: 4 starts x 2 laws x 2 error models (pixel noise exercises the per-run seeds).
SMALL = """
name = "small"
scenario = "default"
seed = 11
[overrides]
gain = 2.0
max_iterations = 120
tolerance_px = 0.5
[poses]
count = 4
distance_m = [0.4, 0.7]
rotation_deg = [0.0, 180.0]
axis_tilt_deg = [0.0, 40.0]
lateral_m = [0.0, 0.04]
[[laws]]
label = "cur"
law = "ibvs"
interaction = "current"
[[laws]]
label = "des"
law = "ibvs"
interaction = "desired"
[[errors]]
label = "none"
[[errors]]
label = "noisy"
pixel_noise_std = 0.2
"""


def _ideal(default_scenario: Scenario, **keys: object) -> Scenario:
    return default_scenario.replace(features="ideal", max_iterations=500, gain=0.5, tolerance_px=0.1, **keys)


def _from(s: Scenario, tu_deg: tuple[float, float, float], t: tuple[float, float, float] = (0.0, 0.0, 0.5)) -> Scenario:
    desired = {"t": list(s.pose.desired.t), "tu_deg": list(s.pose.desired.tu_deg)}
    return s.replace(pose={"initial": {"t": list(t), "tu_deg": list(tu_deg)}, "desired": desired})


def _run(s: Scenario) -> RunOutcome:
    return run_ideal(s, teach_goal(s), s.pose.initial.cMo)


# -- the outcome classifier on runs whose outcome is known ------------------------------------------------------------
def test_small_displacement_converges_below_tolerance(default_scenario: Scenario) -> None:
    s = _ideal(default_scenario)  # the default start: 11 cm and about 25 deg from the goal
    end = _run(s)
    assert end.outcome == "converged"
    assert end.final_error_px < s.tolerance_px
    assert end.final_translation_error_m < 1e-3 and end.final_rotation_error_deg < 0.1
    t0, _ = pose_error(s.pose.initial.cMo, s.pose.desired.cMo)
    assert end.camera_path_length_m >= t0 * (1 - 1e-6)  # never shorter than the straight line


def test_180deg_optical_axis_ibvs_current_retreats_until_diverged(default_scenario: Scenario) -> None:
    # Chaumette 1998 (seed 001): with L(s(t)) the 180 deg rotation about the optical axis makes the camera retreat
    # along it, without rotating; here it passes safety.max_target_distance_m (10 m) within about 40 iterations.
    s = _from(_ideal(default_scenario, interaction="current"), (0.0, 0.0, 180.0))
    end = _run(s)
    assert end.outcome == "diverged"
    assert end.max_target_distance_m > 5.0
    assert end.final_rotation_error_deg == pytest.approx(180.0, abs=1e-6)  # it never turned
    assert end.iterations < 100


def test_180deg_optical_axis_ibvs_desired_advances_until_the_target_leaves_the_image(
    default_scenario: Scenario,
) -> None:
    # With L(s*) the camera moves forward: the target grows until a corner leaves the image (out_of_view = stop) or,
    # when the loop keeps servoing on out-of-view points, until a corner passes behind the camera.
    s = _from(_ideal(default_scenario, interaction="desired"), (0.0, 0.0, 180.0))
    end = _run(s)
    assert end.outcome == "target_lost"
    assert end.min_border_margin_px < 0
    assert end.max_target_distance_m == pytest.approx(0.5, abs=1e-9)  # it only came closer
    end = _run(s.replace(out_of_view="continue"))
    assert end.outcome == "target_lost" and "behind the camera" in end.reason
    assert end.min_border_margin_px == -math.inf


def test_180deg_optical_axis_ibvs_mean_is_singular_and_179deg_converges(default_scenario: Scenario) -> None:
    # The mean interaction matrix (L(s) + L(s*)) / 2 is singular at exactly 180 deg (s = -s* for the centred
    # square): the law refuses to move at the first iteration. One degree less, it converges.
    s = _ideal(default_scenario, interaction="mean")
    end = _run(_from(s, (0.0, 0.0, 180.0)))
    assert end.outcome == "singular" and end.iterations == 1
    assert end.camera_path_length_m == 0.0
    assert _run(_from(s, (0.0, 0.0, 179.0))).outcome == "converged"


@pytest.mark.parametrize("law", ["ibvs-lines", "pbvs", "hybrid", "hybrid-t"])
def test_180deg_optical_axis_lines_pbvs_and_hybrid_rotate_in_place_and_converge(
    default_scenario: Scenario, law: str
) -> None:
    # Seed 001 (Fig. 2.c, 3): with lines the 180 deg case is a pure rotation about the optical axis; PBVS and the
    # 2 1/2 D laws control theta-u directly and do the same. The camera centre does not move.
    s = _from(_ideal(default_scenario, law=law), (0.0, 0.0, 180.0))
    end = _run(s)
    assert end.outcome == "converged"
    assert end.camera_path_length_m < 1e-3
    assert end.max_target_distance_m == pytest.approx(0.5, abs=1e-3)
    # far from the local-minimum threshold all along: |v| / (gain |e|) stays of the order of the depth
    assert end.min_velocity_ratio > 0.1


def test_ibvs_current_stops_in_a_local_minimum_that_ibvs_desired_escapes(default_scenario: Scenario) -> None:
    # Seed 001, Section 2.2 (Fig. 4 and 5): with four points and L(s(t)) the camera can stop (v = 0) far from the
    # goal with s != s*; from the same start L(s*) reaches the global minimum. Here the goal sees the square tilted by
    # 54 deg about y; the start is tilted 20 deg the other way. IBVS on L(s(t)) settles near the mirror-tilted pose,
    # whose image differs from s* by about 40 px (a stationary point, found by solving L(s)^T (s - s*) = 0).
    goal = {"t": [-0.0125, 0.024, 0.434], "tu_deg": [-2.08, 54.03, -7.95]}
    start = {"t": [0.0, 0.0, 0.5], "tu_deg": [0.0, -20.0, 0.0]}
    s = _ideal(default_scenario).replace(gain=1.0, max_iterations=1000, pose={"initial": start, "desired": goal})
    stuck = _run(s.replace(interaction="current"))
    assert stuck.outcome == "local_minimum"
    assert stuck.final_error_px > 30.0
    assert stuck.final_rotation_error_deg > 90.0
    assert stuck.min_velocity_ratio < 1e-2
    escaped = _run(s.replace(interaction="desired"))
    assert escaped.outcome == "converged"
    assert escaped.final_rotation_error_deg < 0.5


def test_max_iterations_when_the_run_is_too_short(default_scenario: Scenario) -> None:
    s = _ideal(default_scenario).replace(max_iterations=20)
    end = _run(s)
    assert end.outcome == "max_iterations" and end.iterations == 20
    assert end.final_error_px > s.tolerance_px


def test_classifier_local_minimum_needs_a_stopped_camera_for_patience_iterations() -> None:
    c = OutcomeClassifier(tolerance_px=0.1, max_target_distance_m=10.0, gain=0.5, local_minimum_ratio=1e-2,
                          local_minimum_patience=3)
    args = dict(in_front=True, in_image=True, stop_out_of_view=True, law_status="ok", error_px=5.0, error_norm=0.01)
    # |v| / (gain |e|) = 1e-5 / 5e-3 = 2e-3 < 1e-2: slow, but a regular step (ratio 1) resets the count
    assert c.before_motion(**args, speed=1e-5) is None
    assert c.before_motion(**args, speed=1e-5) is None
    assert c.before_motion(**args, speed=5e-3) is None
    assert c.before_motion(**args, speed=1e-5) is None
    assert c.before_motion(**args, speed=1e-5) is None
    assert c.before_motion(**args, speed=1e-5) == "local_minimum"
    # a slow camera that speeds up (a planned trajectory leaving with zero velocity) is not stuck
    c = OutcomeClassifier(tolerance_px=0.1, max_target_distance_m=10.0, gain=0.5, local_minimum_ratio=1e-2,
                          local_minimum_patience=3)
    assert [c.before_motion(**args, speed=k * 1e-6) for k in range(20)] == [None] * 20
    # ... until it stops speeding up: then the speed is below its value patience - 1 iterations before
    assert [c.before_motion(**args, speed=2e-5 * 0.9**k) for k in range(3)] == [None, "local_minimum", "local_minimum"]
    # below tolerance a slow camera is a converged one; a refusing law is singular whatever the error
    assert c.before_motion(**{**args, "error_px": 0.05}, speed=0.0) == "converged"
    assert c.before_motion(**{**args, "law_status": "singular"}, speed=0.0) == "singular"
    assert c.before_motion(**{**args, "in_front": False}, speed=1.0) == "target_lost"
    assert c.after_motion(10.5) == "diverged" and c.after_motion(float("nan")) == "diverged"
    assert c.after_motion(9.0) is None


def test_lean_runner_reproduces_the_servo_loop(default_scenario: Scenario) -> None:
    # Same start, law, errors and noise seed: the atlas runner and ServoLoop give the same run.
    sweep = loads_sweep(SMALL)
    runner = SweepRunner(sweep)
    for index in range(sweep.n_runs):
        row = runner.run(index)
        summary = ServoLoop(runner.scenario_for(index)).run()
        assert summary.status == row["outcome"], index  # one vocabulary
        assert summary.iterations == row["iterations"], index
        assert summary.camera_path_length_m == pytest.approx(row["camera_path_length_m"], rel=1e-9, abs=1e-12)
        if row["outcome"] != "target_lost":
            assert summary.final_error_px == pytest.approx(row["final_error_px"], rel=1e-9, abs=1e-9)


# -- sampling ----------------------------------------------------------------------------------------------------------
def test_sampled_starts_have_the_requested_rotation_and_distance_and_do_not_depend_on_order() -> None:
    sweep = loads_sweep(SMALL.replace("count = 4", "count = 50"))
    runner = SweepRunner(sweep)
    cdMo = runner.cdMo
    centroid = runner.target.points.mean(axis=0)
    def pose(i: int):  # type: ignore[no-untyped-def]
        return sample_pose(sweep.poses, i, sweep.seed, cdMo, runner.target.points, runner.true_intrinsics)

    forward = [pose(i) for i in range(50)]
    for p in forward:
        assert p.valid
        _, angle = pose_error(p.cMo, cdMo)
        assert angle == pytest.approx(p.rotation_deg, abs=1e-6)
        c = p.cMo[:3, :3] @ centroid + p.cMo[:3, 3]
        assert c[2] == pytest.approx(p.distance_m, abs=1e-9)
        assert np.hypot(c[0], c[1]) <= 0.04 + 1e-9
        assert 0.0 <= p.tilt_deg <= 40.0 + 1e-9
    assert np.array_equal(pose(37).cMo, forward[37].cMo)  # drawn alone, pose 37 is the same


def test_grid_sampling_covers_every_grid_value() -> None:
    text = SMALL.replace("count = 4", "sampling = \"grid\"\ndistance_steps = 3\nrotation_steps = 5\nrepeats = 2")
    sweep = loads_sweep(text)
    runner = SweepRunner(sweep)
    poses = [runner.pose(i) for i in range(sweep.poses.n_poses)]
    assert sweep.poses.n_poses == 30
    assert sorted({round(p.distance_m, 9) for p in poses}) == [0.4, 0.55, 0.7]
    assert sorted({round(p.rotation_deg, 9) for p in poses}) == [0.0, 45.0, 90.0, 135.0, 180.0]


# -- engines, resume ---------------------------------------------------------------------------------------------------
def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "results.csv", newline="") as f:
        return sorted(csv.DictReader(f), key=lambda r: int(r["run"]))


def test_results_are_identical_for_one_worker_several_workers_and_ray(tmp_path: Path) -> None:
    sweep = loads_sweep(SMALL)
    run_sweep(sweep, tmp_path / "serial", workers=1, progress=False)
    run_sweep(sweep, tmp_path / "pool", workers=2, progress=False, chunk_size=3)
    serial, pool = _rows(tmp_path / "serial"), _rows(tmp_path / "pool")
    assert len(serial) == sweep.n_runs == 16
    assert serial == pool
    assert {r["outcome"] for r in serial} >= {"converged"}
    pytest.importorskip("ray")
    # Ray 2.x has no local_mode any more ("local_mode is no longer supported"): "local" starts a private one-node
    # Ray instance on this machine, with worker processes of its own. It runs through `vsp sweep` in a child process:
    # a Ray runtime started inside the test process leaves its threads and its own crash handlers there, which then
    # hide any later crash of the suite (no traceback at all).
    sweep_file = tmp_path / "small.toml"
    sweep_file.write_text(SMALL)
    done = subprocess.run(
        [sys.executable, "-m", "vsp", "sweep", str(sweep_file), "--out", str(tmp_path / "ray"), "--workers", "2",
         "--ray", "local", "--chunk-size", "5", "--no-plots", "--quiet"],
        capture_output=True, text=True, timeout=600,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    assert _rows(tmp_path / "ray") == serial


def test_resume_after_an_interruption_runs_only_the_missing_runs(tmp_path: Path) -> None:
    sweep = loads_sweep(SMALL)
    _, first = run_sweep(sweep, tmp_path / "a", workers=1, progress=False, limit=5)
    assert sorted(first.ran) == [0, 1, 2, 3, 4]
    _, second = run_sweep(sweep, tmp_path / "a", workers=2, progress=False)
    assert set(second.ran).isdisjoint(first.ran)
    assert sorted(first.ran + second.ran) == list(range(sweep.n_runs))
    _, third = run_sweep(sweep, tmp_path / "a", workers=1, progress=False)
    assert third.ran == []
    run_sweep(sweep, tmp_path / "fresh", workers=1, progress=False)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "fresh")


def test_a_torn_last_line_is_dropped_and_only_its_run_redone(tmp_path: Path) -> None:
    sweep = loads_sweep(SMALL)
    run_sweep(sweep, tmp_path, workers=1, progress=False)
    path = tmp_path / "results.csv"
    data = path.read_bytes()
    lines = data.splitlines(keepends=True)
    torn_run = int(lines[-1].split(b",")[0])
    path.write_bytes(b"".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])  # a crash in the middle of a write
    _, report = run_sweep(sweep, tmp_path, workers=1, progress=False)
    assert report.ran == [torn_run]
    assert path.read_bytes() == data  # the redone run wrote the same row again


def test_a_failing_run_is_named_and_the_finished_runs_are_kept(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import vsp.atlas.runner as runner_module
    from vsp.atlas.engines import RunError

    sweep = loads_sweep(SMALL)
    make_law = runner_module.make_law

    def flaky(scenario, goal):  # type: ignore[no-untyped-def]
        law = make_law(scenario, goal)
        if scenario.errors.seed == SweepRunner(sweep).run_seed(6):
            law.compute = lambda obs, t: 1 / 0  # type: ignore[method-assign]
            law.compute_batch = lambda obs, t, state: 1 / 0  # the batched form of the same law
        return law

    monkeypatch.setattr(runner_module, "make_law", flaky)
    with pytest.raises(RunError, match=r"run 6 \(pose 1, law 'des', errors 'none'\) failed: ZeroDivisionError"):
        run_sweep(sweep, tmp_path, workers=1, progress=False, chunk_size=2)
    assert sorted(int(r["run"]) for r in _rows(tmp_path)) == [0, 1, 2, 3, 4, 5]


def test_results_of_another_sweep_are_not_mixed_in(tmp_path: Path) -> None:
    run_sweep(loads_sweep(SMALL), tmp_path, workers=1, progress=False, limit=1)
    with pytest.raises(SweepError, match="another sweep"):
        run_sweep(loads_sweep(SMALL.replace("seed = 11", "seed = 12")), tmp_path, workers=1, progress=False)


def test_vsp_sweep_writes_results_summary_report_and_plots(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "smoke"
    assert main(["sweep", "smoke", "--out", str(out), "--workers", "1", "--quiet", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    sweep = load_sweep("smoke")
    assert summary["runs_done"] == sweep.n_runs == 24
    for g in summary["groups"]:
        assert sum(g["outcomes"].values()) + g["invalid_starts"] == 6
    with open(out / "results.csv", newline="") as f:
        assert tuple(next(csv.reader(f))) == COLUMNS
    for name in ("sweep.json", "summary.json", "report.md", "success_rate.png", "outcomes.png", "path_length.png"):
        assert (out / name).stat().st_size > 0, name
    if importlib.util.find_spec("pyarrow") is not None:
        import pyarrow.parquet as pq

        table = pq.read_table(out / "results.parquet")
        assert table.column_names == list(COLUMNS) and table.num_rows == 24
        assert table.column("run").to_pylist() == list(range(24))


# -- bad sweep files ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "change, message",
    [
        (("seed = 11", "seed = 11\nspeed = 3"), r"speed: unknown key \(known keys here: errors, laws, name"),
        (("count = 4", "count = 0"), r"poses\.count: must be > 0"),
        (("rotation_deg = [0.0, 180.0]", "rotation_deg = [0.0, 270.0]"), r"poses\.rotation_deg\[1\]: must be <= 180"),
        (("distance_m = [0.4, 0.7]", "distance_m = [0.7, 0.4]"), r"poses\.distance_m: lower bound 0\.7 is above"),
        (("distance_m = [0.4, 0.7]", "distance_m = [0.4]"), r"poses\.distance_m: must have 2 elements"),
        (("interaction = \"desired\"", "interaction = \"avg\""), r"laws\[1\]\.interaction: must be one of"),
        (("label = \"des\"", "label = \"cur\""), r"laws\[1\]\.label: duplicate label 'cur'"),
        (("pixel_noise_std = 0.2", "pixel_noise_std = -1.0"), r"errors\[1\]\.pixel_noise_std: must be >= 0"),
        (("pixel_noise_std = 0.2", "seed = 3"), r"errors\[1\]\.seed: noise seeds are derived"),
        (("pixel_noise_std = 0.2", "focal = 3"), r"errors\[1\]\.focal: unknown key"),
        (("gain = 2.0", "gain = -2.0"), r"overrides\.gain: must be > 0"),
        (("gain = 2.0", "features = \"rendered\""), r"overrides\.features: the atlas runs ideal-feature runs only"),
        (("scenario = \"default\"", "scenario = \"nope\""), r"scenario: nope: no such scenario"),
        (("count = 4", "count = 4\ndistance_steps = 3"), r"poses\.distance_steps: steps only apply"),
        (("name = \"small\"", ""), r"name: missing key"),
    ],
)
def test_bad_sweep_files_get_errors_naming_the_key(change: tuple[str, str], message: str) -> None:
    old, new = change
    assert old in SMALL
    with pytest.raises(SweepError, match=message):
        loads_sweep(SMALL.replace(old, new, 1), source="bad.toml")


def test_a_sweep_without_laws_or_with_broken_toml_is_refused() -> None:
    no_laws = SMALL[: SMALL.index("[[laws]]")]
    with pytest.raises(SweepError, match=r"laws: missing key"):
        loads_sweep(no_laws)
    with pytest.raises(SweepError, match=r"not valid TOML"):
        loads_sweep("name = ")


def test_a_law_not_implemented_is_an_error_or_skipped_on_request(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("vsp.atlas.sweep.available_laws", lambda: ["ibvs"])
    text = SMALL.replace("law = \"ibvs\"\ninteraction = \"desired\"", "law = \"pbvs\"")
    with pytest.raises(SweepError, match=r"laws\[1\]\.law: 'pbvs' is not implemented"):
        loads_sweep(text)
    sweep = loads_sweep("on_missing_law = \"skip\"\n" + text)
    assert [v.label for v in sweep.laws] == ["cur"] and sweep.skipped_laws == ("des",)


def test_cli_reports_a_bad_sweep_file_in_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text(SMALL.replace("count = 4", "count = -4"))
    assert main(["sweep", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "poses.count: must be > 0" in err and str(bad) in err and "Traceback" not in err


def test_after_a_ray_sweep_a_crash_of_the_process_still_prints_its_python_traceback(tmp_path: Path) -> None:
    """ray.init replaces Python's fault handler and leaves its own after shutdown (a later segfault then prints
    nothing); run_sweep puts Python's back. The child process sweeps on Ray, then dereferences a null pointer."""
    pytest.importorskip("ray")
    sweep_file = tmp_path / "small.toml"
    sweep_file.write_text(SMALL)
    code = (
        "import ctypes, faulthandler\n"
        "faulthandler.enable()\n"
        "from vsp.atlas import loads_sweep\n"
        "from vsp.atlas.engines import run_sweep\n"
        f"run_sweep(loads_sweep(open({str(sweep_file)!r}).read()), {str(tmp_path / 'ray')!r}, workers=1, "
        "ray='local', progress=False, limit=2)\n"
        "ctypes.string_at(0)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert done.returncode == -11  # SIGSEGV
    assert "Fatal Python error: Segmentation fault" in done.stderr and "string_at" in done.stderr


def test_a_sweep_of_a_target_on_several_planes_is_refused_naming_the_scenario():
    from vsp.atlas.sweep import SweepError, loads_sweep

    text = """
name = "box"
scenario = "paper:pbvs-box"
seed = 1
[poses]
count = 2
distance_m = [0.4, 0.9]
rotation_deg = [0.0, 120.0]
axis_tilt_deg = [0.0, 40.0]
[[laws]]
label = "p"
law = "pbvs"
"""
    with pytest.raises(SweepError, match="'paper:pbvs-box' .* several planes; the atlas runs planar targets only"):
        loads_sweep(text)
