"""The composition root: the camera, tracker, robot, frame source and per-frame step a :class:`Scenario` describes.

Nothing else in vsp decides which concrete stage a scenario gets: the live loop (:class:`~vsp.pipeline.loop.
ServoLoop`) builds its stages with :func:`build_stages`, replay and the atlas build only the step with
:func:`build_step`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from vsp.pipeline.goal import teach_goal
from vsp.pipeline.step import ServoStep
from vsp.robot.actuation import ActuatedRobot, actuation_matrix
from vsp.robot.base import Robot
from vsp.robot.null import NullRobot
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario
from vsp.source.base import FrameClock, FrameSource, source_clock
from vsp.source.simulated import IdealSource, RenderedSource
from vsp.source.synthetic import SyntheticCamera
from vsp.target import TargetModel
from vsp.tracker.apriltag import TagTracker
from vsp.tracker.base import Tracker
from vsp.tracker.ideal import IdealTracker


def build_camera(scenario: Scenario, target: TargetModel, supersample: int = 4) -> SyntheticCamera | None:
    """The synthetic camera of a rendered-feature scenario (None in ideal-feature mode)."""
    if scenario.features != "rendered":
        return None
    e = scenario.errors
    return SyntheticCamera(
        scenario.camera.intrinsics, target, supersample=supersample, image_noise_std=e.image_noise_std,
        blur_sigma=e.blur_sigma, seed=e.seed + 1,
    )


def build_tracker(scenario: Scenario, target: TargetModel) -> Tracker:
    """The AprilTag tracker (rendered features) or the ideal projection (ideal features) of ``scenario``."""
    if scenario.features == "rendered":
        tr = scenario.tracker
        return TagTracker(
            scenario.target.family, tr.quad_decimate, tr.quad_sigma, tr.threads, tr.refine_edges, tr.decode_sharpening
        )
    return IdealTracker(scenario.camera.intrinsics, target, keep_out_of_view=scenario.out_of_view == "continue")


def build_step(
    scenario: Scenario,
    goal_image: np.ndarray | None = None,
    supersample: int = 4,
    *,
    tracker: Tracker | None = None,
    camera: SyntheticCamera | None = None,
) -> ServoStep:
    """The per-frame step of ``scenario``: its tracker, the goal taught from the desired view (``goal_image``, or
    the rendered / projected desired pose) and its law.

    Raises
    ------
    TargetLost
        The desired view does not show the whole target.
    """
    target = scenario.target.model
    if tracker is None:
        tracker = build_tracker(scenario, target)
    if camera is None and goal_image is None:
        camera = build_camera(scenario, target, supersample)
    goal = teach_goal(scenario, tracker, camera, goal_image, target=target)
    return ServoStep(scenario, tracker, goal)


@dataclass
class Stages:
    """What :func:`build_stages` built for a live run.

    Attributes
    ----------
    camera:
        The synthetic camera (rendered features with the simulated source), else None.
    robot, source:
        Where commands go and frames come from.
    owns_source:
        The source was built here (the run closes it).
    paced:
        The run follows a clock of its own (real time, a live source, or a real-time pacing clock).
    now:
        The clock the run measures latency and stage times on (the pacing clock's, a simulated one in tests).
    """

    camera: SyntheticCamera | None
    robot: Robot
    source: FrameSource
    owns_source: bool
    paced: bool
    now: Callable[[], float]


def build_stages(
    scenario: Scenario,
    *,
    camera: SyntheticCamera | None,
    source: FrameSource | None = None,
    robot: Robot | None = None,
    realtime: bool = False,
    clock: FrameClock | None = None,
) -> Stages:
    """The robot and the frame source of a run of ``scenario``.

    Default: the synthetic camera ``camera`` (or the ideal projection) looking through the simulated robot, paced
    by ``clock`` (default: the wall clock at ``camera.rate_hz`` in real time, none in batch). With a given
    ``source``, the robot defaults to a :class:`~vsp.robot.null.NullRobot`.

    Raises
    ------
    ValueError
        Stages that cannot work together (ideal features need the simulated source; the simulated camera needs
        the simulated robot; a pacing clock that disagrees with ``realtime``).
    """
    if source is not None and scenario.features != "rendered" and not source.simulated:
        raise ValueError('features = "ideal" needs the simulated source (it projects the true pose)')
    owns_source = source is None
    if source is None:
        if robot is not None and not isinstance(robot, SimulatedRobot):
            raise ValueError("the simulated camera needs the simulated robot; give a frame source with a robot")
        sim = robot if robot is not None else SimulatedRobot(scenario.pose.initial.cMo)
        if clock is None:
            clock = FrameClock(scenario.camera.rate_hz, realtime=realtime)
        elif clock.realtime != realtime:
            raise ValueError("the pacing clock and realtime disagree")
        if camera is not None:
            source = RenderedSource(sim, camera, scenario.camera.rate_hz, clock)
        else:
            source = IdealSource(sim, scenario.camera.rate_hz, clock)
        M = actuation_matrix(scenario.errors.robot_rotation_deg, scenario.errors.robot_scale)
        robot = sim if M is None else ActuatedRobot(sim, M)  # errors in the robot Jacobian (simulated robot only)
    else:
        robot = robot if robot is not None else NullRobot()
        clock = clock if clock is not None else source_clock(source)
    paced = realtime or source.live or (clock is not None and clock.realtime)
    now = clock.clock if clock is not None else time.perf_counter
    return Stages(camera=camera, robot=robot, source=source, owns_source=owns_source, paced=paced, now=now)
