"""Per-run state over a batch: what a batched law keeps of each of N runs between steps.

The laws are written over a leading batch dimension (:mod:`vsp.control.task`); most keep nothing between steps. Those
that do (the plane normal a homography observed, a plan, an estimated interaction matrix) keep it in a
:class:`RunStates`, one row per run, so that the atlas engine can step thousands of runs in one call and the live
loop its one run (N = 1) with the same code.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

StatesT = TypeVar("StatesT", bound="RunStates")


@dataclass
class RunStates:
    """What a batched law keeps of each run between steps, one row per run in every field (a dataclass of arrays,
    subclassed by the law: the plane normal its homography observed, its plan, its estimated matrix).

    The atlas engine keeps the state of the runs it steps next to its own per-run arrays: it appends the state of
    new runs (:meth:`appended`), hands the law the rows of the runs it steps (:meth:`select`, written back with
    :meth:`assign`) and drops the rows of ended runs (:meth:`select`). The live loop's law keeps the state of its
    one run (N = 1). A run's rows are its own: nothing a law does to one row depends on another.
    """

    def __len__(self) -> int:
        return len(getattr(self, fields(self)[0].name))

    def select(self: StatesT, rows: NDArray[Any]) -> StatesT:
        """The state of the runs ``rows`` (a boolean mask or indices), a copy."""
        return replace(self, **{f.name: getattr(self, f.name)[rows] for f in fields(self)})

    def assign(self, rows: NDArray[Any], other: "RunStates") -> None:
        """Write ``other`` (the state of the runs ``rows``, as :meth:`select` gave it) back into these rows."""
        for f in fields(self):
            getattr(self, f.name)[rows] = getattr(other, f.name)

    def appended(self: StatesT, other: StatesT) -> StatesT:
        """These runs followed by ``other``'s."""
        return replace(self, **{f.name: np.concatenate([getattr(self, f.name), getattr(other, f.name)])
                                for f in fields(self)})
