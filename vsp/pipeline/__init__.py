"""The orchestrator: builds the stages a scenario describes and runs them once per frame."""

from vsp.pipeline.loop import RunSummary, ServoLoop, StepResult, run_scenario

__all__ = ["RunSummary", "ServoLoop", "StepResult", "run_scenario"]
