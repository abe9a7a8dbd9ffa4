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

The law is written over a leading batch dimension (:meth:`BroydenIBVS.compute_batch`); each run's estimate and last
frame are its state (:class:`BroydenStates`); the live ``compute`` is the N = 1 case.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from vsp.control.base import BatchedControlLaw, Goal, ServoSettings
from vsp.control.ibvs import IBVSPoints, _rows
from vsp.control.task import BatchCommand, empty_command, solve_task
from vsp.features.observation import BatchObservation
from vsp.run_states import RunStates

Array = np.ndarray


@dataclass
class BroydenStates(RunStates):
    """Each run's estimate and its previous frame.

    Attributes
    ----------
    L:
        (N, 2n, 6) the estimate over every target point (nan before the run's first command).
    started:
        (N,) True once the run has an estimate.
    seen:
        (N, n) which points the previous frame measured.
    s:
        (N, 2n) the previous frame's features (normalized coordinates, nan where not measured).
    t:
        (N,) the previous frame's time.
    v:
        (N, 6) the velocity commanded at the previous frame.
    updates:
        (N,) how many updates the estimate has had.
    """

    L: Array
    started: Array
    seen: Array
    s: Array
    t: Array
    v: Array
    updates: Array

    @staticmethod
    def empty(n: int, n_points: int) -> "BroydenStates":
        return BroydenStates(np.full((n, 2 * n_points, 6), np.nan), np.zeros(n, dtype=bool),
                             np.zeros((n, n_points), dtype=bool), np.full((n, 2 * n_points), np.nan), np.zeros(n),
                             np.zeros((n, 6)), np.zeros(n, dtype=np.int64))


class BroydenIBVS(BatchedControlLaw):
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
        st = settings
        self._task = (st.gain, st.max_condition_number, st.max_linear_velocity, st.max_angular_velocity)

    def initial_state(self, n: int) -> RunStates:
        return BroydenStates.empty(n, len(self.goal.target.points))

    @property
    def L(self) -> Array | None:
        """The live run's estimate (2n, 6), None before its first command."""
        state = self.live_state
        return state.L[0] if isinstance(state, BroydenStates) and state.started[0] else None

    @property
    def updates(self) -> int:
        """How many updates the live run's estimate has had."""
        state = self.live_state
        return int(state.updates[0]) if isinstance(state, BroydenStates) else 0

    def _start(self, obs: BatchObservation, state: BroydenStates, new: np.ndarray) -> np.ndarray:
        """Give the runs ``new`` their initial estimate; returns (len(new),) why a run got none ('' if it did)."""
        sub = obs.select(new)
        L0, reason, _ = self._initial.interaction_matrices(sub, self._initial.initial_state(len(new)))
        ok = reason == ""
        rows = _rows(obs.indices)
        L = np.broadcast_to(self._initial.L_star_all, (len(new),) + self._initial.L_star_all.shape).copy()
        L[:, rows] = L0  # the desired matrix covers every point; L(s(0)) only the measured ones
        state.L[new[ok]] = L[ok]
        state.started[new[ok]] = True
        return reason

    def _update(self, obs: BatchObservation, state: BroydenStates, s: Array, t: Array) -> None:
        """L_k = L_{k-1} + alpha (ds - L_{k-1} dq) dq^T / (dq^T dq) for the started runs that saw the same points."""
        idx = obs.indices
        same = state.started & state.seen[:, idx].all(axis=1) & (state.seen.sum(axis=1) == len(idx))
        dq = state.v * (t - state.t)[:, None]
        n2 = np.einsum("ij,ij->i", dq, dq)
        go = np.flatnonzero(same & (n2 > self.min_motion ** 2))
        if not len(go):
            return
        rows = _rows(idx)
        Lk = state.L[go][:, rows]
        dq, n2 = dq[go], n2[go]
        ds = s[go] - state.s[go][:, rows]
        residual = ds - np.einsum("nij,nj->ni", Lk, dq)
        state.L[go[:, None], rows[None, :]] = Lk + self.alpha * (residual[:, :, None] * dq[:, None, :]) / n2[:, None,
                                                                                                            None]
        state.updates[go] += 1

    def compute_batch(
        self, obs: BatchObservation, t: np.ndarray | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands of N runs, each with its own estimate (``state``: :meth:`initial_state`, updated)."""
        if not isinstance(state, BroydenStates):
            raise TypeError("ibvs-broyden needs each run's BroydenStates (initial_state)")
        idx = obs.indices
        n = len(obs)
        t = np.broadcast_to(np.asarray(t, dtype=float), (n,))
        s = obs.xy.reshape(n, -1)
        error = s - self._xy_star[idx].reshape(-1)
        self._update(obs, state, s, t)
        reason = np.full(n, "", dtype=object)
        new = np.flatnonzero(~state.started)
        if len(new):
            reason[new] = self._start(obs, state, new)
        rows = _rows(idx)
        go = np.flatnonzero(reason == "")
        cmd = empty_command(n, len(rows))
        cmd.error[:] = error
        if len(go):
            part = solve_task(state.L[go][:, rows], error[go], *self._task)
            for name in ("velocity", "condition_number", "ok", "gain", "saturation", "status", "reason"):
                getattr(cmd, name)[go] = getattr(part, name)
        cmd.stop(reason != "", "singular", reason[reason != ""])
        cmd.extras["updates"] = state.updates.copy()
        state.seen[go] = False
        state.seen[go[:, None], idx[None, :]] = True
        s_all = np.full((len(go), state.s.shape[1]), np.nan)
        s_all[:, rows] = s[go]
        state.s[go], state.t[go], state.v[go] = s_all, t[go], cmd.velocity[go]
        return cmd


def make(scenario: Any, goal: Goal) -> BatchedControlLaw:
    """The law of a scenario with ``law = "ibvs-broyden"`` (:mod:`vsp.control.registry`)."""
    b = scenario.broyden
    return BroydenIBVS(goal, ServoSettings.from_scenario(scenario), alpha=b.alpha, min_motion=b.min_motion,
                       interaction=scenario.interaction, depth=scenario.depth)
