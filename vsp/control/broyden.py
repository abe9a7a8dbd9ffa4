"""IBVS with an interaction matrix estimated online (Broyden updates; seed 001, Section 2, the estimated J_s^+(t)).

Seed 001, eq. (3)-(4): the law v = -lambda J^+ e uses "a model, an approximation or an estimation" J^+ of the
pseudo-inverse of the interaction matrix; among the choices, J^+ "can be estimated [on line]", which "may lead to
unstable results" (the closed loop de/dt = -lambda L J^+ e needs L J^+ > 0, condition (4), and nothing in an
estimate built from observed motion guarantees it). Here the estimate is the classical Broyden rank-one update of the
image Jacobian (Jagersand et al.; Hosoda and Asada): after each frame, with dq = v_{k-1} dt the camera displacement the
law commanded over the last period and ds = s_k - s_{k-1} the feature motion observed,

    L_k = L_{k-1} + alpha (ds - L_{k-1} dq) dq^T / (dq^T dq),

skipped when |dq| is below ``min_motion`` (no information, division by ~0) or the set of measured points changed;
then v = -lambda L_k^+ (s - s*) (:func:`vsp.control.base.servo_command`, so the gain, condition bound and saturation
are the scenario's). ``alpha`` in (0, 1] is the update rate (1: the secant condition L_k dq = ds holds exactly).
The initial estimate L_0 is L(s*, Z*) (``interaction = "desired"``), L(s(0), Z(0)) from the scenario's depth source at
the first frame (``"current"``) or their mean.

The estimate learns from the *commanded* motion: whatever the robot really did (saturation, errors in the robot
Jacobian, ``errors.robot_*``) is folded into L_k, which is the point of estimating it online.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from vsp.control.base import Command, ControlLaw, Goal, ServoSettings, servo_command
from vsp.control.ibvs import IBVSPoints
from vsp.features.observation import Observation
from vsp.features.partial_pose import DegenerateGeometry

Array = np.ndarray


class BroydenIBVS(ControlLaw):
    """v = -lambda L_k^+ (s - s*) with L_k updated by Broyden's rank-one rule every frame.

    Parameters
    ----------
    goal:
        Desired features.
    settings:
        Gain, condition bound, saturation.
    alpha:
        Update rate in (0, 1].
    min_motion:
        Skip the update when |dq| (m and rad together) is below this.
    interaction, depth:
        The initial estimate: L(s*, Z*) (``"desired"``), L(s(0), Z(0)) with Z from ``depth`` (``"current"``) or
        the mean.
    """

    name = "ibvs-broyden"

    def __init__(self, goal: Goal, settings: ServoSettings, alpha: float = 0.1, min_motion: float = 1e-6,
                 interaction: str = "desired", depth: str = "pose") -> None:
        if not (np.isfinite(alpha) and 0.0 < alpha <= 1.0):
            raise ValueError(f"broyden.alpha must be in (0, 1], got {alpha!r}")
        if not (np.isfinite(min_motion) and min_motion >= 0.0):
            raise ValueError(f"broyden.min_motion must be >= 0, got {min_motion!r}")
        self.goal = goal
        self.settings = settings
        self.alpha = float(alpha)
        self.min_motion = float(min_motion)
        self._initial = IBVSPoints(goal, interaction=interaction, depth=depth, settings=settings)
        self._xy_star = goal.xy_star
        self.reset()

    def reset(self) -> None:
        self._initial.reset()
        self.L: Array | None = None  # (2n, 6) the estimate, over every target point
        self._last: tuple[Array, Array, float] | None = None  # (indices, s, t) of the previous frame
        self._last_v: Array = np.zeros(6)
        self.updates = 0

    def _update(self, obs: Observation, s: Array, t: float) -> None:
        assert self.L is not None
        if self._last is None:
            return
        indices, s_prev, t_prev = self._last
        if len(indices) != len(obs.indices) or np.any(indices != obs.indices):
            return
        dq = self._last_v * (t - t_prev)
        n2 = float(dq @ dq)
        if n2 <= self.min_motion ** 2:
            return
        rows = np.stack([2 * obs.indices, 2 * obs.indices + 1], axis=1).reshape(-1)
        Lk = self.L[rows]
        self.L[rows] = Lk + self.alpha * np.outer(s - s_prev - Lk @ dq, dq) / n2
        self.updates += 1

    def compute(self, obs: Observation, t: float) -> Command:
        s = obs.xy.reshape(-1)
        error = s - self._xy_star[obs.indices].reshape(-1)
        if self.L is None:
            try:
                L0 = self._initial.interaction_matrix(obs)
            except (DegenerateGeometry, ValueError) as e:
                return Command.stop(error, "singular", reason=str(e))
            n = len(self.goal.target.points)
            self.L = np.zeros((2 * n, 6))
            rows = np.stack([2 * obs.indices, 2 * obs.indices + 1], axis=1).reshape(-1)
            if len(rows) == 2 * n:
                self.L[:] = L0
            else:  # the desired matrix covers every point; L(s(0)) only the measured ones
                self.L[:] = self._initial._L_star_all
                self.L[rows] = L0
        else:
            self._update(obs, s, t)
        rows = np.stack([2 * obs.indices, 2 * obs.indices + 1], axis=1).reshape(-1)
        cmd = servo_command(self.L[rows], error, self.settings, updates=self.updates)
        self._last = (obs.indices.copy(), s.copy(), float(t))
        self._last_v = np.asarray(cmd.velocity, dtype=float).copy()
        return cmd


def make(scenario: Any, goal: Goal) -> ControlLaw:
    """The law of a scenario with ``law = "ibvs-broyden"`` (:mod:`vsp.control.registry`)."""
    b = scenario.broyden
    return BroydenIBVS(goal, ServoSettings.from_scenario(scenario), alpha=b.alpha, min_motion=b.min_motion,
                       interaction=scenario.interaction, depth=scenario.depth)
