"""The recorded layout: every message of a fresh recording validates against its embedded schema, every schema
declares every key, the layout version is in the file, and readers take newer minor versions."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from vsp.analysis.recording import RecordingError, load_recording
from vsp.control.registry import LAW_NAMES
from vsp.layout import schemas, topics, version
from vsp.pipeline import run_scenario
from vsp.recorder import Recorder
from vsp.replay import replay
from vsp.scenario import Scenario, load_scenario
from vsp.scenarios import resolve


def _scenario(law: str, features: str = "ideal", frames: int = 12) -> Scenario:
    settings: dict[str, Any] = {"name": f"layout-{law}", "law": law, "features": features, "max_iterations": frames}
    if law == "planned":
        settings["planning"] = {"max_steps": 400, "duration_s": 0.3}
    return load_scenario(resolve("default")).replace(**settings)


def _messages(path: Path) -> list[tuple[Any, Any, Any]]:
    with open(path, "rb") as f:
        return list(make_reader(f).iter_messages())


def _assert_valid(path: Path) -> dict[str, int]:
    """Every JSON message of ``path`` validates against the schema embedded in the file; per-topic counts."""
    counts: dict[str, int] = {}
    for schema, channel, message in _messages(path):
        counts[channel.topic] = counts.get(channel.topic, 0) + 1
        if channel.message_encoding != "json":
            continue
        embedded = json.loads(schema.data)
        jsonschema.Draft202012Validator.check_schema(embedded)
        jsonschema.validate(json.loads(message.data), embedded, cls=jsonschema.Draft202012Validator)
    return counts


@pytest.mark.parametrize("law", LAW_NAMES)
def test_every_message_of_a_fresh_recording_of_each_law_validates_against_its_embedded_schema(tmp_path, law):
    """An ideal-feature run of every law (law ``planned`` records its plan and tracking too), then a what-if replay
    of it to a new file: every JSON message in both files is valid under the schema the file carries, and those
    schemas refuse keys they do not declare."""
    path = tmp_path / f"{law}.mcap"
    summary = run_scenario(_scenario(law), path)
    counts = _assert_valid(path)
    assert counts[topics.COMMAND] == summary.frames > 0 and counts[topics.SUMMARY] == 1
    if law == "planned":
        assert counts[topics.PLAN] == 1 and counts[topics.TRACKING] == summary.frames
    out = tmp_path / f"{law}-whatif.mcap"
    replay(path, {"gain": 0.3}, out=out)
    replayed = _assert_valid(out)
    assert replayed[topics.REPLAY_COMMAND] == summary.frames and replayed[topics.REPLAY_SUMMARY] == 1


def test_a_rendered_recording_validates_too(tmp_path):
    """Images, the estimated pose and the timing of a rendered run: the same holds."""
    path = tmp_path / "rendered.mcap"
    summary = run_scenario(_scenario("ibvs", "rendered", frames=4), path, supersample=1)
    counts = _assert_valid(path)
    assert counts[topics.IMAGE] == counts[topics.TIMING] == summary.frames == 4


def _objects(node: Any, where: str = "") -> list[tuple[str, dict[str, Any]]]:
    """Every object schema with declared properties inside ``node``."""
    found = []
    if isinstance(node, dict):
        if node.get("type") == "object" and "properties" in node:
            found.append((where, node))
        for k, v in node.items():
            found += _objects(v, f"{where}/{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            found += _objects(v, f"{where}/{i}")
    return found


def test_every_object_in_every_schema_refuses_undeclared_keys():
    """additionalProperties is false wherever a schema lists properties (nested tables of the scenario included)."""
    for name, schema in schemas.BY_NAME.items():
        objects = _objects(schema)
        assert objects, name
        loose = [where for where, obj in objects if obj.get("additionalProperties") is not False]
        assert not loose, (name, loose)


def test_the_summary_schema_declares_every_field_of_the_run_summary():
    """vsp.Summary has a property for each of the RunSummary's fields, and vsp.Scenario one for each key of a
    scenario's plain form."""
    from dataclasses import fields

    from vsp.pipeline.summary import RunSummary

    assert set(schemas.SUMMARY["properties"]) == {f.name for f in fields(RunSummary)}
    # 27 fields, the latency parts and the world statistics (1.3), point_behind_camera (1.4)
    assert len(schemas.SUMMARY["properties"]) == 31
    scenario = schemas.SCENARIO["properties"]["scenario"]
    assert set(scenario["properties"]) == set(_scenario("ibvs").to_dict())


def test_the_layout_version_is_in_the_file_and_read_back(tmp_path):
    path = tmp_path / "v.mcap"
    run_scenario(_scenario("ibvs", frames=3), path)
    with open(path, "rb") as f:
        records = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
    assert records[version.METADATA_NAME] == {"version": version.LAYOUT_VERSION}
    assert load_recording(path).header.layout_version == version.LAYOUT_VERSION


def _handmade(path: Path, layout: str, extra: dict[str, Any]) -> None:
    """A two-frame recording written by hand, stamped with layout ``layout``, its features carrying ``extra``."""
    with Recorder(path) as rec:
        rec.metadata(version.METADATA_NAME, {"version": layout})  # the last record of a name wins
        for k in range(2):
            t_ns = k * 10**8
            rec.write_json(topics.FEATURES, t_ns, {
                "frame": k, "t": k * 0.1, "indices": [0, 1], "uv": [[1.0, 2.0], [3.0, 4.0]],
                "uv_star": [[0.0, 0.0], [0.0, 0.0]], **extra,
            })
            rec.write_json(topics.COMMAND, t_ns, {
                "frame": k, "t": k * 0.1, "velocity": [0.0] * 6, "status": "ok", "a_later_field": [1, 2],
            })


def test_a_reader_takes_a_newer_minor_version_and_ignores_the_fields_it_does_not_know(tmp_path):
    path = tmp_path / "newer.mcap"
    _handmade(path, "1.99", {"confidence": [0.9, 0.8], "a_new_table": {"x": 1}})
    rec = load_recording(path)
    assert rec.header.layout_version == "1.99"
    assert rec.n_frames == 2
    np.testing.assert_array_equal(rec.uv[1, :2], [[1.0, 2.0], [3.0, 4.0]])
    assert list(rec.command_status) == ["ok", "ok"]


def test_a_reader_refuses_another_major_version_naming_both(tmp_path):
    path = tmp_path / "major.mcap"
    _handmade(path, "2.0", {})
    with pytest.raises(RecordingError, match=r"layout version 2\.0; this vsp reads layout 1\.x"):
        load_recording(path)
