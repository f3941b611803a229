"""The golden vectors in proto/golden/ pin the wire format.

For every vector, the committed bytes decode to the committed JSON, the JSON encodes
to the committed bytes, and ``write_golden`` regenerates every file byte for byte.
Every payload in ``invalid/`` is rejected. proto/README.md documents every field.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import msgpack
import pytest

from himm.wire.codec import SCHEMAS, DecodeError, decode, encode
from himm.wire.keys import TOPICS
from himm.wire.messages import wire_fields
from himm_services.tools.golden import (
    examples,
    from_json,
    invalid_examples,
    json_text,
    to_json,
    write_golden,
)

PROTO = Path(__file__).resolve().parents[2] / "proto"
GOLDEN = PROTO / "golden"
INVALID = GOLDEN / "invalid"
VECTORS = sorted(path.stem for path in GOLDEN.glob("*.msgpack"))
INVALID_INDEX: dict[str, dict[str, Any]] = json.loads((INVALID / "index.json").read_text())


def _strict_json(text: str) -> Any:
    """json.loads that refuses NaN/Infinity tokens (not JSON; other parsers reject them)."""

    def refuse(token: str) -> None:
        raise ValueError(f"non-standard JSON token {token}")

    return json.loads(text, parse_constant=refuse)


def test_vectors_exist_for_every_schema() -> None:
    assert VECTORS, f"no golden vectors in {GOLDEN}"
    assert sorted(examples()) == VECTORS
    covered = {decode((GOLDEN / f"{name}.msgpack").read_bytes()).SCHEMA for name in VECTORS}
    assert covered == set(SCHEMAS)
    for name in VECTORS:
        assert (GOLDEN / f"{name}.json").is_file(), name
        match = re.fullmatch(r"(himm\.[a-z_]+)_v([0-9]+)(_[a-z]+)?", name)
        assert match, name
        # The name says the schema and version the vector is of.
        msg = decode((GOLDEN / f"{name}.msgpack").read_bytes())
        assert (match.group(1), int(match.group(2))) == (msg.SCHEMA, msg.VERSION), name


@pytest.mark.parametrize("name", VECTORS)
def test_msgpack_decodes_to_json(name: str) -> None:
    msg = decode((GOLDEN / f"{name}.msgpack").read_bytes())
    expected = _strict_json((GOLDEN / f"{name}.json").read_text(encoding="ascii"))
    assert to_json(msg) == expected
    assert list(to_json(msg)) == list(expected)  # same field order too


@pytest.mark.parametrize("name", VECTORS)
def test_json_encodes_to_msgpack(name: str) -> None:
    obj = _strict_json((GOLDEN / f"{name}.json").read_text(encoding="ascii"))
    assert encode(from_json(obj)) == (GOLDEN / f"{name}.msgpack").read_bytes()


@pytest.mark.parametrize("name", VECTORS)
def test_key_order_on_the_wire(name: str) -> None:
    pairs = msgpack.unpackb((GOLDEN / f"{name}.msgpack").read_bytes(), object_pairs_hook=list)
    cls = SCHEMAS[pairs[0][1]]
    assert [key for key, _ in pairs] == ["schema", "v", *(wf.name for wf in wire_fields(cls))]


def test_write_golden_reproduces_the_committed_files(tmp_path: Path) -> None:
    written = write_golden(tmp_path)
    produced = {path.relative_to(tmp_path).as_posix() for path in written}
    committed = {path.relative_to(GOLDEN).as_posix() for path in GOLDEN.rglob("*") if path.is_file()}
    assert produced == committed, "stale or missing files; run python -m himm_services.tools.golden"
    for rel in sorted(produced):
        assert (tmp_path / rel).read_bytes() == (GOLDEN / rel).read_bytes(), rel


def test_json_text_is_deterministic_ascii() -> None:
    for msg in examples().values():
        text = json_text(to_json(msg))
        assert text.isascii() and text.endswith("}\n")
        assert _strict_json(text) == to_json(msg)


def test_invalid_index_lists_every_file() -> None:
    files = {path.name for path in INVALID.glob("*.msgpack")}
    assert files == set(INVALID_INDEX)
    assert set(INVALID_INDEX) == {f"{name}.msgpack" for name in invalid_examples()}
    for description in INVALID_INDEX.values():
        assert description["level"] in ("must", "should")
        assert description["schema"] is None or description["schema"] in SCHEMAS
        assert description["why"]


@pytest.mark.parametrize("filename", sorted(INVALID_INDEX))
def test_invalid_payloads_are_rejected(filename: str) -> None:
    description = INVALID_INDEX[filename]
    with pytest.raises(DecodeError) as info:
        decode((INVALID / filename).read_bytes())
    if description["field"] is not None:
        assert description["field"] in info.value.reason
        # None when the error surfaced while unpacking, before the schema was read.
        assert info.value.schema in (None, description["schema"])


def test_readme_documents_every_topic_schema_and_field() -> None:
    readme = (PROTO / "README.md").read_text(encoding="utf-8")
    for name, (template, cls) in TOPICS.items():
        assert f"`{template}`" in readme, name
        section = _section(readme, cls.SCHEMA)
        for wf in wire_fields(cls):
            assert f"| `{wf.name}` |" in section, (cls.SCHEMA, wf.name)
    assert "himm/{robot}/alive/{service}" in readme
    for name in VECTORS:
        assert name in readme or "<schema>_v<version>" in readme


def _section(readme: str, schema: str) -> str:
    """The README text from the heading that names ``schema`` to the next heading."""
    match = re.search(rf"^###[^\n]*`{re.escape(schema)}`[^\n]*\n(.*?)(?=^##)", readme, re.M | re.S)
    assert match, f"no section for {schema}"
    return match.group(1)
