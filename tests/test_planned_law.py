"""Law ``planned`` (Mezouar & Chaumette 2000, seed 002): on displacements where PBVS and IBVS lose the image it
converges keeping every point the margin inside the image, in ideal and rendered modes, with exact and wrong
calibration; the plan is made at the first frame; plans and tracking errors are recorded."""

from __future__ import annotations

import json

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from vsp.geometry import homogeneous, inverse, pose_from_tu, thetau_from_rotation
from vsp.pipeline import ServoLoop, run_scenario
from vsp.recorder import schemas, topics
from vsp.scenario import PoseSection, PoseSpec, Scenario

MARGIN_PX = 10.0
# 15 cm and 150 deg away (mostly about the optical axis), one 16 cm tag at 0.5 m in the desired view.
LARGE = PoseSection(initial=PoseSpec(t=(0.15, 0.1, 0.6), tu_deg=(20.0, -20.0, 150.0)), desired=PoseSpec(t=(0, 0, 0.5)))


def _scene(default: Scenario, law: str = "planned", features: str = "ideal", **changes) -> Scenario:
    planning = {"margin_px": MARGIN_PX, "duration_s": 5.0, **changes.pop("planning", {})}
    return default.replace(
        law=law, features=features, pose=changes.pop("pose", LARGE), gain=changes.pop("gain", 0.5),
        max_iterations=changes.pop("max_iterations", 1500), tolerance_px=0.05, planning=planning, **changes,
    )


def _run(s: Scenario) -> tuple[object, ServoLoop]:
    loop = ServoLoop(s)
    return loop.run(), loop


def test_on_a_large_displacement_pbvs_and_ibvs_lose_the_image_and_planned_keeps_the_margin(default_scenario):
    """PBVS and IBVS with L(s*) take points out of the image; IBVS with L(s(t)) converges but retreats far;
    ``planned`` converges with every point at least margin_px inside the image the whole run (ideal features)."""
    lost = {}
    for law, kw in (("pbvs", {}), ("ibvs", {"interaction": "desired"})):
        summary = run_scenario(_scene(default_scenario, law, out_of_view="continue", **kw))
        lost[law] = summary.min_border_margin_px
        assert summary.min_border_margin_px < 0.0, (law, kw, summary.min_border_margin_px)
    ibvs_current = run_scenario(_scene(default_scenario, "ibvs", out_of_view="continue", interaction="current"))
    planned, loop = _run(_scene(default_scenario))
    assert planned.status == "converged", planned.reason
    assert planned.min_border_margin_px >= MARGIN_PX
    assert planned.final_translation_error_m < 1e-3 and planned.final_rotation_error_deg < 0.1
    assert loop.law.plan.path.repulsive_steps > 0  # the border repulsion shaped the plan
    # IBVS with L(s(t)): straight image paths, converges, but the camera backs away (measured 4.5 m vs 0.35 m).
    assert ibvs_current.status == "converged"
    assert ibvs_current.camera_path_length_m > 5.0 * planned.camera_path_length_m, (
        ibvs_current.camera_path_length_m, planned.camera_path_length_m,
    )
    assert ibvs_current.max_target_distance_m > 2.0 * planned.max_target_distance_m


@pytest.mark.parametrize("target", ["known", "planar"])
def test_planned_converges_inside_the_margin_on_rendered_images(default_scenario, target):
    summary, loop = _run(_scene(default_scenario, features="rendered", planning={"target": target}))
    assert summary.status == "converged", summary.reason
    assert summary.min_border_margin_px >= MARGIN_PX
    assert summary.final_translation_error_m < 2e-3 and summary.final_rotation_error_deg < 0.2
    assert loop.law.plan.min_margin_px >= MARGIN_PX


@pytest.mark.parametrize("target", ["known", "planar"])
def test_planned_converges_with_20pc_intrinsic_errors_and_a_wrong_d_star(default_scenario, target):
    """px, py, u0, v0 all 20% off and d^* (Z^*) 20% off. The feed-forward L^+ ds*/dt is then wrong by a
    fraction of the image motion and the feedback must absorb it: with lambda = 2 over a 10 s plan the tracking
    error stays below ~25 px (it grows as 1/(lambda duration)) and the run converges inside the image."""
    s = _scene(
        default_scenario, gain=2.0, max_iterations=2500, planning={"target": target, "duration_s": 10.0},
        errors={"intrinsics_factor": (1.2, 1.2, 1.2, 1.2), "depth_factor": 1.2},
    )
    summary, loop = _run(s)
    assert summary.status == "converged", summary.reason
    assert summary.min_border_margin_px > 0.0
    assert summary.final_error_px < s.tolerance_px


@pytest.mark.parametrize("feed_forward, bound_px", [("forward", 0.1), ("backward", 10.0)])
def test_exact_model_tracks_the_plan_within_a_bound(default_scenario, feed_forward, bound_px):
    """With the exact model the feed-forward does the tracking: the midpoint forward difference keeps s - s*(t)
    under 0.1 px (measured 0.02); the seed's backward difference lags by the plan's acceleration (measured 7 px at
    lambda = 0.5)."""
    loop = ServoLoop(_scene(default_scenario, planning={"feed_forward": feed_forward}))
    errors = []
    compute = loop.law.compute

    def spy(obs, t):
        cmd = compute(obs, t)
        if cmd.extras["tracking"]["phase"] == "tracking":
            errors.append(cmd.extras["tracking"]["max_px"])
        return cmd

    loop.law.compute = spy  # type: ignore[method-assign]
    summary = loop.run()
    assert summary.status == "converged"
    assert len(errors) > 0.9 * len(loop.law.plan.t)  # tracked (nearly) to the end (it may converge just before)
    assert max(errors) < bound_px
    if feed_forward == "backward":
        assert max(errors) > 1.0  # the lag is real, not a test that cannot fail


def test_the_plan_is_made_at_the_first_frame_and_its_first_command_tracks_it(default_scenario):
    loop = ServoLoop(_scene(default_scenario))
    assert loop.law.plan is None
    step = loop.process(loop.source.grab())
    assert loop.law.plan is not None and np.isfinite(loop.law.planning_time_s)
    assert step.outcome == "continue" and step.command.extras["tracking"]["phase"] == "tracking"
    assert step.command.extras["tracking"]["max_px"] < 1e-6  # ideal features: the plan starts at the image


def test_an_impossible_plan_stops_the_robot_with_a_clear_reason(default_scenario):
    """A margin the initial image already violates: the run ends at the first frame, nothing sent."""
    summary = run_scenario(_scene(default_scenario, planning={"margin_px": 60.0}))
    assert summary.status == "planning_failed"
    assert "margin_px" in summary.reason and "initial image" in summary.reason
    assert summary.iterations == 1 and summary.camera_path_length_m == 0.0


def _seed_experiment(default: Scenario, law: str, **kw) -> Scenario:
    """Seed 002, Section 5: c*tc = (30, 55, 12) cm, theta-u = (28, 78, 147) deg between the initial and the desired
    camera. The optical axes are 58 deg apart, so no point is seen by both cameras of a 640x480 f = 600 px camera;
    this scene uses a 116 deg wide-angle camera (f = 200 px) and a 0.8 m tag 4 m away, placed where PBVS's straight
    path takes the target out of the image."""
    cdMc = pose_from_tu([0.30, 0.55, 0.12], np.radians([28.0, 78.0, 147.0]))
    P = np.array([-1.0, 2.41, 3.52])  # target centre in c*
    n = -P / np.linalg.norm(P) + (cdMc[:3, 3] - P) / np.linalg.norm(cdMc[:3, 3] - P)  # faces both cameras
    z = -n / np.linalg.norm(n)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    cdMo = homogeneous(np.column_stack([x, np.cross(z, x), z]), P)
    cMo = inverse(cdMc) @ cdMo

    def spec(M):
        return {"t": [float(v) for v in M[:3, 3]], "tu_deg": [float(v) for v in np.degrees(thetau_from_rotation(M[:3,
            :3]))]}

    return default.replace(
        law=law, features="ideal", out_of_view="continue", gain=0.5, max_iterations=1500, tolerance_px=0.05,
        camera={"width": 640, "height": 480, "px": 200.0, "py": 200.0, "u0": 320.0, "v0": 240.0, "rate_hz": 30.0},
        target={"family": "tag36h11", "tags": [{"id": 0, "size": 0.8, "center": [0.0, 0.0, 0.0]}]},
        pose={"initial": spec(cMo), "desired": spec(cdMo)},
        planning={"margin_px": MARGIN_PX, "duration_s": 10.0, **kw.pop("planning", {})},
        **kw,
    )


def test_seed_experiment_displacement_planned_converges_where_pbvs_and_ibvs_fail(default_scenario):
    pbvs = run_scenario(_seed_experiment(default_scenario, "pbvs"))
    assert pbvs.min_border_margin_px < -50.0  # measured -115 px
    ibvs_star = run_scenario(_seed_experiment(default_scenario, "ibvs", interaction="desired"))
    assert ibvs_star.status != "converged"
    ibvs_now = run_scenario(_seed_experiment(default_scenario, "ibvs", interaction="current"))
    assert ibvs_now.status != "converged"  # retreats past the 10 m safety distance
    for target in ("known", "planar"):
        summary = run_scenario(_seed_experiment(default_scenario, "planned", planning={"target": target}))
        assert summary.status == "converged", (target, summary.reason)
        assert summary.min_border_margin_px >= MARGIN_PX
        assert summary.final_translation_error_m < 2e-3 and summary.final_rotation_error_deg < 0.1


def test_the_recording_holds_the_plan_the_drawn_paths_and_the_tracking_error(default_scenario, tmp_path):
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation

    path = tmp_path / "planned.mcap"
    s = _scene(default_scenario, planning={"duration_s": 2.0}, max_iterations=80)
    summary = run_scenario(s, path)
    assert summary.iterations == 80
    plans, tracking, line_strips = [], [], []
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(topics=[topics.PLAN, topics.TRACKING, topics.ANNOTATIONS]):
            if channel.topic == topics.ANNOTATIONS:
                decoded = ImageAnnotations.FromString(message.data)
                line_strips.append(sum(1 for a in decoded.points if a.type == PointsAnnotation.LINE_STRIP))
                continue
            data = json.loads(message.data)
            jsonschema.validate(data, schemas.BY_NAME[schema.name])
            (plans if channel.topic == topics.PLAN else tracking).append(data)
    assert len(plans) == 1
    plan = plans[0]
    assert len(plan["t"]) == 61 and np.asarray(plan["uv"]).shape == (61, 4, 2)
    assert plan["min_margin_px"] >= MARGIN_PX and plan["planning_time_ms"] > 0
    assert len(tracking) == 80 and [m["frame"] for m in tracking] == list(range(80))
    assert [m["phase"] for m in tracking[:61]] == ["tracking"] * 61 and tracking[-1]["phase"] == "final"
    uv_planned = np.array([m["uv_planned"] for m in tracking[:61]])
    np.testing.assert_allclose(uv_planned, np.asarray(plan["uv"]), atol=1e-6)  # s*(t) at every frame
    assert all(np.abs(np.asarray(m["error_px"])).max() == pytest.approx(m["max_px"]) for m in tracking)
    assert line_strips == [4] * 80  # one planned polyline per point, on every frame


def test_velocity_limits_stretch_the_plan_and_bound_every_command(default_scenario):
    """With [safety] saturation the plan takes longer than duration_s, so that it asks for at most 80% of the bounds;
    no command exceeds them and the run converges inside the margin."""
    s = _scene(default_scenario, safety={"max_linear_velocity": 0.05, "max_angular_velocity": 0.4})
    loop = ServoLoop(s)
    sent = []
    send = loop.robot.send_velocity
    loop.robot.send_velocity = lambda v, dt: (sent.append(np.array(v)), send(v, dt))  # type: ignore[method-assign]
    summary = loop.run()
    sent_v = np.array(sent)
    assert loop.law.plan.duration > 1.5 * s.planning.duration_s
    assert np.linalg.norm(sent_v[:, :3], axis=1).max() <= 0.05 + 1e-12
    assert np.linalg.norm(sent_v[:, 3:], axis=1).max() <= 0.4 + 1e-12
    reached = np.maximum(np.linalg.norm(sent_v[:, :3], axis=1) / 0.05, np.linalg.norm(sent_v[:, 3:], axis=1) / 0.4)
    assert 0.7 < reached.max()  # the stretched plan uses the bounds (80%, plus the feedback)
    assert summary.status == "converged" and summary.min_border_margin_px >= MARGIN_PX
