"""The pipeline: the stages a scenario describes (:mod:`~vsp.pipeline.compose`), the per-frame step
(:mod:`~vsp.pipeline.step`), the driver that runs it once per frame (:mod:`~vsp.pipeline.driver`), the recording tap
(:mod:`~vsp.pipeline.tap`) and the run summary (:mod:`~vsp.pipeline.summary`), put together by
:class:`~vsp.pipeline.loop.ServoLoop`."""

from vsp.pipeline.loop import RunSummary, ServoLoop, StepResult, run_scenario

__all__ = ["RunSummary", "ServoLoop", "StepResult", "run_scenario"]
