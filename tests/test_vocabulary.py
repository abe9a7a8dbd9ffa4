"""One vocabulary: the atlas names its outcomes with ``vsp run``'s statuses; results written with the old names
(``left_image``, ``iteration_limit``) resume and are counted under the new ones."""

from __future__ import annotations

import json
from pathlib import Path

from vsp.atlas import loads_sweep
from vsp.atlas.engines import run_sweep
from vsp.atlas.outcome import OUTCOMES, RENAMED, canonical_outcome
from vsp.atlas.results import ResultStore, summarize

#: Runs that reach each of converged, target_lost and max_iterations.
SWEEP = """
name = "words"
scenario = "default"
seed = 3
[overrides]
gain = 1.0
max_iterations = 15
tolerance_px = 0.5
[poses]
count = 6
distance_m = [0.3, 0.8]
rotation_deg = [0.0, 180.0]
axis_tilt_deg = [0.0, 90.0]
lateral_m = [0.0, 0.1]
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
"""

RUN_STATUSES = {"converged", "max_iterations", "target_lost", "singular", "diverged", "end_of_stream",
                "max_duration", "interrupted"}


def test_atlas_outcomes_are_the_run_statuses_except_the_atlas_only_local_minimum():
    assert set(OUTCOMES) - RUN_STATUSES == {"local_minimum"}
    assert RENAMED == {"left_image": "target_lost", "iteration_limit": "max_iterations"}
    assert canonical_outcome("left_image") == "target_lost" and canonical_outcome("converged") == "converged"


def test_old_outcome_names_resume_under_the_new_ones(tmp_path: Path):
    sweep = loads_sweep(SWEEP)
    run_sweep(sweep, tmp_path, workers=1, progress=False)
    csv = tmp_path / "results.csv"
    new = csv.read_text()
    assert "target_lost" in new and "max_iterations" in new  # the sweep reaches both renamed classes
    old = new.replace(",target_lost,", ",left_image,").replace(",max_iterations,", ",iteration_limit,")
    assert old != new
    csv.write_text(old)  # as an earlier vsp wrote it
    _, report = run_sweep(sweep, tmp_path, workers=1, progress=False)
    assert report.ran == []  # nothing redone: the old rows count
    rows = ResultStore(tmp_path, sweep).rows()
    assert {r["outcome"] for r in rows} <= set(OUTCOMES) | {"invalid_start"}
    counts = json.dumps(summarize(sweep, rows, {}))
    assert "left_image" not in counts and "iteration_limit" not in counts and "target_lost" in counts


def test_a_run_whose_target_passes_behind_the_camera_says_so_as_the_atlas_does():
    """IBVS with L(s*) from a 180 deg roll, out-of-view points kept: the camera moves forward until a corner passes
    behind it; vsp run and the atlas's runner both end with target_lost and the same reason."""
    from vsp.atlas.runner import run_ideal, teach_goal
    from vsp.pipeline.loop import ServoLoop
    from vsp.scenario import load_scenario
    from vsp.scenarios import resolve

    s = load_scenario(resolve("default")).replace(
        features="ideal", max_iterations=500, gain=0.5, tolerance_px=0.1, interaction="desired",
        out_of_view="continue", pose={"initial": {"t": [0.0, 0.0, 0.5], "tu_deg": [0.0, 0.0, 180.0]},
                                      "desired": {"t": [0.0, 0.0, 0.5], "tu_deg": [0.0, 0.0, 0.0]}})
    summary = ServoLoop(s).run()
    atlas = run_ideal(s, teach_goal(s), s.pose.initial.cMo)
    assert summary.status == atlas.outcome == "target_lost"
    assert summary.reason == atlas.reason == "a target point is behind the camera"
