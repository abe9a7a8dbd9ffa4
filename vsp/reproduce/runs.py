"""Running the paper scenarios for the reproductions, and the measurements taken on their runs.

Two ways to run a scenario:

- :func:`record_run`: the full pipeline (:func:`vsp.pipeline.run.run_scenario`) recording to a temporary MCAP
  file, read back with :func:`vsp.analysis.load_recording` (image paths, velocities, ground-truth poses) plus the
  task-error vectors of ``/vsp/error``; for the runs a figure shows;
- :func:`trace_run`: the same :class:`~vsp.pipeline.loop.ServoLoop` without a recorder, on a simulated robot that
  keeps every camera pose it was sent to; for sweeps of many runs where only the camera path and the summary count.

Both go through the loop exactly as ``vsp run`` does: nothing of a law is re-implemented here.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vsp.analysis import Recording, iter_messages, load_recording
from vsp.layout import topics
from vsp.pipeline.loop import RunSummary, ServoLoop
from vsp.recorder import Recorder
from vsp.robot.simulated import SimulatedRobot
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import builtin_path

Array = NDArray[np.float64]

MODES = ("ideal", "rendered")


def paper_scenario(name: str, mode: str = "ideal", **changes: Any) -> Scenario:
    """The shipped scenario ``paper:NAME`` with top-level keys ``changes`` replaced, in feature ``mode``.

    Raises
    ------
    FileNotFoundError
        When there is no ``vsp/scenarios/paper/NAME.toml``.
    ValueError
        When ``mode`` is neither ``"ideal"`` nor ``"rendered"``.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    path = builtin_path(f"paper:{name}")
    if path is None:
        raise FileNotFoundError(f"paper:{name}: no such built-in scenario (vsp/scenarios/paper/{name}.toml)")
    scenario = load_scenario(path)
    changes = {"features": mode, **changes}
    return scenario.replace(**changes)


@dataclass
class RecordedRun:
    """One run through the recorded pipeline.

    Attributes
    ----------
    label:
        Short name for tables and figures.
    scenario:
        What was run.
    summary:
        The loop's summary.
    rec:
        The recording as arrays.
    task_error:
        (n, m) the law's task error e per frame (``/vsp/error``; NaN-padded when m changes).
    plan:
        The ``/vsp/plan`` message of law ``planned`` (None for other laws).
    wMc:
        (n + 1, 4, 4) camera poses (world = initial camera) from the start to after the last command (the recording
        has the poses at the frames, before each command).
    """

    label: str
    scenario: Scenario
    summary: RunSummary
    rec: Recording
    task_error: Array
    plan: dict[str, Any] | None = None
    wMc: Array | None = None

    @property
    def cMo(self) -> Array:
        """(n + 1, 4, 4) true target poses, start to after the last command."""
        assert self.wMc is not None
        return np.linalg.inv(self.wMc) @ self.scenario.pose.initial.cMo

    @property
    def target_distance_after(self) -> Array:
        """(n + 1,) distance from the camera to the target centroid, start to after the last command, m."""
        assert self.wMc is not None
        return _target_distances(self.wMc, self.scenario)


def record_run(scenario: Scenario, label: str = "", keep: str | Path | None = None) -> RecordedRun:
    """Run ``scenario`` recording to MCAP and read the recording back.

    Parameters
    ----------
    scenario:
        The scenario.
    label:
        Name of the run in tables and figures (default: the scenario's name).
    keep:
        Path where the recording is kept; None: a temporary file, deleted once read.
    """
    with tempfile.TemporaryDirectory(prefix="vsp-reproduce-") as tmp:
        path = Path(keep) if keep is not None else Path(tmp) / "run.mcap"
        robot = TracingRobot(scenario.pose.initial.cMo)
        recorder = Recorder(path)
        try:
            summary = ServoLoop(scenario, recorder, robot=robot).run()
        finally:
            recorder.close()
        rec = load_recording(path)
        task_error, plan = _read_errors_and_plan(path, rec)
    return RecordedRun(label or scenario.name, scenario, summary, rec, task_error, plan, np.array(robot.poses))


def _read_errors_and_plan(path: Path, rec: Recording) -> tuple[Array, dict[str, Any] | None]:
    rows: dict[int, list[float]] = {}
    plan = None
    for raw in iter_messages(path, topics_wanted=[topics.ERROR, getattr(topics, "PLAN", "/vsp/plan")]):
        obj = json.loads(raw.data)
        if raw.topic == topics.ERROR:
            rows[int(obj["frame"])] = [float("nan") if v is None else float(v) for v in obj["error"]]
        elif plan is None:
            plan = obj
    width = max((len(r) for r in rows.values()), default=0)
    out = np.full((rec.n_frames, width), np.nan)
    for k, frame in enumerate(rec.frame):
        r = rows.get(int(frame))
        if r:
            out[k, : len(r)] = r
    return out, plan


class TracingRobot(SimulatedRobot):
    """The simulated robot, keeping the camera pose ``wMc`` and the velocity of every command it executed."""

    def __init__(self, cMo: Array) -> None:
        super().__init__(cMo)
        self.poses: list[Array] = [self.wMc.copy()]
        self.velocities: list[Array] = []

    def send_velocity(self, v: Array, dt: float) -> None:
        super().send_velocity(v, dt)
        self.poses.append(self.wMc.copy())
        self.velocities.append(np.asarray(v, dtype=float).copy())


@dataclass
class TracedRun:
    """One run without recording: the summary, the camera poses (n + 1 of them for n commands) and the commands.

    Attributes
    ----------
    label, scenario, summary:
        As in :class:`RecordedRun`.
    wMc:
        (n + 1, 4, 4) camera poses in the world frame (= the initial camera), from the start to after the last
        command.
    velocity:
        (n, 6) commands executed.
    loop:
        The loop (its law keeps its state, e.g. a plan).
    """

    label: str
    scenario: Scenario
    summary: RunSummary
    wMc: Array
    velocity: Array
    loop: ServoLoop = field(repr=False)

    @property
    def cMo(self) -> Array:
        """(n + 1, 4, 4) true target poses, start to after the last command."""
        return np.linalg.inv(self.wMc) @ self.scenario.pose.initial.cMo


def _target_distances(wMc: Array, scenario: Scenario) -> Array:
    cMo = np.linalg.inv(wMc) @ scenario.pose.initial.cMo
    centroid = scenario.target.model.centroid
    return np.linalg.norm(cMo[:, :3, :3] @ centroid + cMo[:, :3, 3], axis=1)


def trace_run(scenario: Scenario, label: str = "") -> TracedRun:
    """Run ``scenario`` through :class:`ServoLoop` (no recording) and keep the camera path."""
    robot = TracingRobot(scenario.pose.initial.cMo)
    loop = ServoLoop(scenario, robot=robot)
    summary = loop.run()
    velocity = np.array(robot.velocities) if robot.velocities else np.zeros((0, 6))
    return TracedRun(label or scenario.name, scenario, summary, np.array(robot.poses), velocity, loop)


# ---------------------------------------------------------------------------------------------------------------
# Measurements on paths


def line_deviation(points: Array) -> float:
    """Largest distance of ``points`` (n, d) from the straight segment through the first and the last one.

    NaN rows are ignored; 0 for fewer than 2 points; the distance to the first point when both ends coincide.
    """
    p = np.asarray(points, dtype=float)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return 0.0
    a, b = p[0], p[-1]
    d = b - a
    length = float(np.linalg.norm(d))
    if length < 1e-12:
        return float(np.linalg.norm(p - a, axis=1).max())
    u = d / length
    rel = p - a
    along = np.clip(rel @ u, 0.0, length)
    return float(np.linalg.norm(rel - np.outer(along, u), axis=1).max())


def deviation_from_line_through(points: Array, a: Array, b: Array) -> float:
    """Largest distance of ``points`` (n, 2) from the infinite line through ``a`` and ``b`` (NaN rows ignored)."""
    p = np.asarray(points, dtype=float)
    p = p[np.all(np.isfinite(p), axis=1)]
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    return float(np.abs((p - a) @ n).max()) if len(p) else math.nan


