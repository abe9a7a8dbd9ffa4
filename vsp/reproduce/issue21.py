"""What the claims added by issue 21 (numbered from 11) share: their part of the summary, and their verdict rows.

The report groups claims by their module's ``SUMMARY_SECTION``; each claim states its verdicts (the seed's
statement, vsp's number, the check, one of reproduced / partly / contradicts / not reproduced) through
:func:`add_verdict`, which writes each as a note of the claim's section and uses :meth:`ClaimResult.verdict` (a
summary row) where the result type has it, else keeps the rows in ``ClaimResult.data["verdicts"]``.
"""

from __future__ import annotations

from vsp.reproduce.result import ClaimResult

SUMMARY_SECTION = "Claims not covered before (issue 21)"
VERDICTS = ("reproduced", "partly", "contradicts", "not reproduced")


def add_verdict(res: ClaimResult, seed: str, measured: str, check: str, verdict: str) -> None:
    """Append one summary row to ``res`` (ValueError for a verdict not in :data:`VERDICTS`)."""
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {', '.join(VERDICTS)}, got {verdict!r}")
    res.notes.append(f"Verdict: **{verdict}**. The seed: {seed}. vsp: {measured}. Check: {check}.")
    method = getattr(res, "verdict", None)
    if callable(method):
        method(seed, measured, check, verdict)
    else:
        res.data.setdefault("verdicts", []).append(
            {"seed": seed, "measured": measured, "check": check, "verdict": verdict})


def verdicts_of(res: ClaimResult) -> list[str]:
    """The verdicts (words only) recorded on ``res`` by :func:`add_verdict`, in order."""
    rows = getattr(res, "verdicts", None)
    if rows:
        return [str(v.verdict) for v in rows]
    return [str(v["verdict"]) for v in res.data.get("verdicts", [])]
