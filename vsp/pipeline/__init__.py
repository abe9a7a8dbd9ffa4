"""The pipeline: the stages a scenario describes (:mod:`~vsp.pipeline.compose`), the per-frame step
(:mod:`~vsp.pipeline.step`), the driver that runs it once per frame (:mod:`~vsp.pipeline.driver`), the recording tap
(:mod:`~vsp.pipeline.tap`) and the run summary (:mod:`~vsp.pipeline.summary`), put together by
:class:`~vsp.pipeline.loop.ServoLoop`."""

from vsp.pipeline.compose import build_step
from vsp.pipeline.loop import RunSummary, ServoLoop, StepResult, run_scenario
from vsp.pipeline.step import ServoStep

__all__ = ["RunSummary", "ServoLoop", "ServoStep", "StepResult", "build_step", "run_scenario"]
