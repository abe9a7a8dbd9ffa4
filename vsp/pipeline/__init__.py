"""The orchestrator: builds the stages a scenario describes and runs them once per frame."""

from vsp.pipeline.loop import RunSummary, ServoLoop, run_scenario

__all__ = ["RunSummary", "ServoLoop", "run_scenario"]
