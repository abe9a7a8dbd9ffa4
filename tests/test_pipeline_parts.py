"""The pipeline's parts on their own: the per-frame step without a loop, the driver's interpreter settings."""

from __future__ import annotations

import gc
import io
import json
import sys

import numpy as np
import pytest
from mcap.reader import make_reader

from vsp.features.degenerate import DegenerateGeometry
from vsp.layout import topics
from vsp.pipeline import ServoLoop
from vsp.pipeline.compose import build_step
from vsp.pipeline.driver import LOOP_SWITCH_INTERVAL_S
from vsp.pipeline.goal import GoalImageRefused
from vsp.recorder import Recorder
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve
from vsp.source.base import FrameClock
from vsp.source.frame import Frame


class FakeClock:
    """Simulated time: only sleeping moves it."""

    def __init__(self) -> None:
        self.now = 50.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, dt: float) -> None:
        self.now += max(dt, 0.0)


def _ideal(**changes: object) -> Scenario:
    settings: dict[str, object] = {"name": "parts", "features": "ideal", "max_iterations": 40, **changes}
    return load_scenario(resolve("default")).replace(**settings)


def test_the_step_alone_gives_the_commands_the_loop_sends():
    """A step built from the scenario alone (no source, robot or driver) reproduces, bit for bit, the velocities
    a ServoLoop run sends, frame by frame, when it is fed the frames that run saw (with pixel noise: the seeded
    generator is the step's own)."""
    s = _ideal(errors={"pixel_noise_std": 0.2, "seed": 5})
    loop = ServoLoop(s)
    frames: list[Frame] = []
    sent: list[np.ndarray] = []
    process, send = loop.process, loop.robot.send_velocity

    def keep(frame: Frame):
        frames.append(frame)
        return process(frame)

    loop.process = keep  # type: ignore[method-assign]
    def sending(v: np.ndarray, dt: float) -> None:
        sent.append(np.array(v))
        send(v, dt)

    loop.robot.send_velocity = sending  # type: ignore[method-assign]
    summary = loop.run()
    assert summary.frames == len(frames) > 10 and len(sent) >= summary.frames - 1

    step = build_step(s)
    again = [step.process(f).velocity for f in frames[: len(sent)]]
    assert all(a.tobytes() == b.tobytes() for a, b in zip(again, sent, strict=True))
    assert step.goal.uv_star.tobytes() == loop.goal.uv_star.tobytes()


def test_interpreter_settings_are_restored_when_a_run_raises_mid_run():
    """A paced, recorded run changes the thread switch interval and freezes the collector while it runs; a law
    that raises at its fifth frame ends the run with the error, and both settings are back as they were."""
    s = _ideal()
    fake = FakeClock()
    before_interval, before_frozen = sys.getswitchinterval(), gc.get_freeze_count()
    assert before_interval > LOOP_SWITCH_INTERVAL_S  # Python's default (5 ms): the run must change it
    seen: list[tuple[float, int]] = []
    with Recorder(io.BytesIO()) as rec:
        loop = ServoLoop(s, rec, realtime=True, clock=FrameClock(s.camera.rate_hz, True, fake, fake.sleep))
        compute = loop.law.compute

        def failing(obs, t):
            seen.append((sys.getswitchinterval(), gc.get_freeze_count()))
            if len(seen) == 5:
                raise RuntimeError("a bug in the law")
            return compute(obs, t)

        loop.law.compute = failing  # type: ignore[method-assign]
        with pytest.raises(RuntimeError, match="a bug in the law"):
            loop.run()
    assert len(seen) == 5
    assert all(interval == LOOP_SWITCH_INTERVAL_S and frozen > before_frozen for interval, frozen in seen)
    assert sys.getswitchinterval() == before_interval
    assert gc.get_freeze_count() == before_frozen


def test_a_batch_run_leaves_the_collector_alone_and_restores_the_switch_interval():
    """Batch without a recorder: neither setting changes during the run."""
    s = _ideal(max_iterations=5)
    before_interval = sys.getswitchinterval()
    loop = ServoLoop(s)
    compute = loop.law.compute
    seen: list[tuple[float, int]] = []

    def spy(obs, t):
        seen.append((sys.getswitchinterval(), gc.get_freeze_count()))
        return compute(obs, t)

    loop.law.compute = spy  # type: ignore[method-assign]
    loop.run()
    assert seen and all(interval == before_interval for interval, _ in seen)
    assert sys.getswitchinterval() == before_interval


def test_a_given_robot_that_is_not_simulated_is_refused_with_the_simulated_camera():
    """The composition root refuses stages that cannot work together, naming the problem."""

    class Arm:
        def send_velocity(self, v, dt):
            pass

        def target_pose(self):
            return None

        def stop(self):
            pass

    with pytest.raises(ValueError, match="needs the simulated robot"):
        ServoLoop(_ideal(), robot=Arm())
    ServoLoop(_ideal(), robot=SimulatedRobot(_ideal().pose.initial.cMo))  # the simulated one is fine


# -- what the step makes of a law's exceptions ---------------------------------------------------------------------


def test_a_degenerate_geometry_in_a_law_is_a_singular_stop():
    loop = ServoLoop(_ideal())
    frame = Frame(0, 0.0, None, loop.scenario.pose.initial.cMo)

    def degenerate(obs, t):
        raise DegenerateGeometry("homography: no physical solution")

    loop.law.compute = degenerate  # type: ignore[method-assign]
    step = loop.process(frame)
    assert step.outcome == "singular" and np.array_equal(step.velocity, np.zeros(6))
    assert "DegenerateGeometry: homography: no physical solution" in step.reason


def test_a_programming_error_in_a_law_is_an_error_not_a_singular_stop(tmp_path):
    """A shape bug raises ValueError like numpy does: the step does not call it a singularity, the run ends with
    status "error" (recorded), and the exception reaches the caller."""
    from vsp.pipeline import run_scenario

    loop = ServoLoop(_ideal())
    frame = Frame(0, 0.0, None, loop.scenario.pose.initial.cMo)

    def buggy(obs, t):
        return np.ones(3) + np.ones(4)  # ValueError: operands could not be broadcast together

    loop.law.compute = buggy  # type: ignore[method-assign]
    with pytest.raises(ValueError, match="could not be broadcast"):
        loop.process(frame)

    import vsp.control.ibvs as ibvs

    path = tmp_path / "bug.mcap"
    original = ibvs.IBVSPoints.compute
    calls = {"n": 0}

    def buggy_from_the_third_frame(self, obs, t):  # type: ignore[no-untyped-def]
        # frames 0 and 1 are recorded first: a run failing before its first frame leaves no file (issue 16)
        calls["n"] += 1
        return original(self, obs, t) if calls["n"] <= 2 else buggy(obs, t)

    try:
        ibvs.IBVSPoints.compute = buggy_from_the_third_frame  # type: ignore[method-assign]
        with pytest.raises(ValueError, match="could not be broadcast"):
            run_scenario(_ideal(), path)
    finally:
        ibvs.IBVSPoints.compute = original  # type: ignore[method-assign]
    with open(path, "rb") as f:
        (summary,) = [json.loads(m.data) for _, _, m in make_reader(f).iter_messages(topics=[topics.SUMMARY])]
    assert summary["status"] == "error" and "broadcast" in summary["reason"]


def test_a_law_refusing_its_input_stays_a_clear_error():
    """depth = "true" on a frame without the true pose (a camera): the law's own message, not a "singular" stop."""
    s = load_scenario(resolve("default")).replace(name="refusal", depth="true", max_iterations=3)
    loop = ServoLoop(s, supersample=1)
    assert loop._camera is not None
    image = loop._camera.render(s.pose.initial.cMo)
    with pytest.raises(ValueError, match="depth = 'true' needs a simulated source"):
        loop.process(Frame(0, 0.0, image, None))


# -- a goal image where the features are ideal -----------------------------------------------------------------------


def test_a_goal_image_with_ideal_features_is_refused_naming_the_problem():
    with pytest.raises(GoalImageRefused, match='a goal image was given, but features = "ideal" reads no image'):
        ServoLoop(_ideal(), goal_image=np.zeros((480, 640), np.uint8))


def test_vsp_replay_of_an_ideal_recording_with_a_goal_image_exits_2_with_one_line(tmp_path, capsys):
    import cv2

    from vsp.cli import main
    from vsp.pipeline import run_scenario

    path = tmp_path / "ideal.mcap"
    run_scenario(_ideal(max_iterations=3), path)
    goal = tmp_path / "goal.png"
    cv2.imwrite(str(goal), np.full((480, 640), 255, np.uint8))
    capsys.readouterr()
    assert main(["replay", str(path), "--goal-image", str(goal)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and 'features = "ideal" reads no image' in err[0], err


def test_run_statistics_of_the_ground_truth_batched_equal_frame_by_frame_to_the_last_bit() -> None:
    """The summary's border margin, behind-camera flag and distance range are computed 256 poses at a time: over
    700 poses (two full batches and a part, some with points behind the camera) they are exactly the values of the
    frame-by-frame formulas."""
    from vsp.features.points import project_points
    from vsp.geometry import exp_se3
    from vsp.pipeline.summary import RunStats

    s = load_scenario(resolve("default"))
    intrinsics, target = s.camera.intrinsics, s.target.model
    rng = np.random.default_rng(3)
    poses = [exp_se3(rng.normal(0.0, 0.4, 6), 1.0) @ s.pose.initial.cMo for _ in range(700)]
    margin, behind, dists = np.inf, False, []
    for cMo in poses:
        xy, Z = project_points(cMo, target.points)
        if np.all(Z > 0):
            margin = min(margin, intrinsics.border_margin(intrinsics.to_pixels(xy)))
        else:
            behind = True
        dists.append(float(np.linalg.norm(cMo[:3, :3] @ target.centroid + cMo[:3, 3])))
    assert behind and np.isfinite(margin)  # the scene exercises both branches
    stats = RunStats()
    for cMo in poses:
        stats.observe_ground_truth(cMo, intrinsics, target)
    stats.flush()
    assert (stats.min_margin, stats.behind_camera, stats.max_dist, stats.min_dist) == (
        margin, behind, max(dists), min(dists))
