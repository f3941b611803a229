"""The msgpack encoding of the himm messages, with strict validation both ways.

Every message is one msgpack map with string keys, in this order: ``"schema"``
(str), ``"v"`` (int, the schema version), then the message's fields in
:func:`himm.wire.messages.wire_fields` order. Scalars are msgpack str / int / float64 /
bool; arrays are ``bin`` holding the raw little-endian array (grid cells as
interleaved int32 pairs ix0, iy0, ix1, iy1, ...). ``proto/README.md`` is the
language-neutral statement of the same rules.

:func:`encode` output is deterministic (the golden vectors in ``proto/golden/``
pin it). :func:`decode` accepts only valid messages: anything else, from random
bytes to a NaN range, raises :class:`DecodeError` and nothing else. Map keys it
does not know are ignored, so a field may be added within a version without
breaking older decoders.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any, TypeVar, overload

import msgpack
import numpy as np

from himm.wire.messages import (
    MAX_TEXT_CHARS,
    MESSAGE_TYPES,
    Message,
    MessageError,
    WireField,
    checked_values,
    wire_fields,
)

M = TypeVar("M", bound=Message)

#: Media type of every payload; zenoh services attach ``encoding_with_schema(cls)``.
ENCODING = "application/msgpack"

#: Schema name -> message class.
SCHEMAS: Mapping[str, type[Message]] = MappingProxyType({cls.SCHEMA: cls for cls in MESSAGE_TYPES})

# -------------------------------------------------------------- decoder limits
# Sized to the largest legal message, so a hostile or corrupt payload can make the
# unpacker neither allocate much nor recurse deep.

#: Longest msgpack str: MAX_TEXT_CHARS code points of up to 4 UTF-8 bytes each.
MAX_STR_BYTES = 4 * MAX_TEXT_CHARS
#: Most entries of any map (the top level has at most 17 keys; counters at most 64).
MAX_MAP_LEN = 64
#: Most elements of a msgpack array. Version 1 has none (arrays travel as bin); the
#: allowance is for fields added later within the version.
MAX_ARRAY_LEN = 64
#: Room for everything but the packed arrays: names, strings, scalars, counters
#: (at most ~19 KiB in version 1) and fields added later within the version.
SCALAR_ALLOWANCE = 64 * 1024


def max_message_bytes(cls: type[Message]) -> int:
    """Largest legal encoded size of a message of class ``cls`` [bytes]."""
    found = _MAX_BYTES.get(cls)
    if found is None:  # computed once per class: every decode asks
        per_item = sum(_item_bytes(wf) for wf in wire_fields(cls) if wf.rule.kind == "array")
        found = _MAX_BYTES[cls] = SCALAR_ALLOWANCE + cls.MAX_ITEMS * per_item
    return found


_MAX_BYTES: dict[type[Message], int] = {}


def _item_bytes(wf: WireField) -> int:
    assert wf.rule.dtype is not None
    return np.dtype(wf.rule.dtype).itemsize * wf.rule.columns


#: Largest legal encoded message of any schema (a full grid delta, ~9 MiB; a snapshot
#: travels as chunks of under 1 MiB each).
MAX_MESSAGE_BYTES = max(max_message_bytes(cls) for cls in MESSAGE_TYPES)

#: Longest legal bin (the cells of a full grid delta, 8 MiB).
MAX_BIN_BYTES = max(
    cls.MAX_ITEMS * _item_bytes(wf)
    for cls in MESSAGE_TYPES
    for wf in wire_fields(cls)
    if wf.rule.kind == "array"
)


# -------------------------------------------------------------- errors


class DecodeError(ValueError):
    """Bytes that are not a valid himm message.

    Attributes:
        reason: what is wrong, naming the field when one is at fault.
        schema: the (known) schema the data claims to be, when it could be read;
            otherwise the schema the caller expected; otherwise None.
    """

    def __init__(self, reason: str, schema: str | None = None) -> None:
        prefix = f"{schema}: " if schema and schema not in reason else ""
        super().__init__(prefix + reason)
        self.reason = reason
        self.schema = schema


class EncodeError(ValueError):
    """A value that cannot be published: not a himm message, or an invalid one."""


# -------------------------------------------------------------- API


def encoding_with_schema(cls: type[Message]) -> str:
    """The schema part of a zenoh encoding for ``cls``, e.g. ``"himm.grid_delta/1"``.

    Services publish with ``zenoh.Encoding(ENCODING).with_schema(encoding_with_schema(cls))``.
    """
    return f"{cls.SCHEMA}/{cls.VERSION}"


def encode(msg: Message) -> bytes:
    """The msgpack bytes of ``msg``; raises :class:`EncodeError` if it is not valid."""
    cls = type(msg)
    if SCHEMAS.get(getattr(cls, "SCHEMA", "")) is not cls:
        raise EncodeError(f"not a himm message: {cls.__name__}")
    try:
        # Messages validate on construction; checking again (what construction does,
        # without building a second message) catches fields swapped with
        # object.__setattr__ or arrays made writable and changed since.
        values = checked_values(msg)
    except MessageError as exc:
        raise EncodeError(f"{cls.SCHEMA}: {exc}") from None
    obj: dict[str, Any] = {"schema": cls.SCHEMA, "v": cls.VERSION}
    for wf, value in zip(wire_fields(cls), values, strict=True):
        if wf.rule.kind == "array":
            # A byte view, not .tobytes(): msgpack packs any buffer as bin, and a
            # delta's cells (up to 8 MiB) need not be copied twice.
            wire = value.astype(wf.rule.dtype, copy=False).reshape(-1)
            obj[wf.name] = memoryview(wire.view(np.uint8))
        elif wf.rule.kind == "counters":
            obj[wf.name] = dict(value)
        else:
            obj[wf.name] = value
    try:
        return msgpack.packb(obj, use_bin_type=True)
    except (ValueError, TypeError, OverflowError) as exc:  # not expected after validation
        raise EncodeError(f"{cls.SCHEMA}: cannot pack: {exc}") from None


@overload
def decode(data: bytes | bytearray | memoryview, expected: None = None) -> Message: ...
@overload
def decode(data: bytes | bytearray | memoryview, expected: type[M]) -> M: ...
def decode(data: bytes | bytearray | memoryview, expected: type[Message] | None = None) -> Message:
    """The message encoded in ``data``.

    Args:
        data: one complete encoded message (no trailing bytes).
        expected: the message class the caller wants; a message of another schema is
            an error. With None, the class is chosen by the "schema" field.

    Raises:
        DecodeError: ``data`` is not a valid message (of class ``expected``).
        TypeError: ``data`` is not bytes-like, or ``expected`` is not a message class.
    """
    if not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError(f"decode() needs bytes, got {type(data).__name__}")
    if expected is not None and SCHEMAS.get(getattr(expected, "SCHEMA", "")) is not expected:
        raise TypeError(f"expected must be a himm message class, got {expected!r}")
    size = memoryview(data).nbytes
    expected_schema = expected.SCHEMA if expected is not None else None
    limit = max_message_bytes(expected) if expected is not None else MAX_MESSAGE_BYTES
    if size > limit:
        raise DecodeError(f"message is {size} bytes, over the limit of {limit}", expected_schema)

    obj = _unpack(data, expected_schema)
    if not isinstance(obj, dict):
        raise DecodeError(f"top level is {_wire_type(obj)}, expected a map", expected_schema)
    schema = obj.get("schema")
    if schema is None:
        raise DecodeError("missing field 'schema'", expected_schema)
    if not isinstance(schema, str):
        raise DecodeError(f"schema: must be a string, got {_wire_type(schema)}", expected_schema)
    cls = SCHEMAS.get(schema)
    if cls is None:
        raise DecodeError(f"unknown schema {schema[:64]!r}", expected_schema)
    if expected is not None and cls is not expected:
        raise DecodeError(f"expected {expected.SCHEMA}, got {schema}", schema)
    if size > max_message_bytes(cls):
        raise DecodeError(f"message is {size} bytes, over the limit of {max_message_bytes(cls)}", schema)
    version = obj.get("v")
    if version is None:
        raise DecodeError("missing field 'v'", schema)
    if isinstance(version, bool) or not isinstance(version, int):
        raise DecodeError(f"v: must be an integer, got {_wire_type(version)}", schema)
    if version != cls.VERSION:
        raise DecodeError(f"unsupported version {version} of {schema}", schema)

    values: dict[str, Any] = {}
    for wf in wire_fields(cls):
        if wf.name not in obj:
            raise DecodeError(f"missing field {wf.name!r}", schema)
        raw = obj[wf.name]
        values[wf.name] = _unpack_array(cls, wf, raw) if wf.rule.kind == "array" else raw
    try:
        return cls(**values)
    except MessageError as exc:
        raise DecodeError(str(exc), schema) from None


# -------------------------------------------------------------- helpers


def _unpack(data: bytes | bytearray | memoryview, schema: str | None) -> Any:
    try:
        return msgpack.unpackb(
            data,
            raw=False,
            strict_map_key=True,
            use_list=True,
            object_pairs_hook=_pairs_to_dict,
            max_bin_len=MAX_BIN_BYTES,
            max_str_len=MAX_STR_BYTES,
            max_array_len=MAX_ARRAY_LEN,
            max_map_len=MAX_MAP_LEN,
            max_ext_len=0,  # ext types are not part of the contract
        )
    except DecodeError:  # raised by _pairs_to_dict
        raise
    except msgpack.ExtraData:
        raise DecodeError("trailing bytes after the message", schema) from None
    except Exception as exc:
        # The unpacker reports bad input as ValueError, FormatError, StackError,
        # UnicodeDecodeError, ...; to the caller they are all "not msgpack".
        raise DecodeError(f"not valid msgpack: {str(exc) or type(exc).__name__}", schema) from None


def _pairs_to_dict(pairs: list[tuple[Any, Any]]) -> dict[str, Any]:
    """Build a map, rejecting non-string and duplicate keys (msgpack would keep the last)."""
    result: dict[str, Any] = {}
    for key, value in pairs:
        if not isinstance(key, str):
            raise DecodeError(f"map keys must be strings, got {_wire_type(key)}")
        if key in result:
            raise DecodeError(f"duplicate map key {key[:64]!r}")
        result[key] = value
    return result


def _unpack_array(cls: type[Message], wf: WireField, raw: Any) -> np.ndarray:
    """A read-only array view of a packed bin, after checking its length."""
    dtype = wf.rule.dtype
    assert dtype is not None
    if not isinstance(raw, bytes):
        raise DecodeError(f"{wf.name}: must be bin (packed {dtype} array), got {_wire_type(raw)}", cls.SCHEMA)
    item = _ITEM_BYTES.get(dtype, 0) * wf.rule.columns or _item_bytes(wf)
    if len(raw) % item:
        raise DecodeError(
            f"{wf.name}: bin of {len(raw)} bytes is not a whole number of {item}-byte elements",
            cls.SCHEMA,
        )
    n = len(raw) // item
    if n > cls.MAX_ITEMS:
        raise DecodeError(f"{wf.name}: {n} elements, over the limit of {cls.MAX_ITEMS}", cls.SCHEMA)
    array = np.frombuffer(raw, dtype=dtype)
    return array.reshape(n, wf.rule.columns) if wf.rule.columns > 1 else array


#: Bytes per element of each array dtype of the contract (looked up per array decoded).
_ITEM_BYTES = {
    wf.rule.dtype: np.dtype(wf.rule.dtype).itemsize
    for cls in MESSAGE_TYPES
    for wf in wire_fields(cls)
    if wf.rule.dtype is not None
}

_WIRE_TYPE_NAMES = {
    type(None): "nil",
    bool: "bool",
    int: "int",
    float: "float",
    str: "str",
    bytes: "bin",
    list: "array",
    dict: "map",
}


def _wire_type(value: object) -> str:
    """The msgpack name of a decoded value's type, for error messages."""
    return _WIRE_TYPE_NAMES.get(type(value), "ext")
