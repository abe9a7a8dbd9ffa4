"""docs/recording.md documents every field of every topic, generated from the layout's schemas and descriptors, so
that it cannot drift from what vsp writes."""

from __future__ import annotations

from pathlib import Path

import pytest

from vsp.layout import fields_doc, schemas, topics
from vsp.layout.foxglove import PROTO_CLASSES

DOC = Path(__file__).resolve().parent.parent / "docs" / "recording.md"


def test_recording_md_holds_the_generated_field_reference():
    text = DOC.read_text(encoding="utf-8")
    stale = "docs/recording.md is stale: python -m vsp.layout.fields_doc docs/recording.md"
    assert fields_doc.generate() in text, stale


def test_every_topic_and_every_schema_has_its_table():
    block = fields_doc.generate()
    for name in schemas.BY_NAME:
        assert f"### `{name}`" in block
    for topic in (*topics.JSON_SCHEMA_OF, *PROTO_CLASSES):
        assert f"`{topic}`" in block
    assert "| `latency_ms.{p50, p99, max}` |" in block and "| `final_error_px` |" in block
    assert "| `velocity` | 6 numbers | yes |" in block


def test_a_field_added_to_a_schema_without_a_description_fails_the_generation(monkeypatch):
    command = dict(schemas.BY_NAME["vsp.Command"])
    command["properties"] = {**command["properties"], "new_field": {"type": "number"}}
    monkeypatch.setitem(schemas.BY_NAME, "vsp.Command", command)
    with pytest.raises(KeyError, match="vsp.Command: field 'new_field' has no description"):
        fields_doc.generate()


def test_a_description_of_a_field_that_is_gone_fails_the_generation(monkeypatch):
    from vsp.layout import fields_text

    monkeypatch.setitem(fields_text.FIELD_DOCS, "vsp.Error", {**fields_text.FIELD_DOCS["vsp.Error"], "gone": "x"})
    with pytest.raises(KeyError, match=r"vsp.Error: descriptions of fields it does not have: \['gone'\]"):
        fields_doc.generate()


def test_update_writes_between_the_markers_and_is_idempotent(tmp_path):
    doc = tmp_path / "r.md"
    doc.write_text(f"# head\n\n{fields_doc.BEGIN}\nSTALE-TEXT\n{fields_doc.END}\n\n## tail\n")
    assert fields_doc.update(doc) is True
    text = doc.read_text()
    assert text.startswith("# head\n") and text.endswith("\n## tail\n") and "STALE-TEXT" not in text
    assert fields_doc.update(doc) is False
