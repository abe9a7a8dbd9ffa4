"""What a reproduction returns: the numbers it measured, the checks of the claim, figures and notes."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class Quantity:
    """One measured number (or short text) of a reproduction.

    Attributes
    ----------
    key:
        Stable identifier (tests and the report's side-by-side columns use it).
    label:
        What it is, for the table.
    value:
        The number (float or int), or a short text (a run's status).
    unit:
        Unit of ``value`` ("" for none).
    paper:
        What the seed paper reports for it ("" when it reports nothing comparable).
    digits:
        Significant digits shown.
    """

    key: str
    label: str
    value: float | int | str
    unit: str = ""
    paper: str = ""
    digits: int = 3

    def formatted(self) -> str:
        v = self.value
        if isinstance(v, str):
            return v
        if isinstance(v, (bool,)):
            return "yes" if v else "no"
        if isinstance(v, int):
            return f"{v}{' ' + self.unit if self.unit else ''}"
        x = float(v)
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            text = "inf" if x > 0 else "-inf"
        elif x == 0.0:
            text = "0"
        elif abs(x) >= 10 ** self.digits or abs(x) < 10 ** -(self.digits + 1):
            text = f"{x:.{max(self.digits - 1, 1)}e}"
        else:
            text = f"{x:.{self.digits}g}"
        return f"{text}{' ' + self.unit if self.unit else ''}"


@dataclass(frozen=True)
class Check:
    """One statement of the claim, and whether this reproduction's numbers support it."""

    statement: str
    holds: bool
    detail: str = ""


#: The verdicts a summary row may give, strongest first. A verdict is never stronger than the check behind it.
VERDICTS = ("reproduced", "partly", "contradicts", "not reproduced")


@dataclass(frozen=True)
class Verdict:
    """One row of the summary table: what the seed says, what vsp measured, how it was checked, the verdict.

    Attributes
    ----------
    seed:
        The seed's statement or number.
    measured:
        vsp's number (or short outcome).
    check:
        How the two were compared (the test the verdict rests on).
    verdict:
        One of :data:`VERDICTS`.
    """

    seed: str
    measured: str
    check: str
    verdict: str

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {', '.join(VERDICTS)}, got {self.verdict!r}")


@dataclass
class ClaimResult:
    """The outcome of reproducing one claim in one feature mode.

    Attributes
    ----------
    number, slug, title:
        The claim's number (the issue's), short name (figure file names) and title.
    mode:
        ``"ideal"`` or ``"rendered"``.
    scenarios:
        The ``paper:NAME`` scenarios it ran (``vsp run paper:NAME`` runs each one alone).
    quantities:
        The numbers, in table order.
    checks:
        The claim's statements and whether they hold here.
    figures:
        PNG files written (empty when no figure directory was given).
    notes:
        Markdown paragraphs: how the numbers were obtained, what disagrees with the paper.
    verdicts:
        The claim's rows of the summary table (:class:`Verdict`); none: one row from the checks.
    data:
        Anything else a test may want (arrays, runs), not written to the report.
    """

    number: int
    slug: str
    title: str
    mode: str
    scenarios: list[str] = field(default_factory=list)
    quantities: list[Quantity] = field(default_factory=list)
    checks: list[Check] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    verdicts: list[Verdict] = field(default_factory=list)
    data: dict[str, Any] = field(default_factory=dict)

    def add(self, key: str, label: str, value: float | int | str, unit: str = "", paper: str = "",
            digits: int = 3) -> float | int | str:
        """Append a quantity; returns its value."""
        if any(q.key == key for q in self.quantities):
            raise ValueError(f"claim {self.number}: quantity {key!r} added twice")
        self.quantities.append(Quantity(key, label, value, unit, paper, digits))
        return value

    def check(self, statement: str, holds: bool, detail: str = "") -> bool:
        """Append a check; returns ``holds``."""
        self.checks.append(Check(statement, bool(holds), detail))
        return bool(holds)

    def verdict(self, seed: str, measured: str, check: str, verdict: str) -> Verdict:
        """Append a row of the summary table; returns it."""
        row = Verdict(seed, measured, check, verdict)
        self.verdicts.append(row)
        return row

    def verdict_from_checks(self, seed: str, *prefixes: str) -> Verdict:
        """A summary row from the checks whose statement starts with one of ``prefixes``: their details as what was
        measured, their statements as the check; reproduced when all hold, not reproduced when none, else partly."""
        checks = [c for c in self.checks if c.statement.startswith(prefixes)]
        if not checks:
            raise ValueError(f"claim {self.number}: no check starts with {prefixes!r}")
        held = sum(c.holds for c in checks)
        verdict = "reproduced" if held == len(checks) else "not reproduced" if held == 0 else "partly"
        measured = "; ".join(c.detail or ("yes" if c.holds else "no") for c in checks)
        check = "; ".join(c.statement for c in checks) + f" ({held}/{len(checks)} hold)"
        return self.verdict(seed, measured, check, verdict)

    def value(self, key: str) -> float | int | str:
        """The value of quantity ``key`` (KeyError naming the known keys when absent)."""
        for q in self.quantities:
            if q.key == key:
                return q.value
        raise KeyError(f"claim {self.number} ({self.mode}): no quantity {key!r} "
                       f"(known: {', '.join(q.key for q in self.quantities)})")

    @property
    def holds(self) -> bool:
        """True when every check holds."""
        return all(c.holds for c in self.checks)
