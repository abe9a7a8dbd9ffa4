"""Gain and saturation shared by every law.

- Constant gain: the scenario's ``gain`` (lambda, 1/s), in ``v = -lambda L^+ e``.
- Adaptive gain (scenario section ``[adaptive_gain]``, the form of ViSP's vpAdaptiveGain)::

      lambda(x) = lambda_inf + (lambda_0 - lambda_inf) exp(-lambda'_0 x / |lambda_0 - lambda_inf|),

  x the infinity norm of the task error, lambda_0 = ``at_zero`` (the gain at the goal), lambda_inf = ``at_infinity``
  (far from it), lambda'_0 = ``slope_at_zero`` (|d lambda / dx| at x = 0). The issue asks for a gain "large far from
  the goal, small near it" (at_infinity > at_zero, the defaults); ViSP's usual setting is the other way round
  (at_zero > at_infinity: fast final convergence, moderate start). Both are accepted.
- Saturation (scenario ``[safety] max_linear_velocity``, ``max_angular_velocity``, 0 = none): the whole screw is
  scaled by one factor so that neither norm bound is exceeded, which keeps the direction of the screw.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Gain:
    """lambda as a function of the task error: constant (``adaptive = False``) or adaptive."""

    value: float
    adaptive: bool = False
    at_zero: float = 0.5
    at_infinity: float = 2.0
    slope_at_zero: float = 10.0

    def __post_init__(self) -> None:
        for name in ("value", "at_zero", "at_infinity", "slope_at_zero"):
            x = getattr(self, name)
            if not (math.isfinite(x) and x > 0):
                raise ValueError(f"gain: {name} must be > 0 and finite, got {x!r}")

    def __call__(self, error: ArrayLike) -> float:
        if not self.adaptive:
            return self.value
        e = np.asarray(error, dtype=float)
        x = float(np.max(np.abs(e))) if e.size else 0.0
        span = self.at_zero - self.at_infinity
        if span == 0.0:
            return self.at_zero
        return self.at_infinity + span * math.exp(-self.slope_at_zero * x / abs(span))

    @staticmethod
    def from_scenario(scenario: Any) -> "Gain":
        a = getattr(scenario, "adaptive_gain", None)
        if a is None or not a.enabled:
            return Gain(float(scenario.gain))
        return Gain(float(scenario.gain), True, a.at_zero, a.at_infinity, a.slope_at_zero)


def saturate_velocity(velocity: ArrayLike, max_linear: float = 0.0, max_angular: float = 0.0) -> tuple[Array, float]:
    """Scale the screw (v, w) so that |v| <= max_linear and |w| <= max_angular (0: no bound); returns (v, factor)."""
    v = np.asarray(velocity, dtype=float).reshape(6)
    factor = 1.0
    lin, ang = float(np.linalg.norm(v[:3])), float(np.linalg.norm(v[3:]))
    if max_linear > 0.0 and lin > max_linear:
        factor = min(factor, max_linear / lin)
    if max_angular > 0.0 and ang > max_angular:
        factor = min(factor, max_angular / ang)
    return v * factor, factor
