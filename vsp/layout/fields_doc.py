"""The field reference of ``docs/recording.md``, generated from the layout itself so that it cannot drift.

Every key of every JSON schema (:mod:`vsp.layout.schemas`) and every field of every Foxglove message
(:mod:`vsp.layout.foxglove`, from the protobuf descriptors) gets a row: its name, its type as the schema says,
whether it is required, and what vsp writes there (:data:`FIELD_DOCS`, :data:`PROTO_DOCS`). A key without a
description, or a description of a key that no longer exists, is an error, so that a schema change cannot leave
the document behind. ``tests/test_fields_doc.py`` checks that ``docs/recording.md`` holds the generated text.

Regenerate: ``python -m vsp.layout.fields_doc docs/recording.md``.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from google.protobuf.descriptor import Descriptor, FieldDescriptor

from vsp.layout import schemas, topics
from vsp.layout.fields_text import FIELD_DOCS, PROTO_DOCS, SHARED_DOCS

BEGIN = "<!-- begin generated fields: python -m vsp.layout.fields_doc docs/recording.md (do not edit) -->"
END = "<!-- end generated fields -->"

#: Objects documented elsewhere as a whole (their keys are the scenario's, docs/scenario.md).
_OPAQUE = {"scenario", "overrides"}


def type_text(s: dict[str, Any]) -> str:
    """The type a schema describes, in words."""
    if "enum" in s:
        return " \\| ".join(f"`{json.dumps(v)}`" for v in s["enum"])
    if "anyOf" in s:
        parts = [type_text(a) for a in s["anyOf"]]
        return " or ".join(dict.fromkeys(parts))
    t = s.get("type")
    if isinstance(t, list):
        return " or ".join(type_text({**s, "type": x}) for x in t)
    if t == "integer":
        return "integer >= 0" if s.get("minimum") == 0 else "integer"
    if t == "array":
        items = s.get("items")
        n_min, n_max = s.get("minItems"), s.get("maxItems")
        if isinstance(items, dict) and items.get("type") == "number" and n_min is not None and n_min == n_max:
            return f"{n_min} numbers"
        if isinstance(items, dict) and items.get("type") == "array" and items.get("minItems") == 2 == items.get(
                "maxItems"):
            return "array of [x, y]"
        if isinstance(items, dict):
            inner = type_text(items)
            bound = f" (at most {n_max})" if n_max is not None else ""
            return f"array of {inner if ' ' not in inner else f'({inner})'}{bound}"
        return "array"
    if t == "object":
        extra = s.get("additionalProperties")
        if not s.get("properties") and isinstance(extra, dict):
            return f"object: name -> {type_text(extra)}"
        return "object"
    return str(t)


def _uniform(props: dict[str, Any]) -> bool:
    """Every property has the same schema (an object such as ``stages_ms``: one row for all its keys)."""
    values = [json.dumps(v, sort_keys=True) for v in props.values()]
    return len(props) > 1 and len(set(values)) == 1


def walk(schema: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, dict[str, Any], bool]]:
    """``(dotted key, schema, required)`` of every field, nested objects expanded (an object whose keys all share
    one schema as ``key.{a, b, c}``; an object that may be null expanded like the object)."""
    props: dict[str, Any] = schema.get("properties", {})
    required = set(schema.get("required", []))
    for name, sub in props.items():
        key = f"{prefix}{name}"
        yield key, sub, name in required
        if name in _OPAQUE and not prefix:
            continue
        obj = next((a for a in sub.get("anyOf", []) if a.get("type") == "object"), sub)
        if obj.get("type") == "object" and obj.get("properties"):
            inner = obj["properties"]
            if _uniform(inner):
                pattern = f"{key}.{{{', '.join(inner)}}}"
                first = next(iter(inner.values()))
                yield pattern, first, True
                if first.get("type") == "object" and first.get("properties"):
                    yield from walk(first, pattern + ".")
            else:
                yield from walk(obj, key + ".")


def _describe(schema_name: str, key: str) -> str:
    doc = FIELD_DOCS.get(schema_name, {}).get(key)
    if doc is None:
        doc = SHARED_DOCS.get(key)
    if doc is None:
        raise KeyError(f"{schema_name}: field {key!r} has no description in vsp/layout/fields_text.py")
    return doc


def json_table(schema_name: str) -> list[str]:
    """The Markdown table of one JSON schema."""
    rows = ["| field | type | required | meaning |", "|---|---|---|---|"]
    for key, sub, req in walk(schemas.BY_NAME[schema_name]):
        rows.append(f"| `{key}` | {type_text(sub)} | {'yes' if req else ''} | {_describe(schema_name, key)} |")
    return rows


_PROTO_TYPES = {
    FieldDescriptor.TYPE_DOUBLE: "double", FieldDescriptor.TYPE_FLOAT: "float", FieldDescriptor.TYPE_UINT32: "uint32",
    FieldDescriptor.TYPE_INT32: "int32", FieldDescriptor.TYPE_STRING: "string", FieldDescriptor.TYPE_BYTES: "bytes",
    FieldDescriptor.TYPE_ENUM: "enum", FieldDescriptor.TYPE_BOOL: "bool", FieldDescriptor.TYPE_UINT64: "uint64",
    FieldDescriptor.TYPE_INT64: "int64", FieldDescriptor.TYPE_FIXED32: "fixed32",
}


def _proto_type(f: FieldDescriptor) -> str:
    base = f.message_type.full_name if f.type == FieldDescriptor.TYPE_MESSAGE else _PROTO_TYPES.get(f.type, "?")
    return f"repeated {base}" if f.is_repeated else base


def proto_table(descriptor: Descriptor) -> list[str]:
    """The Markdown table of one Foxglove message: every field of its descriptor."""
    docs = PROTO_DOCS.get(descriptor.full_name)
    if docs is None:
        raise KeyError(f"{descriptor.full_name}: no field descriptions in vsp/layout/fields_text.py")
    rows = ["| field | type | what vsp writes |", "|---|---|---|"]
    for f in descriptor.fields:
        if f.name not in docs:
            raise KeyError(f"{descriptor.full_name}: field {f.name!r} has no description in vsp/layout/fields_text.py")
        rows.append(f"| `{f.name}` | {_proto_type(f)} | {docs[f.name]} |")
    stale = set(docs) - {f.name for f in descriptor.fields}
    if stale:
        raise KeyError(f"{descriptor.full_name}: descriptions of fields it does not have: {sorted(stale)}")
    return rows


def _check_no_stale_docs() -> None:
    for name, docs in FIELD_DOCS.items():
        if name not in schemas.BY_NAME:
            raise KeyError(f"descriptions of a schema that does not exist: {name}")
        keys = {k for k, _, _ in walk(schemas.BY_NAME[name])}
        stale = set(docs) - keys
        if stale:
            raise KeyError(f"{name}: descriptions of fields it does not have: {sorted(stale)}")


def generate() -> str:
    """The generated section of ``docs/recording.md`` (between :data:`BEGIN` and :data:`END`)."""
    from vsp.layout.foxglove import PROTO_CLASSES

    _check_no_stale_docs()
    by_schema: dict[str, list[str]] = {}
    for topic, name in topics.JSON_SCHEMA_OF.items():
        by_schema.setdefault(name, []).append(topic)
    out = [BEGIN, "", "## Fields of every message", "",
           "Generated from the layout (`vsp/layout/schemas.py`, the protobuf descriptors of `vsp/layout/foxglove.py`)",
           "with the descriptions of `vsp/layout/fields_text.py`; `tests/test_fields_doc.py` fails when a field is",
           "added without a description, or when this section is not the generated one.", ""]
    for name in schemas.BY_NAME:
        used = by_schema.get(name, [])
        out += [f"### `{name}` ({', '.join(f'`{t}`' for t in used) or 'no topic'})", "", *json_table(name), ""]
    proto_topics: dict[str, list[str]] = {}
    descriptors: dict[str, Descriptor] = {}
    for topic, cls in PROTO_CLASSES.items():
        d = cls.DESCRIPTOR
        proto_topics.setdefault(d.full_name, []).append(topic)
        descriptors[d.full_name] = d
        for f in d.fields:  # the nested messages vsp fills (annotations' points, transforms' vectors)
            if f.type == FieldDescriptor.TYPE_MESSAGE and f.message_type.full_name in PROTO_DOCS:
                descriptors.setdefault(f.message_type.full_name, f.message_type)
    for full_name, d in descriptors.items():
        where = ", ".join(f"`{t}`" for t in proto_topics.get(full_name, [])) or "inside the messages above"
        out += [f"### `{full_name}` ({where})", "", *proto_table(d), ""]
    out.append(END)
    return "\n".join(out)


def update(path: str | Path) -> bool:
    """Write the generated section into the Markdown file at ``path`` (between the markers, or at the end);
    True when the file changed."""
    p = Path(path)
    text = p.read_text(encoding="utf-8")
    block = generate()
    if BEGIN in text and END in text:
        head, rest = text.split(BEGIN, 1)
        tail = rest.split(END, 1)[1]
        new = head + block + tail
    else:
        new = text.rstrip("\n") + "\n\n" + block + "\n"
    if new != text:
        p.write_text(new, encoding="utf-8")
    return new != text


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m vsp.layout.fields_doc docs/recording.md", file=sys.stderr)
        return 2
    changed = update(args[0])
    print(f"{args[0]}: {'updated' if changed else 'up to date'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
