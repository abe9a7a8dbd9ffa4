"""The pipeline: the stages a scenario describes (:mod:`~vsp.pipeline.compose`), the per-frame step
(:mod:`~vsp.pipeline.step`), the driver that runs it once per frame (:mod:`~vsp.pipeline.driver`), the recording tap
(:mod:`~vsp.pipeline.tap`) and the run summary (:mod:`~vsp.pipeline.summary`), put together by
:class:`~vsp.pipeline.loop.ServoLoop`; one recorded run of a scenario: :func:`~vsp.pipeline.run.run_scenario`."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from vsp.pipeline.compose import build_step
from vsp.pipeline.loop import RunSummary, ServoLoop, StepResult
from vsp.pipeline.step import ServoStep

if TYPE_CHECKING:
    from vsp.pipeline.run import run_scenario

__all__ = ["RunSummary", "ServoLoop", "ServoStep", "StepResult", "build_step", "run_scenario"]


def __getattr__(name: str) -> Any:
    # run_scenario is imported at first use: its module imports the processes of a run (vsp.pipeline.processes ->
    # vsp.world.process), whose world imports vsp.pipeline.compose; loading it with the package would make
    # importing vsp.world.process first fail half-way.
    if name == "run_scenario":
        from vsp.pipeline.run import run_scenario

        return run_scenario
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
