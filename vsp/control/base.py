"""The interface between the loop and the control laws: the goal, the command, the law protocols, and the
servo step every law shares."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.control.gain import Gain
from vsp.control.task import BatchCommand, BatchedLaw, pinv_batch, solve_task
from vsp.features.observation import BatchObservation, Observation
from vsp.run_states import RunStates
from vsp.target import TargetModel

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Goal:
    """The desired features, as the controller knows them.

    Attributes
    ----------
    uv_star:
        (n, 2) desired pixels of every target point (``target.points`` order), taught from the desired image.
    cdMo:
        The desired pose of the target as the controller estimates it from the desired image (known target).
    intrinsics:
        The controller's intrinsics.
    target:
        The target model.
    Z_star_estimate:
        (n,) the controller's guess of the desired depths Z* (the scenario's ``errors.depth_factor`` times the true
        ones); None: the depths of ``cdMo``.
    d_star_estimate:
        The controller's guess d^* of the distance from the desired camera to the target plane (``depth_factor``
        times the true d*); None: the distance in ``cdMo``.
    cdMo_true:
        The true desired pose, for ``depth = "true"`` only (simulation); None elsewhere.
    """

    uv_star: Array
    cdMo: Array
    intrinsics: CameraIntrinsics
    target: TargetModel
    Z_star_estimate: Array | None = None
    d_star_estimate: float | None = None
    cdMo_true: Array | None = None

    @property
    def xy_star(self) -> Array:
        return self.intrinsics.to_normalized(self.uv_star)

    @property
    def Z_star(self) -> Array:
        """(n,) the desired depths the controller uses (Z^*)."""
        if self.Z_star_estimate is not None:
            return np.asarray(self.Z_star_estimate, dtype=float)
        P = self.target.points @ self.cdMo[:3, :3].T + self.cdMo[:3, 3]
        return P[:, 2]

    @property
    def d_star(self) -> float:
        """The distance d^* (m) from the desired camera to the target plane that the controller uses."""
        if self.d_star_estimate is not None:
            return float(self.d_star_estimate)
        return abs(float(self.cdMo[:3, 2] @ self.cdMo[:3, 3]))


def desired_depth_estimates(cdMo_true: Array, target: TargetModel, depth_factor: float) -> tuple[Array, float]:
    """The controller's guesses (Z^*, d^*): the true desired depths and plane distance times ``depth_factor``.

    The error model of the scenario key ``errors.depth_factor`` = d^* / d* (Malis et al. 1998, seed 003, Section 5:
    d^* is "estimated by hand"); the same factor scales the desired depths Z* used by IBVS.
    """
    if not (np.isfinite(depth_factor) and depth_factor > 0):
        raise ValueError(f"errors.depth_factor must be > 0, got {depth_factor!r}")
    P = target.points @ cdMo_true[:3, :3].T + cdMo_true[:3, 3]
    d_star = abs(float(cdMo_true[:3, 2] @ cdMo_true[:3, 3]))
    return depth_factor * P[:, 2], depth_factor * d_star


@dataclass
class Command:
    """One output of a law.

    Attributes
    ----------
    velocity:
        (6,) camera velocity screw (v, w), camera frame, m/s and rad/s.
    error:
        The law's task error e (its own units).
    condition_number:
        Condition number of the interaction matrix the law inverted (nan when none).
    status:
        ``"ok"``, or ``"singular"`` when the law refuses to move (ill-conditioned matrix, depth <= 0).
    extras:
        Law-specific data for the recording (plain floats and lists).
    """

    velocity: Array
    error: Array
    condition_number: float = float("nan")
    status: str = "ok"
    extras: dict[str, Any] = field(default_factory=dict)

    @staticmethod
    def stop(error: Array, status: str, condition_number: float = float("nan"), **extras: Any) -> "Command":
        return Command(np.zeros(6), np.asarray(error, dtype=float), condition_number, status, dict(extras))


@runtime_checkable
class ControlLaw(Protocol):
    """The control-law stage: called once per frame by the per-frame step (``compute(Observation, t) -> Command``).

    Laws built by the registry (:mod:`vsp.control.registry`) subclass it for its defaults (``name``, a no-op
    ``reset``); any object with these members is a law.
    """

    name: str = "law"

    @abc.abstractmethod
    def compute(self, obs: Observation, t: float) -> Command:
        """The velocity to send for the features observed at time ``t`` (s since the start).

        A geometry that admits no command raises :class:`~vsp.features.degenerate.DegenerateGeometry` (or returns a
        ``"singular"`` :meth:`Command.stop`); other exceptions are errors.
        """

    def reset(self) -> None:
        """Forget state kept between frames (nothing by default)."""
        return None


class BatchedControlLaw(ControlLaw, BatchedLaw):
    """A law written over the batch dimension (:meth:`compute_batch`); its live :meth:`compute` is the N = 1 case,
    with the state of its one run (:meth:`initial_state`) kept between frames and forgotten by :meth:`reset`."""

    _live_state: RunStates | None = None
    _live_started: bool = False

    def reset(self) -> None:
        self._live_started = False
        self._live_state = None

    @property
    def live_state(self) -> RunStates | None:
        """The state of the live loop's run (None before its first frame, or for a law that keeps none)."""
        return self._live_state

    def compute(self, obs: Observation, t: float) -> Command:
        """The command of one frame: :meth:`compute_batch` for a batch of one run."""
        if not self._live_started:
            self._live_state, self._live_started = self.initial_state(1), True
        return single_command(self.compute_batch(BatchObservation.of(obs), t, self._live_state))


@runtime_checkable
class PlanningLaw(Protocol):
    """A law that carries a plan (law ``planned``): what the recording shows of it."""

    @property
    def plan(self) -> object | None:
        """The plan (a new object each time the law plans), or None before planning."""
        ...

    def plan_record(self) -> dict[str, Any] | None:
        """The plan as plain data (``vsp.Plan``), or None before planning."""
        ...

    def planned_image_paths(self) -> list[Array] | None:
        """One pixel polyline per feature point (drawn on ``/camera/annotations``), or None before planning."""
        ...


def servo_command(
    L: Array,
    error: Array,
    settings: "ServoSettings",
    **extras: Any,
) -> Command:
    """``v = -lambda L^+ e`` with the law's gain, the condition-number bound and the velocity saturation: the N = 1
    case of :func:`vsp.control.task.solve_task`.

    Returns a ``"singular"`` stop (zero velocity) when L's condition number exceeds ``settings.max_condition_number``
    or is not finite.
    """
    error = np.asarray(error, dtype=float).reshape(1, -1)
    L = np.asarray(L, dtype=float)
    batch = solve_task(L.reshape((1,) + L.shape), error, settings.gain, settings.max_condition_number,
                       settings.max_linear_velocity, settings.max_angular_velocity)
    return single_command(batch, **extras)


def single_command(batch: BatchCommand, **extras: Any) -> Command:
    """The :class:`Command` of a batch of one run (the live loop's view of :class:`~vsp.control.task.BatchCommand`):
    ``extras`` and the batch's own per-run extras (nan entries left out) go into ``Command.extras``."""
    error = batch.error[0]
    cond = float(batch.condition_number[0])
    own: dict[str, Any] = {}
    for k, v in batch.extras.items():
        x = v[0] if isinstance(v, (np.ndarray, list)) else v
        if isinstance(x, (float, np.floating)):
            if np.isnan(x):
                continue
            x = float(x)
        own[k] = x
    if batch.ok[0]:
        return Command(batch.velocity[0].copy(), error, cond, "ok",
                       {"gain": float(batch.gain[0]), "saturation": float(batch.saturation[0]), **extras, **own})
    return Command.stop(error, str(batch.status[0]), cond, reason=str(batch.reason[0]), **own, **extras)


@dataclass(frozen=True)
class ServoSettings:
    """What every law shares: the gain (constant or adaptive), the condition-number bound and the saturation."""

    gain: Gain
    max_condition_number: float = 1e6
    max_linear_velocity: float = 0.0
    max_angular_velocity: float = 0.0

    @staticmethod
    def from_scenario(scenario: Any) -> "ServoSettings":
        sa = scenario.safety
        return ServoSettings(
            Gain.from_scenario(scenario), sa.max_condition_number, sa.max_linear_velocity, sa.max_angular_velocity
        )

    @staticmethod
    def constant(gain: float, max_condition_number: float = 1e6) -> "ServoSettings":
        return ServoSettings(Gain(float(gain)), float(max_condition_number))


def damped_pinv(L: Array) -> tuple[Array, float]:
    """Moore-Penrose pseudo-inverse of L and L's condition number (largest / smallest singular value): the N = 1
    case of :func:`vsp.control.task.pinv_batch`."""
    P, cond = pinv_batch(np.asarray(L, dtype=float)[None])
    return P[0], float(cond[0])
