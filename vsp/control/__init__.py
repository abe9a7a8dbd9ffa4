"""Control stage: the laws (one list: :mod:`vsp.control.registry`) turn observed features into a velocity screw.

:func:`make_law` builds the law a scenario names; every law follows :class:`vsp.control.base.ControlLaw`.
"""

from vsp.control.base import Command, ControlLaw, Goal, PlanningLaw
from vsp.control.registry import LAW_NAMES, make_law

__all__ = ["LAW_NAMES", "Command", "ControlLaw", "Goal", "PlanningLaw", "make_law"]
