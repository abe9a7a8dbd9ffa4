"""The batch engine: the runs of one law x error model stepped in lock-step, N at a time.

One iteration does for every active run what :class:`vsp.pipeline.loop.ServoLoop` does per frame in ideal-feature
mode: project the target with the true intrinsics from the true pose (the ideal tracker), add the run's seeded pixel
noise, hand the pixels to the law with the controller's intrinsics, classify (:mod:`vsp.atlas.outcome`, checked at
every iteration, in the loop's order) and move the camera by ``cMo <- exp(v dt)^-1 cMo``
(:func:`vsp.geometry.move_target`, the robot's one exponential map). Each step is one numpy call over the batch:
(N, n, 3) points, (N, n, 2) pixels, (N, 4, 4) poses. A run that ends is retired at once and its slot refilled from
the queue, so the batch stays full until the queue is empty.

Laws with a batched form (:class:`vsp.control.task.BatchedLaw` whose ``batchable`` holds: IBVS on points with the
true, pose or desired depth) get the whole batch in one ``compute_batch`` call (:mod:`vsp.control.task` inverts the
(N, 2n, 6) stack); every other law is called run by run, each run with its own law object (its own plan, its own
homography normal), through its live ``compute``. Either way a run's result depends only on its own inputs: its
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
from vsp.control.task import BatchCommand, BatchedLaw, empty_command
from vsp.features.observation import BatchObservation, Observation
from vsp.geometry import move_target, pose_error
from vsp.robot.actuation import actuation_matrix
from vsp.scenario import Scenario

Array = NDArray[np.float64]

#: Runs stepped together by default.
DEFAULT_BATCH = 256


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


# Per-run state, one row per active run (kept compact: retired rows are dropped, refills appended).
_FLOAT_STATE = ("path", "min_margin", "max_dist", "max_cond", "initial_error", "error_px", "last_ratio", "min_ratio")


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
        self.laws: list[ControlLaw] = []

    def __len__(self) -> int:
        return len(self.slot)

    def append(self, slot: int, cMo: Array, rng: np.random.Generator, law: ControlLaw | None) -> None:
        self.slot.append(slot)
        self.k = np.append(self.k, 0)
        self.cMo = np.concatenate([self.cMo, np.asarray(cMo, dtype=float)[None]])
        init = {"path": 0.0, "min_margin": math.inf, "max_dist": -math.inf, "max_cond": -math.inf,
                "initial_error": math.nan, "error_px": math.nan, "last_ratio": math.nan, "min_ratio": math.inf}
        for name in _FLOAT_STATE:
            setattr(self, name, np.append(getattr(self, name), init[name]))
        self.slow = np.concatenate([self.slow, np.zeros((1, self.slow.shape[1]))])
        self.slow_count = np.append(self.slow_count, 0)
        self.rngs.append(rng)
        if law is not None:
            self.laws.append(law)

    def keep(self, keep: NDArray[np.bool_]) -> None:
        self.slot = [s for s, k in zip(self.slot, keep, strict=True) if k]
        self.rngs = [r for r, k in zip(self.rngs, keep, strict=True) if k]
        if self.laws:
            self.laws = [law for law, k in zip(self.laws, keep, strict=True) if k]
        self.k, self.cMo = self.k[keep], self.cMo[keep]
        self.slow, self.slow_count = self.slow[keep], self.slow_count[keep]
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
    law0 = make_law(s0, goal)
    batch_law = law0 if isinstance(law0, BatchedLaw) and law0.batchable else None
    batched = batch_law is not None

    results: list[RunOutcome | None] = [None] * len(scenarios)
    state = _State(patience)
    queue = 0

    def refill() -> None:
        nonlocal queue
        while len(state) < batch_size and queue < len(scenarios):
            i = queue
            queue += 1
            law = None if batched else (law0 if i == 0 else make_law(scenarios[i], goal))
            state.append(i, starts[i], np.random.default_rng(scenarios[i].errors.seed), law)

    def retire(rows: NDArray[np.bool_], outcome: str | NDArray[np.object_], reason: str | Sequence[str],
               iterations: NDArray[np.int64]) -> None:
        where = np.flatnonzero(rows)
        outcomes = np.broadcast_to(np.asarray(outcome, dtype=object), rows.shape)
        reasons = [reason] * len(rows) if isinstance(reason, str) else list(reason)
        for j in where:
            t_err, r_err = pose_error(state.cMo[j], scenarios[state.slot[j]].pose.desired.cMo)
            results[state.slot[j]] = RunOutcome(
                outcome=str(outcomes[j]),
                reason=str(reasons[j]),
                iterations=int(iterations[j]),
                initial_error_px=float(state.initial_error[j]),
                final_error_px=float(state.error_px[j]),
                final_translation_error_m=t_err,
                final_rotation_error_deg=r_err,
                min_border_margin_px=float(state.min_margin[j]),
                camera_path_length_m=float(state.path[j]),
                max_target_distance_m=float(state.max_dist[j]),
                max_condition_number=float(state.max_cond[j]) if state.max_cond[j] > -math.inf else math.nan,
                min_velocity_ratio=float(state.min_ratio[j]) if state.min_ratio[j] < math.inf else math.nan,
            )

    refill()
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # such rows are classified below
        while len(state):
            n = len(state)
            iterations = state.k + 1
            R, t = state.cMo[:, :3, :3], state.cMo[:, :3, 3]
            P = points @ np.swapaxes(R, 1, 2) + t[:, None, :]
            Z = P[:, :, 2]
            c = R @ centroid_o + t
            state.max_dist = np.maximum(state.max_dist, np.sqrt(np.einsum("ij,ij->i", c, c)))
            in_front = Z.min(axis=1) > 0.0
            uv = P[:, :, :2] / Z[:, :, None] * scale + offset
            lo, hi = uv.min(axis=1), uv.max(axis=1)
            margin = np.minimum(np.minimum(lo[:, 0], lo[:, 1]), np.minimum(w1 - hi[:, 0], h1 - hi[:, 1]))
            margin = np.where(in_front, margin, -math.inf)
            state.min_margin = np.minimum(state.min_margin, margin)
            lost = ~in_front | (stop_out_of_view & (margin < 0.0))
            done = lost.copy()
            outcome = np.full(n, "", dtype=object)
            reason = np.full(n, "", dtype=object)
            outcome[lost] = TARGET_LOST
            reason[lost & ~in_front] = "a target point is behind the camera"
            reason[lost & in_front] = "a target point left the image"
            go = np.flatnonzero(~lost)
            if len(go):
                uv_go = uv[go]
                if noise_std > 0.0:
                    for r, j in enumerate(go):
                        uv_go[r] = uv_go[r] + state.rngs[j].normal(0.0, noise_std, uv_go[r].shape)
                if batched:
                    obs = BatchObservation(indices, uv_go, ctrl, target, cMo_true=state.cMo[go])
                    assert batch_law is not None
                    cmd = batch_law.compute_batch(obs, (state.k[go] * dt).astype(float))
                else:
                    t_run = (state.k * dt).astype(float)
                    cmd = _per_run(state.laws, go, uv_go, indices, ctrl, target, state.cMo, t_run, scenario_gain)
                d = uv_go - uv_star
                error_px = np.abs(d).max(axis=(1, 2))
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
            state.k = state.k + 1
            limit = ~done & (state.k >= max_iterations)
            outcome[limit] = MAX_ITERATIONS
            done |= limit
            if done.any():
                retire(done, outcome, list(reason), iterations)
                state.keep(~done)
                refill()
    return [r for r in results if r is not None]


def _per_run(
    laws: list[ControlLaw], go: NDArray[np.intp], uv: Array, indices: NDArray[np.int64], ctrl: object, target: object,
    cMo: Array, t: Array, scenario_gain: float,
) -> BatchCommand:
    """The commands of laws without a batched form: each run's own law object, called through its live ``compute``."""
    cmd = empty_command(len(go), 2 * len(indices))
    for r, j in enumerate(go):
        obs = Observation(indices, uv[r], ctrl, target, cMo_true=cMo[j].copy())  # type: ignore[arg-type]
        c = laws[j].compute(obs, float(t[j]))
        ok = c.status == "ok"
        cmd.velocity[r] = c.velocity
        cmd.condition_number[r] = c.condition_number
        cmd.ok[r] = ok
        cmd.status[r] = c.status
        cmd.gain[r] = float(c.extras.get("gain", scenario_gain)) if ok else scenario_gain
        if not ok:
            cmd.reason[r] = str(c.extras.get("reason", c.status))
    return cmd
