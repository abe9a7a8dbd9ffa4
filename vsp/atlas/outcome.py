"""The outcome classes of an atlas run and the per-iteration classifier.

Every run ends in exactly one class, decided at the first iteration where one of these holds, checked in this order
(the order of :class:`vsp.pipeline.loop.ServoLoop`):

1. ``target_lost``: a target point is behind the camera, or (``out_of_view = "stop"``) outside the image (the
   run's ``reason`` says which; ``vsp run`` ends such a run with the same status and reason);
2. ``singular``: the law refused to move (``Command.status != "ok"``: ill-conditioned interaction matrix, depth <= 0);
3. ``converged``: the largest pixel error is below ``tolerance_px``;
4. ``local_minimum``: the camera has (almost) stopped while the error is above tolerance: ``|v| / (gain |e|)`` below
   ``local_minimum_ratio`` for ``local_minimum_patience`` iterations in a row, and ``|v|`` not larger than at the
   start of those iterations (``|v|`` the norm of the velocity screw asked for, ``|e|`` the norm of the image error in
   normalized coordinates). Near a regular convergence ``e ~ L dx`` lies in the range of ``L``, so with
   ``v = -gain L^+ e`` and ``|L^+ e| >= |e| / |L|`` the ratio stays of the order of the depth, while at a local
   minimum ``e`` lies in the kernel of the law and the ratio goes to zero. A camera that is slow but speeding up (the
   start of a planned trajectory, which leaves
   with zero velocity) is not in a local minimum;
5. ``diverged``: after the motion, the target origin is farther than ``safety.max_target_distance_m`` (or the pose is
   no longer finite);
6. ``max_iterations``: none of the above within ``max_iterations``.

The names are ``vsp run``'s statuses; ``local_minimum`` is the atlas's own (``vsp run`` goes on until
``max_iterations``). Results written before the names were unified say ``left_image`` and ``iteration_limit``:
:func:`canonical_outcome` maps them (:data:`RENAMED`), so a sweep resumes over old results.

``invalid_start`` marks a sampled start with the target not fully in view; it is no run and no success-rate
denominator counts it.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

CONVERGED = "converged"
TARGET_LOST = "target_lost"
LOCAL_MINIMUM = "local_minimum"
SINGULAR = "singular"
DIVERGED = "diverged"
MAX_ITERATIONS = "max_iterations"
INVALID_START = "invalid_start"

#: Run outcomes, in the order plots and tables list them.
OUTCOMES = (CONVERGED, TARGET_LOST, LOCAL_MINIMUM, SINGULAR, DIVERGED, MAX_ITERATIONS)

#: Outcome names of earlier vsp versions -> today's (``vsp run``'s words).
RENAMED = {"left_image": TARGET_LOST, "iteration_limit": MAX_ITERATIONS}


def canonical_outcome(name: str) -> str:
    """Today's name of an outcome class (an old name mapped by :data:`RENAMED`, any other name as it is)."""
    return RENAMED.get(name, name)


@dataclass
class OutcomeClassifier:
    """Decides, iteration by iteration, whether a run has ended and how.

    Parameters
    ----------
    tolerance_px:
        Convergence threshold on the largest pixel error.
    max_target_distance_m:
        Beyond this target distance the run has diverged.
    gain:
        The law's gain lambda (scales the local-minimum ratio).
    local_minimum_ratio, local_minimum_patience:
        See the module docstring.
    """

    tolerance_px: float
    max_target_distance_m: float
    gain: float
    local_minimum_ratio: float = 1e-2
    local_minimum_patience: int = 10
    last_ratio: float = math.nan
    min_ratio: float = math.inf
    _slow_speeds: deque[float] = field(default_factory=deque, repr=False)

    def before_motion(
        self,
        in_front: bool,
        in_image: bool,
        stop_out_of_view: bool,
        law_status: str,
        error_px: float,
        error_norm: float,
        speed: float,
    ) -> str | None:
        """The outcome decided by this iteration's measurement and command, or None to go on.

        ``error_px``: largest pixel error; ``error_norm``: norm of the image error in normalized coordinates;
        ``speed``: norm of the velocity screw the law asks for.
        """
        if not in_front or (stop_out_of_view and not in_image):
            return TARGET_LOST
        if law_status != "ok":
            return SINGULAR
        if error_px < self.tolerance_px:
            return CONVERGED
        self.last_ratio = speed / (self.gain * error_norm) if error_norm > 0 else math.inf
        self.min_ratio = min(self.min_ratio, self.last_ratio)
        slow = self._slow_speeds
        if self.last_ratio < self.local_minimum_ratio:
            slow.append(speed)
            if len(slow) > self.local_minimum_patience:
                slow.popleft()
            if len(slow) >= self.local_minimum_patience and speed <= slow[0]:
                return LOCAL_MINIMUM
        else:
            slow.clear()
        return None

    def after_motion(self, target_distance_m: float) -> str | None:
        """``diverged`` when the target got too far (or the pose is not finite), else None."""
        if not math.isfinite(target_distance_m) or target_distance_m > self.max_target_distance_m:
            return DIVERGED
        return None
