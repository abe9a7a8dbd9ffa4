"""The batch engine: the runs of one law x error model stepped in lock-step, N at a time.

One iteration does for every active run what :class:`vsp.pipeline.loop.ServoLoop` does per frame in ideal-feature
mode: project the target with the true intrinsics from the true pose (the ideal tracker), add the run's seeded pixel
noise, hand the pixels to the law with the controller's intrinsics, classify (:mod:`vsp.atlas.outcome`, checked at
every iteration, in the loop's order) and move the camera by ``cMo <- exp(v dt)^-1 cMo``
(:func:`vsp.geometry.move_target`, the robot's one exponential map). Each step is one numpy call over the batch:
(N, n, 3) points, (N, n, 2) pixels, (N, 4, 4) poses. A run that ends is retired at once and its slot refilled from
the queue, so the batch stays full until the queue is empty.

Every law of the registry is a :class:`vsp.control.task.BatchedLaw`: the whole batch goes to one ``compute_batch``
call (:mod:`vsp.control.task` inverts the (N, k, 6) stack). What a law keeps of a run between steps (the plane normal
its homography observed, its plan, its estimated matrix) is that run's rows of the law's
:class:`vsp.run_states.RunStates`, kept here next to the engine's own per-run arrays: appended when runs join,
selected for the runs stepped, dropped when they leave. Work a law does run by run (a homography and its
decomposition, a plan) is a loop inside its batched step. A run's result depends only on its own inputs: its
scenario, its start and its noise generator (seeded per run); the batch it shares is arithmetic on separate rows.
:func:`run_batch` with one run is the per-run engine (``vsp.atlas.runner.run_ideal``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from vsp.atlas.outcome import CONVERGED, DIVERGED, LOCAL_MINIMUM, MAX_ITERATIONS, SINGULAR, TARGET_LOST
from vsp.control.base import ControlLaw, Goal
from vsp.control.task import BatchedLaw
from vsp.features.observation import BatchObservation
from vsp.geometry import move_target, pose_errors
from vsp.robot.actuation import actuation_matrix
from vsp.run_states import RunStates
from vsp.scenario import Scenario

Array = NDArray[np.float64]

#: Runs stepped together by default.
DEFAULT_BATCH = 1024


@dataclass
class RunOutcome:
    """The end of one run (the dynamic part of a result row)."""

    outcome: str
    reason: str
    iterations: int
    initial_error_px: float
    final_error_px: float
    final_translation_error_m: float
    final_rotation_error_deg: float
    min_border_margin_px: float
    camera_path_length_m: float
    max_target_distance_m: float
    max_condition_number: float
    min_velocity_ratio: float


# Per-run state, one row per active run (kept compact: retired rows are dropped, refills appended), and the value
# each starts with.
_FLOAT_STATE = {"path": 0.0, "min_margin": math.inf, "max_dist": -math.inf, "max_cond": -math.inf,
                "initial_error": math.nan, "error_px": math.nan, "last_ratio": math.nan, "min_ratio": math.inf}


class _State:
    def __init__(self, patience: int) -> None:
        self.slot: list[int] = []  # position of each active run in the input list
        self.k = np.zeros(0, dtype=np.int64)
        self.cMo = np.zeros((0, 4, 4))
        # One row per active run (see _FLOAT_STATE for their start values).
        self.path: Array = np.zeros(0)
        self.min_margin: Array = np.zeros(0)
        self.max_dist: Array = np.zeros(0)
        self.max_cond: Array = np.zeros(0)
        self.initial_error: Array = np.zeros(0)
        self.error_px: Array = np.zeros(0)
        self.last_ratio: Array = np.zeros(0)
        self.min_ratio: Array = np.zeros(0)
        self.slow = np.zeros((0, patience))
        self.slow_count = np.zeros(0, dtype=np.int64)
        self.rngs: list[np.random.Generator] = []
        self.law_state: RunStates | None = None  # the law's per-run state (None: it keeps none)
        # A run that ends is frozen (inactive) with its end until the next compaction drops it.
        self.active = np.zeros(0, dtype=bool)
        self.end_outcome = np.zeros(0, dtype=object)
        self.end_reason = np.zeros(0, dtype=object)
        self.end_iterations = np.zeros(0, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.slot)

    def extend(self, slots: list[int], cMo: list[Array], rngs: list[np.random.Generator],
               law_state: RunStates | None) -> None:
        """Append new runs (one array copy per state field for all of them)."""
        m = len(slots)
        self.slot.extend(slots)
        self.k = np.concatenate([self.k, np.zeros(m, dtype=np.int64)])
        self.cMo = np.concatenate([self.cMo, np.asarray(cMo, dtype=float).reshape(m, 4, 4)])
        for name, start in _FLOAT_STATE.items():
            setattr(self, name, np.concatenate([getattr(self, name), np.full(m, start)]))
        self.slow = np.concatenate([self.slow, np.zeros((m, self.slow.shape[1]))])
        self.slow_count = np.concatenate([self.slow_count, np.zeros(m, dtype=np.int64)])
        self.rngs.extend(rngs)
        if law_state is not None:
            self.law_state = law_state if self.law_state is None else self.law_state.appended(law_state)
        self.active = np.concatenate([self.active, np.ones(m, dtype=bool)])
        self.end_outcome = np.concatenate([self.end_outcome, np.full(m, "", dtype=object)])
        self.end_reason = np.concatenate([self.end_reason, np.full(m, "", dtype=object)])
        self.end_iterations = np.concatenate([self.end_iterations, np.zeros(m, dtype=np.int64)])

    def keep(self, keep: NDArray[np.bool_]) -> None:
        self.slot = [s for s, k in zip(self.slot, keep, strict=True) if k]
        self.rngs = [r for r, k in zip(self.rngs, keep, strict=True) if k]
        if self.law_state is not None:
            self.law_state = self.law_state.select(keep)
        self.k, self.cMo = self.k[keep], self.cMo[keep]
        self.slow, self.slow_count = self.slow[keep], self.slow_count[keep]
        self.active, self.end_iterations = self.active[keep], self.end_iterations[keep]
        self.end_outcome, self.end_reason = self.end_outcome[keep], self.end_reason[keep]
        for name in _FLOAT_STATE:
            setattr(self, name, getattr(self, name)[keep])


def run_batch(
    scenarios: Sequence[Scenario],
    goal: Goal,
    starts: Sequence[Array],
    make_law: Callable[[Scenario, Goal], ControlLaw],
    local_minimum_ratio: float = 1e-2,
    local_minimum_patience: int = 10,
    batch_size: int = DEFAULT_BATCH,
) -> list[RunOutcome]:
    """Run every run (``scenarios[i]`` from ``starts[i]``) until an outcome, ``batch_size`` at a time.

    Parameters
    ----------
    scenarios:
        One scenario per run, all of one law x error model (they differ in their start and noise seed only).
    goal:
        The goal taught for that law x error model (:func:`vsp.atlas.runner.teach_goal`).
    starts:
        The initial true pose cMo of each run.
    make_law:
        Builds a run's law (:func:`vsp.control.base.make_law`).

    Returns
    -------
    The outcome of each run, in the input order.
    """
    if not scenarios:
        return []
    s0 = scenarios[0]
    target = goal.target
    points = target.points
    n_points = len(points)
    indices = np.arange(n_points, dtype=np.int64)
    true = s0.camera.intrinsics
    scale, offset = np.array([true.px, true.py]), np.array([true.u0, true.v0])
    w1, h1 = true.width - 1.0, true.height - 1.0
    ctrl = goal.intrinsics
    uv_star = goal.uv_star
    to_normalized = np.array([1.0 / ctrl.px, 1.0 / ctrl.py])
    dt = s0.dt
    noise_std = s0.errors.pixel_noise_std
    stop_out_of_view = s0.out_of_view == "stop"
    scenario_gain = float(s0.gain)
    tolerance = s0.tolerance_px
    max_distance = s0.safety.max_target_distance_m
    max_iterations = s0.max_iterations
    centroid_o = points.mean(axis=0)
    patience = int(local_minimum_patience)
    # errors in the robot Jacobian (errors.robot_*): the screw the robot executes, shared by the batch's runs
    actuation = actuation_matrix(s0.errors.robot_rotation_deg, s0.errors.robot_scale)
    law = make_law(s0, goal)  # the runs differ in their start and noise seed only: one law steps them all
    if not isinstance(law, BatchedLaw):
        raise TypeError(f"law {s0.law!r} has no batched form (vsp.control.task.BatchedLaw)")

    results: list[RunOutcome | None] = [None] * len(scenarios)
    state = _State(patience)
    queue = 0
    cdMo = s0.pose.desired.cMo  # the runs differ in their start and noise seed only

    def refill() -> None:
        nonlocal queue
        take = range(queue, min(len(scenarios), queue + batch_size - len(state)))
        if not len(take):
            return
        queue = take.stop
        state.extend(list(take), [starts[i] for i in take],
                     [np.random.default_rng(scenarios[i].errors.seed) for i in take], law.initial_state(len(take)))

    def retire() -> None:
        """Write the results of the runs that ended, drop them from the batch and refill it."""
        where = np.flatnonzero(~state.active)
        outcome, reason, iterations = state.end_outcome, state.end_reason, state.end_iterations
        t_err, r_err = pose_errors(state.cMo[where], cdMo)
        max_cond = np.where(state.max_cond[where] > -math.inf, state.max_cond[where], math.nan)
        min_ratio = np.where(state.min_ratio[where] < math.inf, state.min_ratio[where], math.nan)
        columns = zip(where.tolist(), outcome[where], reason[where], iterations[where].tolist(),
                      state.initial_error[where].tolist(), state.error_px[where].tolist(), t_err.tolist(),
                      r_err.tolist(), state.min_margin[where].tolist(), state.path[where].tolist(),
                      state.max_dist[where].tolist(), max_cond.tolist(), min_ratio.tolist(), strict=True)
        for j, out, why, its, initial, final, t_m, r_deg, margin, path, dist, cond, ratio in columns:
            results[state.slot[j]] = RunOutcome(
                outcome=str(out), reason=str(why), iterations=its, initial_error_px=initial, final_error_px=final,
                final_translation_error_m=t_m, final_rotation_error_deg=r_deg, min_border_margin_px=margin,
                camera_path_length_m=path, max_target_distance_m=dist, max_condition_number=cond,
                min_velocity_ratio=ratio,
            )
        state.keep(state.active)
        refill()

    refill()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # such rows are classified below
        while len(state):
            n = len(state)
            active = state.active
            iterations = state.k + 1
            R, t = state.cMo[:, :3, :3], state.cMo[:, :3, 3]
            P = points @ np.swapaxes(R, 1, 2) + t[:, None, :]
            Z = P[:, :, 2]
            c = R @ centroid_o + t
            state.max_dist = np.where(active, np.maximum(state.max_dist, np.sqrt(np.einsum("ij,ij->i", c, c))),
                                      state.max_dist)
            in_front = _over_rows(np.minimum, Z) > 0.0
            uv = P[:, :, :2] / Z[:, :, None] * scale + offset
            lo, hi = _over_points(np.minimum, uv), _over_points(np.maximum, uv)
            margin = np.minimum(np.minimum(lo[:, 0], lo[:, 1]), np.minimum(w1 - hi[:, 0], h1 - hi[:, 1]))
            margin = np.where(in_front, margin, -math.inf)
            state.min_margin = np.where(active, np.minimum(state.min_margin, margin), state.min_margin)
            lost = active & (~in_front | (stop_out_of_view & (margin < 0.0)))
            done = lost.copy()
            outcome = np.full(n, "", dtype=object)
            reason = np.full(n, "", dtype=object)
            outcome[lost] = TARGET_LOST
            reason[lost & ~in_front] = "a target point is behind the camera"
            reason[lost & in_front] = "a target point left the image"
            go = np.flatnonzero(active & ~lost)
            if len(go):
                uv_go = uv[go]
                if noise_std > 0.0:
                    for r, j in enumerate(go):
                        uv_go[r] = uv_go[r] + state.rngs[j].normal(0.0, noise_std, uv_go[r].shape)
                obs = BatchObservation(indices, uv_go, ctrl, target, cMo_true=state.cMo[go])
                t_go = (state.k[go] * dt).astype(float)
                law_state = state.law_state
                if law_state is None or len(go) == n:
                    cmd = law.compute_batch(obs, t_go, law_state)
                else:
                    stepped = law_state.select(go)
                    cmd = law.compute_batch(obs, t_go, stepped)
                    law_state.assign(go, stepped)
                d = uv_go - uv_star
                error_px = _over_rows(np.maximum, np.abs(d))
                state.error_px[go] = error_px
                first = state.k[go] == 0
                state.initial_error[go[first]] = error_px[first]
                cond = cmd.condition_number
                state.max_cond[go] = np.where(cond > state.max_cond[go], cond, state.max_cond[go])
                ok = cmd.ok
                v = cmd.velocity
                speed = np.where(ok, np.sqrt(np.einsum("ij,ij->i", v, v)), 0.0)
                e = (d * to_normalized).reshape(len(go), -1)
                error_norm = np.sqrt(np.einsum("ij,ij->i", e, e))
                gain = np.where(ok, cmd.gain, scenario_gain)
                singular = ~ok
                converged = ok & (error_px < tolerance)
                rest = ok & ~converged
                ratio = np.where(error_norm > 0, speed / (gain * error_norm), math.inf)
                g_rest = go[rest]
                state.last_ratio[g_rest] = ratio[rest]
                state.min_ratio[g_rest] = np.fmin(state.min_ratio[g_rest], ratio[rest])
                slow = rest & (ratio < local_minimum_ratio)
                g_slow = go[slow]
                count = state.slow_count[g_slow]
                state.slow[g_slow, count % patience] = speed[slow]
                state.slow_count[g_slow] = count + 1
                state.slow_count[go[rest & ~slow]] = 0
                oldest = state.slow[g_slow, (count + 1) % patience]
                local_min = np.zeros(len(go), dtype=bool)
                local_min[slow] = (count + 1 >= patience) & (speed[slow] <= oldest)
                not_finite = rest & ~local_min & ~np.isfinite(speed)
                for mask, name in ((singular, SINGULAR), (converged, CONVERGED), (local_min, LOCAL_MINIMUM),
                                   (not_finite, DIVERGED)):
                    outcome[go[mask]] = name
                reason[go[singular]] = cmd.reason[singular]
                for j in go[local_min]:
                    reason[j] = f"|v|/(gain |e|) = {state.last_ratio[j]:.2g} for {patience} iterations"
                reason[go[not_finite]] = "velocity command is not finite"
                done[go] = singular | converged | local_min | not_finite
                move = go[~done[go]]
                if len(move):
                    v_move = v[~done[go]] if actuation is None else v[~done[go]] @ actuation.T
                    state.cMo[move], M = move_target(state.cMo[move], v_move, dt)
                    state.path[move] += np.sqrt(np.einsum("ij,ij->i", M[:, :3, 3], M[:, :3, 3]))
                    tm = state.cMo[move, :3, 3]
                    target_dist = np.sqrt(np.einsum("ij,ij->i", tm, tm))
                    far = ~(np.isfinite(target_dist) & (target_dist <= max_distance))
                    outcome[move[far]] = DIVERGED
                    for j, dist in zip(move[far], target_dist[far], strict=True):
                        reason[j] = f"target distance {dist:.3g} m beyond {max_distance} m"
                    done[move[far]] = True
            state.k = state.k + active
            limit = active & ~done & (state.k >= max_iterations)
            outcome[limit] = MAX_ITERATIONS
            done |= limit
            if done.any():
                state.end_outcome[done], state.end_reason[done] = outcome[done], reason[done]
                state.end_iterations[done] = iterations[done]
                state.active[done] = False
                # compact once an eighth of the batch has ended (every run's result is frozen until then)
                if n - np.count_nonzero(state.active) >= max(1, n // 8):
                    retire()
    return [r for r in results if r is not None]


def _over_rows(ufunc: np.ufunc, a: Array) -> Array:
    """``ufunc.reduce`` of each row of ``a`` (N, ...) over all its other axes: (N,). As ``a.min(axis=(1, ...))`` for
    ``np.minimum`` (min and max are exact, so the result is the same), through a contiguous transposed copy, which
    numpy reduces several times faster than a short trailing axis."""
    return ufunc.reduce(np.ascontiguousarray(a.reshape(len(a), -1).T))


def _over_points(ufunc: np.ufunc, uv: Array) -> Array:
    """``ufunc.reduce`` of (N, m, 2) pixels over their m points: (N, 2) (see :func:`_over_rows`)."""
    return ufunc.reduce(np.ascontiguousarray(uv.transpose(1, 0, 2)))
