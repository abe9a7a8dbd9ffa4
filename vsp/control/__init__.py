"""Control laws: one module per law, each citing the paper equations it implements.

:func:`make_law` builds the law a scenario names; every law follows :class:`vsp.control.base.ControlLaw`.
"""

from vsp.control.base import Command, ControlLaw, Goal, make_law

__all__ = ["Command", "ControlLaw", "Goal", "make_law"]
