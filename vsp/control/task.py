"""The task: ``v = -lambda L^+ e`` over a leading batch dimension, the one place where a law's matrix is inverted.

Every law stacks its features' interaction matrices into ``L`` and their errors into ``e``; this module inverts, picks
the gain (constant or adaptive), refuses ill-conditioned matrices and saturates, for N runs at once: ``L`` is
(N, k, 6), ``e`` (N, k). The live loop calls it with N = 1 (:func:`vsp.control.base.servo_command`), the atlas with
a whole batch of runs (:mod:`vsp.atlas.batch`); a run's command depends on its own rows only (LAPACK inverts each
matrix of the stack on its own), so a batched run equals the same run alone.

:class:`BatchCommand` is the batched :class:`vsp.control.base.Command`: one row per run.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from vsp.control.gain import Gain
from vsp.features.observation import BatchObservation
from vsp.run_states import RunStates

Array = NDArray[np.float64]

OK = "ok"
SINGULAR = "singular"
ILL_CONDITIONED = "ill-conditioned interaction matrix"


@dataclass
class BatchCommand:
    """The output of a law for N runs.

    Attributes
    ----------
    velocity:
        (N, 6) camera velocity screws (v, w), camera frame; zero where ``ok`` is False.
    error:
        (N, k) task errors.
    condition_number:
        (N,) condition numbers of the inverted matrices (nan where none).
    ok:
        (N,) True where the law moves (status ``"ok"``).
    gain:
        (N,) the gain lambda each run used.
    saturation:
        (N,) the saturation factor applied to each screw (1: none).
    status:
        (N,) the status of each run: ``"ok"``, ``"singular"`` or a law's own (``"planning_failed"``).
    reason:
        (N,) why a run was stopped (empty where ``ok``).
    extras:
        Law-specific per-run arrays or lists for the recording (N = 1: plain values).
    """

    velocity: Array
    error: Array
    condition_number: Array
    ok: NDArray[np.bool_]
    gain: Array
    saturation: Array
    status: NDArray[np.object_]
    reason: NDArray[np.object_]
    extras: dict[str, object] = field(default_factory=dict)

    def stop(
        self, where: NDArray[np.bool_], status: str, reason: str | NDArray[np.object_], keep_condition: bool = False
    ) -> None:
        """Stop the runs ``where`` (zero velocity) with ``status`` and ``reason`` (one, or one per stopped run); their
        condition number becomes nan unless ``keep_condition`` (a law that stops before inverting anything)."""
        if not np.any(where):
            return
        self.velocity[where] = 0.0
        self.ok[where] = False
        self.status[where] = status
        self.reason[where] = reason
        if not keep_condition:
            self.condition_number[where] = np.nan


def gain_batch(gain: Gain, error: Array) -> Array:
    """(N,) lambda of :class:`~vsp.control.gain.Gain` for the task errors ``error`` (N, k): the formula of
    :meth:`Gain.__call__` on each row."""
    n = len(error)
    if not gain.adaptive:
        return np.full(n, gain.value)
    x = np.max(np.abs(error), axis=1) if error.shape[1] else np.zeros(n)
    span = gain.at_zero - gain.at_infinity
    if span == 0.0:
        return np.full(n, gain.at_zero)
    return gain.at_infinity + span * np.exp(-gain.slope_at_zero * x / abs(span))


def saturation_batch(velocity: Array, max_linear: float, max_angular: float) -> Array:
    """(N,) the factor of :func:`~vsp.control.gain.saturate_velocity` for each screw of ``velocity`` (N, 6)."""
    factor = np.ones(len(velocity))
    if max_linear > 0.0:
        lin = np.sqrt(np.einsum("ij,ij->i", velocity[:, :3], velocity[:, :3]))
        over = lin > max_linear
        factor = np.where(over, np.minimum(factor, max_linear / np.where(over, lin, 1.0)), factor)
    if max_angular > 0.0:
        ang = np.sqrt(np.einsum("ij,ij->i", velocity[:, 3:], velocity[:, 3:]))
        over = ang > max_angular
        factor = np.where(over, np.minimum(factor, max_angular / np.where(over, ang, 1.0)), factor)
    return factor


def pinv_batch(L: Array) -> tuple[Array, Array]:
    """Moore-Penrose pseudo-inverses (N, 6, k) of ``L`` (N, k, 6) and their condition numbers (N,).

    As :func:`vsp.control.base.damped_pinv` for each matrix: singular values below ``max(k, 6) eps s_max`` are
    dropped; the condition number is ``s_max / s_min`` (inf when ``s_min`` is 0). A matrix that is not finite gets
    a nan pseudo-inverse and an infinite condition number. Native (:func:`vsp._core.pseudo_inverses`, one call for
    the stack, matrix by matrix without the GIL): a full-rank matrix of condition number up to 1e3 through the
    eigen-decomposition of ``L^T L`` (relative error below about 1e-10), every other through its SVD; about 2.5 us
    a matrix where numpy's stacked SVD takes about 7 (docs/performance.md).
    """
    from vsp._core import pseudo_inverses  # loaded at first use

    return pseudo_inverses(np.ascontiguousarray(L, dtype=float))


def solve_task(
    L: Array,
    error: Array,
    gain: Gain | Array,
    max_condition_number: float,
    max_linear_velocity: float = 0.0,
    max_angular_velocity: float = 0.0,
    feed_forward: Array | None = None,
    inverse: tuple[Array, Array] | None = None,
) -> BatchCommand:
    """``v = -lambda L^+ e (+ feed_forward)``, saturated, for N runs; ``"singular"`` where L's condition number is not
    finite or exceeds ``max_condition_number``.

    Parameters
    ----------
    L:
        (N, k, 6) interaction matrices.
    error:
        (N, k) task errors.
    gain:
        The law's gain, or (N,) the lambda of each run (a law whose runs are in different phases).
    feed_forward:
        (N, 6) added to ``-lambda L^+ e`` before the saturation (a planned motion), or None.
    inverse:
        ``pinv_batch(L)`` when the caller has it (a constant L, such as L(s*, Z*), inverted once): (N or 1, 6, k)
        and (N or 1,), broadcast over the runs; ``L`` is then not read.
    """
    n = len(error)
    P, cond = pinv_batch(L) if inverse is None else inverse
    if len(P) != n:
        P, cond = np.broadcast_to(P, (n,) + P.shape[1:]), np.broadcast_to(cond, (n,)).copy()
    lam = gain_batch(gain, error) if isinstance(gain, Gain) else np.asarray(gain, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        velocity = ((-lam[:, None, None] * P) @ error[:, :, None])[:, :, 0]
        if feed_forward is not None:
            velocity = velocity + feed_forward
    ok = np.isfinite(cond) & (cond <= max_condition_number)
    velocity[~ok] = 0.0
    factor = saturation_batch(velocity, max_linear_velocity, max_angular_velocity)
    velocity = velocity * factor[:, None]
    status = np.full(n, OK, dtype=object)
    reason = np.full(n, "", dtype=object)
    if not ok.all():
        status[~ok], reason[~ok] = SINGULAR, ILL_CONDITIONED
    return BatchCommand(velocity, error, cond, ok, lam, factor, status, reason)


def empty_command(n: int, k: int) -> BatchCommand:
    """A batch of N stopped commands (zero velocity, status ``"ok"`` to be set by the caller)."""
    return BatchCommand(
        np.zeros((n, 6)), np.zeros((n, k)), np.full(n, np.nan), np.ones(n, dtype=bool), np.zeros(n), np.ones(n),
        np.full(n, OK, dtype=object), np.full(n, "", dtype=object),
    )


class BatchedLaw(abc.ABC):
    """A law with a batched form: :meth:`compute_batch` gives the commands of N runs at once (the live ``compute`` is
    its N = 1 case, :class:`vsp.control.base.BatchedControlLaw`)."""

    def initial_state(self, n: int) -> RunStates | None:
        """The state of ``n`` runs that have not started (None: the law keeps nothing between steps)."""
        return None

    @abc.abstractmethod
    def compute_batch(
        self, obs: BatchObservation, t: Array | float = 0.0, state: RunStates | None = None
    ) -> BatchCommand:
        """The commands for the N runs of ``obs`` at times ``t`` (s since each run's start); ``state``: the runs'
        rows of :meth:`initial_state` (updated in place), for a law that keeps one."""
