"""The interface between the loop and the control laws."""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from vsp.camera import CameraIntrinsics
from vsp.features.observation import Observation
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
    """

    uv_star: Array
    cdMo: Array
    intrinsics: CameraIntrinsics
    target: TargetModel

    @property
    def xy_star(self) -> Array:
        return self.intrinsics.to_normalized(self.uv_star)

    @property
    def Z_star(self) -> Array:
        P = self.target.points @ self.cdMo[:3, :3].T + self.cdMo[:3, 3]
        return P[:, 2]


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


class ControlLaw(abc.ABC):
    """A visual-servoing control law, called once per frame by the loop."""

    name: str = "law"

    @abc.abstractmethod
    def compute(self, obs: Observation, t: float) -> Command:
        """The velocity to send for the features observed at time ``t`` (s since the start)."""

    def reset(self) -> None:
        """Forget state kept between frames."""


LawFactory = Callable[[Any, Goal], ControlLaw]
_LAWS: dict[str, LawFactory] = {}


def register_law(name: str) -> Callable[[LawFactory], LawFactory]:
    """Decorator: register ``factory(scenario, goal) -> ControlLaw`` under the scenario's ``law`` name."""

    def deco(factory: LawFactory) -> LawFactory:
        _LAWS[name] = factory
        return factory

    return deco


def make_law(scenario: Any, goal: Goal) -> ControlLaw:
    """Build the law ``scenario.law`` names."""
    import vsp.control.laws  # noqa: F401  (registers every law)

    try:
        factory = _LAWS[scenario.law]
    except KeyError:
        raise ValueError(f"law {scenario.law!r} is not implemented (available: {sorted(_LAWS)})") from None
    return factory(scenario, goal)


def damped_pinv(L: Array) -> tuple[Array, float]:
    """Moore-Penrose pseudo-inverse of L and L's condition number (largest / smallest singular value)."""
    U, sv, Vt = np.linalg.svd(L, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    tol = max(L.shape) * np.finfo(float).eps * sv[0]
    inv = np.where(sv > tol, 1.0 / np.where(sv > tol, sv, 1.0), 0.0)
    return (Vt.T * inv) @ U.T, cond
