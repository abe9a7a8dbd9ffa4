"""What a what-if replay may change in a recorded scenario, and the scenario it replays."""

from __future__ import annotations

from typing import Any

from vsp.overrides import apply_overrides, flatten
from vsp.scenario import Scenario, ScenarioError, scenario_from_dict

#: Scenario keys a what-if may change: they act on what the controller makes of the frames, not on the frames.
OVERRIDABLE = {
    "law", "gain", "interaction", "depth", "reference_point", "out_of_view", "tolerance_px", "tracker", "errors",
    "safety", "adaptive_gain", "planning",
}
#: Keys that shape the recorded frames themselves: changing them in an open-loop replay would be meaningless.
FIXED = {
    "camera": "the frames were taken with the recorded camera",
    "target": "the frames show the recorded target",
    "pose": "the frames were taken along the recorded camera path (the goal is taught from pose.desired)",
    "features": "rendered or ideal is how the frames were made",
    "name": "it names the recording",
    "schema_version": "it is the file format",
    "max_iterations": "replay goes through every recorded frame",
    "errors.image_noise_std": "image noise is in the recorded frames already",
    "errors.blur_sigma": "blur is in the recorded frames already",
}


def replay_scenario(recorded: dict[str, Any], overrides: dict[str, Any] | None) -> Scenario:
    """The scenario to replay: the recorded one with ``overrides`` (nested dict, e.g. ``{"law": "pbvs",
    "tracker": {"quad_decimate": 2.0}}``) applied and validated.

    Raises
    ------
    ScenarioError
        An override of a key that shapes the recorded frames (see :data:`FIXED`), or an invalid value.
    """
    flat = flatten(overrides or {})  # the overrides of vsp run --set and vsp.load_scenario: one implementation
    for key in flat:
        top = key.split(".")[0]
        if key in FIXED or top in FIXED:
            reason = FIXED.get(key, FIXED.get(top, ""))
            raise ScenarioError(f"replay: {key} cannot be changed in a replay: {reason}")
        if top not in OVERRIDABLE:
            raise ScenarioError(f"replay: unknown or unsupported override {key!r} (allowed: {sorted(OVERRIDABLE)})")
    try:
        return scenario_from_dict(apply_overrides(recorded, flat))
    except ScenarioError as e:
        raise ScenarioError(f"replay: {e}") from e
