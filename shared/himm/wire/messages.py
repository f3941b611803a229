"""The messages of the himm wire contract: one frozen dataclass per schema.

Conventions shared by every message (the language-neutral statement is
``proto/README.md``):

* SI units: metres, seconds, radians, metres per second, radians per second.
* Frames follow REP-103: in the map frame x points forward/east, y left/north, and
  angles (yaw, headings, acoustic axes) are radians counter-clockwise from +x.
* Times are int64 nanoseconds since the Unix epoch, or since simulation start when
  the clock is simulated; the field is the same either way.
* Bulk numeric fields are numpy arrays; they travel as packed little-endian bins.

Construction validates and normalises every field (the constraints below are the
contract), so an invalid message cannot be built: a violation raises
:class:`MessageError` naming the field. Scalars are stored as plain ``int`` /
``float`` / ``str`` / ``bool``; arrays are stored C-contiguous, read-only, in the
field's dtype (any array-like is accepted, though the annotations name the stored
ndarray type; a writable input is copied, so later changes to it cannot alter the
message); ``counters`` is stored as a read-only mapping with sorted keys. As on the
wire, an integer is accepted where a float is expected, but a float or a bool is
never accepted where an integer is expected (nor an integer where a bool is);
float64 input to the float32 ``density`` is rounded to float32.

Each class carries ``SCHEMA`` (its schema name on the wire), ``VERSION`` and, for
messages with arrays, ``MIN_ITEMS`` / ``MAX_ITEMS`` (the element-count limits of its
arrays, which all have the same length). :func:`wire_fields` lists the fields in
wire order with their rules; the codec and the golden-vector tools are driven by it.

This module is pure: it imports only the standard library and numpy.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, ClassVar, Literal

import numpy as np
import numpy.typing as npt

# ---------------------------------------------------------------------- limits

#: Version of every schema in this module but :class:`GridSnapshot` (version 2: chunked).
VERSION = 1

#: Longest free-text string, in Unicode code points (so at most 4x as many UTF-8 bytes).
MAX_TEXT_CHARS = 256

#: Robot ids and map ids: 1..64 of ``[A-Za-z0-9_-]``, safe inside a zenoh key
#: expression (no '/', '*', '$', '?', '#', spaces). Used with ``fullmatch`` so a
#: trailing newline cannot sneak through the way it can with ``$``.
ID_PATTERN = re.compile(r"[A-Za-z0-9_-]{1,64}")

#: Service names: 1..32 of ``[a-z0-9-]``.
SERVICE_PATTERN = re.compile(r"[a-z0-9-]{1,32}")

#: The robot id of a service status published by a service that serves every robot.
ALL_ROBOTS = "*"

UINT64_MAX = 2**64 - 1
INT64_MIN = -(2**63)
INT64_MAX = 2**63 - 1

#: Allowed values of :attr:`ServiceStatus.state`.
STATES = ("starting", "ok", "degraded", "error", "stopping")

#: At most this many entries in :attr:`ServiceStatus.counters` ...
MAX_COUNTERS = 64
#: ... each key 1..MAX_COUNTER_KEY_CHARS code points long.
MAX_COUNTER_KEY_CHARS = 64

FloatArray = npt.NDArray[np.float64]
Float32Array = npt.NDArray[np.float32]
Int64Array = npt.NDArray[np.int64]
CellArray = npt.NDArray[np.int32]  # shape (n, 2): columns ix, iy
ByteArray = npt.NDArray[np.uint8]


class MessageError(ValueError):
    """A field violates the wire contract; the text starts with the field's name."""


def _show(value: object, limit: int = 40) -> str:
    """``repr(value)`` cut to ``limit`` characters, so a huge bad value can't flood a log."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: object) -> str:
    return "None" if value is None else type(value).__name__


# ---------------------------------------------------------------------- field rules

Kind = Literal["str", "int", "float", "bool", "counters", "array"]


@dataclass(frozen=True, slots=True)
class Rule:
    """How one field is checked and how it travels.

    Attributes:
        kind: wire form: msgpack str, int, float or bool; ``counters`` (a map of
            str -> int); or ``array`` (a packed bin).
        check: ``check(name, value) -> normalised value``; raises :class:`MessageError`.
        dtype: for arrays, the wire dtype of one element (numpy notation, e.g. ``"<f8"``).
        columns: for arrays, the number of interleaved columns (2 for grid cells).
        limits: what ``check`` enforces beyond the kind, as JSON Schema keywords
            (``minimum``, ``maxLength``, ``pattern``, ``enum``...), for describing the
            contract to other tools (:mod:`himm.wire.jsonschema`); ``check`` is the rule.
    """

    kind: Kind
    check: Callable[[str, Any], Any]
    dtype: str | None = None
    columns: int = 1
    limits: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True, slots=True)
class WireField:
    """One field of a message: its wire name and its :class:`Rule`."""

    name: str
    rule: Rule


def _wire(rule: Rule) -> Any:
    """A dataclass field carrying its wire rule in the metadata."""
    return field(metadata={"rule": rule})


#: Texts a rule remembers as valid (each at most this long): bounded whatever arrives.
_MAX_REMEMBERED_TEXTS = 1024
_MAX_REMEMBERED_CHARS = 64


def _text_rule(
    *,
    max_chars: int = MAX_TEXT_CHARS,
    min_chars: int = 0,
    pattern: re.Pattern[str] | None = None,
    also: tuple[str, ...] = (),
    choices: tuple[str, ...] | None = None,
) -> Rule:
    passed: set[str] = set()  # texts that passed, for the ids and frames every message repeats

    def check(name: str, value: Any) -> str:
        if type(value) is str and value in passed:
            return value
        if not isinstance(value, str):
            raise MessageError(f"{name}: must be a string, got {_type_name(value)}")
        text = str(value)  # np.str_ -> str
        text = _checked_text(name, text)
        if len(text) <= _MAX_REMEMBERED_CHARS:
            if len(passed) >= _MAX_REMEMBERED_TEXTS:  # hostile input costs a bounded set
                passed.clear()
            passed.add(text)
        return text

    def _checked_text(name: str, text: str) -> str:
        if text in also:
            return text
        if choices is not None:
            if text not in choices:
                raise MessageError(f"{name}: must be one of {', '.join(choices)}; got {_show(text)}")
            return text
        if pattern is not None and pattern.fullmatch(text) is None:
            allowed = f" (or {', '.join(map(repr, also))})" if also else ""
            raise MessageError(f"{name}: {_show(text)} does not match ^{pattern.pattern}${allowed}")
        if not min_chars <= len(text) <= max_chars:
            raise MessageError(f"{name}: must be {min_chars}..{max_chars} characters, got {len(text)}")
        try:
            text.encode("utf-8")
        except UnicodeEncodeError:
            # Lone surrogates: legal in a Python str, not representable in UTF-8.
            raise MessageError(f"{name}: is not valid Unicode (lone surrogate)") from None
        return text

    limits: list[tuple[str, Any]] = []
    if choices is not None:
        limits.append(("enum", [*choices, *also]))
    else:
        text_limits: list[tuple[str, Any]] = [("minLength", min_chars), ("maxLength", max_chars)]
        if pattern is not None:
            text_limits.append(("pattern", f"^{pattern.pattern}$"))
        if also:
            limits.append(("anyOf", [dict(text_limits), {"enum": list(also)}]))
        else:
            limits.extend(text_limits)
    return Rule("str", check, limits=tuple(limits))


def _int_rule(lo: int, hi: int) -> Rule:
    def check(name: str, value: Any) -> int:
        if type(value) is int and lo <= value <= hi:  # the common case, before the general one
            return value
        # bool is an int subclass in Python, but true/false is not a number on the wire.
        if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
            raise MessageError(f"{name}: must be an integer, got {_type_name(value)}")
        number = int(value)
        if not lo <= number <= hi:
            raise MessageError(f"{name}: must be in {lo}..{hi}, got {number}")
        return number

    return Rule("int", check, limits=(("minimum", lo), ("maximum", hi)))


def _float_rule(*, lo: float | None = None, lo_open: bool = False, hi: float | None = None) -> Rule:
    """A finite float; optionally ``> lo`` (lo_open) or ``>= lo``, and ``<= hi``."""

    def check(name: str, value: Any) -> float:
        if type(value) is float and value - value == 0.0:  # finite (inf - inf and NaN are NaN)
            if (lo is None or (value > lo if lo_open else value >= lo)) and (hi is None or value <= hi):
                return value
        if isinstance(value, bool | np.bool_) or not isinstance(
            value, int | float | np.integer | np.floating
        ):
            raise MessageError(f"{name}: must be a number, got {_type_name(value)}")
        try:
            number = float(value)
        except OverflowError:  # an int beyond float64
            raise MessageError(f"{name}: {_show(value)} is out of float64 range") from None
        if not math.isfinite(number):
            raise MessageError(f"{name}: must be finite, got {number!r}")
        if lo is not None and (number <= lo if lo_open else number < lo):
            raise MessageError(f"{name}: must be {'>' if lo_open else '>='} {lo}, got {number!r}")
        if hi is not None and number > hi:
            raise MessageError(f"{name}: must be <= {hi}, got {number!r}")
        return number

    bound: tuple[tuple[str, Any], ...] = (
        () if lo is None else ((("exclusiveMinimum" if lo_open else "minimum"), lo),)
    )
    if hi is not None:
        bound += (("maximum", hi),)
    return Rule("float", check, limits=bound)


def _bool_rule() -> Rule:
    def check(name: str, value: Any) -> bool:
        if type(value) is bool:
            return value
        if not isinstance(value, bool | np.bool_):
            raise MessageError(f"{name}: must be true or false, got {_type_name(value)}")
        return bool(value)

    return Rule("bool", check)


def _counters_rule() -> Rule:
    key_rule = _text_rule(max_chars=MAX_COUNTER_KEY_CHARS, min_chars=1)
    value_rule = _int_rule(0, UINT64_MAX)

    def check(name: str, value: Any) -> Mapping[str, int]:
        if not isinstance(value, Mapping):
            raise MessageError(f"{name}: must be a map of string to integer, got {_type_name(value)}")
        if len(value) > MAX_COUNTERS:
            raise MessageError(f"{name}: at most {MAX_COUNTERS} entries, got {len(value)}")
        items: dict[str, int] = {}
        for key, count in value.items():
            text = key_rule.check(f"{name} key", key)
            items[text] = value_rule.check(f"{name}[{text!r}]", count)
        # Sorted keys make the encoding canonical whatever order the caller built them in.
        return MappingProxyType(dict(sorted(items.items())))

    limits = (
        ("maxProperties", MAX_COUNTERS),
        ("propertyNames", dict(key_rule.limits)),
        ("additionalProperties", {"type": "integer", **dict(value_rule.limits)}),
    )
    return Rule("counters", check, limits=limits)


def _array_rule(
    wire_dtype: str,
    *,
    columns: int = 1,
    finite: bool = True,
    nonnegative: bool = False,
    allow_pos_inf: bool = False,
) -> Rule:
    """A packed array of ``wire_dtype``; 1-D, or (n, columns) when columns > 1.

    Float targets accept integer or float input; integer targets accept integer input
    whose values fit. Float value constraints: NaN never; +inf only if allow_pos_inf;
    -inf never; ``>= 0`` if nonnegative.
    """
    native = np.dtype(wire_dtype).newbyteorder("=")
    is_float = native.kind == "f"
    accepted_kinds = "fiu" if is_float else "iu"
    description = f"{native.name}" + (f" (n, {columns})" if columns > 1 else "")

    def check(name: str, value: Any) -> np.ndarray:
        try:
            array = np.asarray(value)
        except (ValueError, TypeError) as exc:  # ragged nested lists and the like
            raise MessageError(f"{name}: must be an array of {description}: {exc}") from None
        # `[]` is float64 to numpy; an empty list is still a fine empty integer array.
        if array.dtype.kind not in accepted_kinds and not (array.size == 0 and array.dtype.kind == "f"):
            raise MessageError(f"{name}: must be an array of {description}, got dtype {array.dtype}")
        if columns > 1:
            if array.size == 0:
                array = array.reshape(0, columns)
            if array.ndim != 2 or array.shape[1] != columns:
                raise MessageError(f"{name}: must have shape (n, {columns}), got {array.shape}")
        elif array.ndim != 1:
            raise MessageError(f"{name}: must be one-dimensional, got shape {array.shape}")
        if not is_float and array.size and array.dtype != native:
            info = np.iinfo(native)
            low, high = array.min(), array.max()
            if low < info.min or high > info.max:
                raise MessageError(f"{name}: values must be in {info.min}..{info.max}, got {low}..{high}")
        if array.dtype != native or array.flags.writeable or not array.flags.c_contiguous:
            # The float64 -> float32 rounding of `density` may overflow to inf; that is
            # reported by the finiteness check below, not as a numpy warning.
            with np.errstate(over="ignore", invalid="ignore"):
                array = np.array(array, dtype=native, order="C", copy=True)
            array.flags.writeable = False
        if is_float and array.size:
            if allow_pos_inf:
                if np.isnan(array).any():
                    raise MessageError(f"{name}: must not contain NaN (element {_first(np.isnan(array))})")
            elif not np.isfinite(array).all():
                bad = _first(~np.isfinite(array))
                raise MessageError(f"{name}: must be finite, element {bad} is {float(array[bad])!r}")
            if nonnegative and (array < 0).any():
                bad = _first(array < 0)
                raise MessageError(f"{name}: must be >= 0, element {bad} is {float(array[bad])!r}")
        return array

    return Rule("array", check, dtype=wire_dtype, columns=columns)


def _first(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


_ROBOT_ID = _text_rule(pattern=ID_PATTERN)
_ROBOT_ID_OR_ALL = _text_rule(pattern=ID_PATTERN, also=(ALL_ROBOTS,))
_MAP_ID = _text_rule(pattern=ID_PATTERN)
_SERVICE = _text_rule(pattern=SERVICE_PATTERN)
_FRAME = _text_rule(min_chars=1)
_TEXT = _text_rule()
_STATE = _text_rule(choices=STATES)
_UINT64 = _int_rule(0, UINT64_MAX)
_INT64 = _int_rule(INT64_MIN, INT64_MAX)
_FINITE = _float_rule()
_NONNEGATIVE = _float_rule(lo=0.0)
_POSITIVE = _float_rule(lo=0.0, lo_open=True)
_BOOL = _bool_rule()
_COUNTERS = _counters_rule()
_CELLS = _array_rule("<i4", columns=2)
_VALUES = _array_rule("u1")


# ---------------------------------------------------------------------- base class


class Message:
    """Base of every wire message: validation on construction and array-aware equality.

    Messages compare equal when they are of the same class and every field is equal
    (arrays by shape and values). They are not hashable (arrays and maps are not).
    """

    __slots__ = ()

    SCHEMA: ClassVar[str]
    VERSION: ClassVar[int] = VERSION
    MIN_ITEMS: ClassVar[int] = 0
    MAX_ITEMS: ClassVar[int] = 0

    def __post_init__(self) -> None:
        for name, value in zip(_names(type(self)), checked_values(self), strict=True):
            object.__setattr__(self, name, value)  # frozen: normalise in place once

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        for wf in wire_fields(type(self)):
            mine, theirs = getattr(self, wf.name), getattr(other, wf.name)
            if isinstance(mine, np.ndarray):
                if mine.shape != theirs.shape or not np.array_equal(mine, theirs):
                    return False
            elif mine != theirs:
                return False
        return True

    def __reduce__(self) -> tuple[Any, ...]:
        # Pickle/copy through the constructor: mappingproxy can't be pickled, and
        # going through __init__ re-validates whatever comes back.
        args = []
        for wf in wire_fields(type(self)):
            value = getattr(self, wf.name)
            args.append(dict(value) if wf.rule.kind == "counters" else value)
        return (type(self), tuple(args))


def checked_values(message: Message) -> list[Any]:
    """The message's field values in wire order, each checked (and normalised) by its
    rule, the arrays' lengths against each other and the class's limits: what
    construction does, without making a message (the codec re-checks one before it
    encodes it). Raises :class:`MessageError`."""
    cls = type(message)
    values = []
    n: int | None = None
    first = ""
    for wf in wire_fields(cls):
        value = wf.rule.check(wf.name, getattr(message, wf.name))
        values.append(value)
        if wf.rule.kind == "array":
            if n is None:
                n, first = len(value), wf.name
            elif len(value) != n:
                raise MessageError(f"{wf.name}: has {len(value)} elements but {first} has {n}")
    if n is not None and not cls.MIN_ITEMS <= n <= cls.MAX_ITEMS:
        raise MessageError(f"{first}: must have {cls.MIN_ITEMS}..{cls.MAX_ITEMS} elements, got {n}")
    return values


def _names(cls: type[Message]) -> tuple[str, ...]:
    found = _NAMES.get(cls)
    if found is None:
        found = _NAMES[cls] = tuple(wf.name for wf in wire_fields(cls))
    return found


_WIRE_FIELDS: dict[type[Message], tuple[WireField, ...]] = {}
_NAMES: dict[type[Message], tuple[str, ...]] = {}


def wire_fields(cls: type[Message]) -> tuple[WireField, ...]:
    """The fields of message class ``cls`` in wire order (after "schema" and "v")."""
    found = _WIRE_FIELDS.get(cls)
    if found is None:  # computed once per class: it runs on every construction
        found = tuple(WireField(f.name, f.metadata["rule"]) for f in fields(cls))  # type: ignore[arg-type]
        _WIRE_FIELDS[cls] = found
    return found


# ---------------------------------------------------------------------- messages


@dataclass(frozen=True, eq=False, slots=True)
class SonarScan(Message):
    """One scan of a sonar ring: n readings, each with the sensor pose at its firing.

    Topic ``himm/{robot}/sonar/scan``. All six arrays have the same length n,
    0 <= n <= 1024.

    Attributes:
        robot_id: robot that took the scan.
        seq: scan counter of this robot's ring (uint64).
        stamp_ns: start of the scan [ns].
        frame_id: frame of x_m, y_m, theta_rad (normally "map").
        sensor: index of the sensor on the ring of each reading (uint8).
        range_m: measured range [m]; +inf means no echo; never NaN or negative.
        t_ns: firing instant of each reading [ns] (int64).
        x_m, y_m: sensor origin at the firing instant, in frame_id [m]; finite.
        theta_rad: direction of the acoustic axis in frame_id [rad, CCW from +x]; finite.
    """

    SCHEMA: ClassVar[str] = "himm.sonar_scan"
    MAX_ITEMS: ClassVar[int] = 1024

    robot_id: str = _wire(_ROBOT_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    sensor: ByteArray = _wire(_array_rule("u1"))
    range_m: FloatArray = _wire(_array_rule("<f8", nonnegative=True, allow_pos_inf=True))
    t_ns: Int64Array = _wire(_array_rule("<i8"))
    x_m: FloatArray = _wire(_array_rule("<f8"))
    y_m: FloatArray = _wire(_array_rule("<f8"))
    theta_rad: FloatArray = _wire(_array_rule("<f8"))


@dataclass(frozen=True, eq=False, slots=True)
class Odometry(Message):
    """The robot's pose and velocity from its odometry.

    Topic ``himm/{robot}/odom``.

    Attributes:
        robot_id: robot the odometry belongs to.
        seq: message counter (uint64).
        stamp_ns: instant of the pose [ns].
        frame_id: frame of the pose (normally "odom").
        x_m, y_m: position in frame_id [m]; finite.
        yaw_rad: heading in frame_id [rad, CCW from +x]; finite.
        speed_mps: translational speed [m/s]; finite, >= 0.
        yaw_rate_radps: rate of turn [rad/s, CCW positive]; finite.
    """

    SCHEMA: ClassVar[str] = "himm.odometry"

    robot_id: str = _wire(_ROBOT_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    x_m: float = _wire(_FINITE)
    y_m: float = _wire(_FINITE)
    yaw_rad: float = _wire(_FINITE)
    speed_mps: float = _wire(_NONNEGATIVE)
    yaw_rate_radps: float = _wire(_FINITE)


@dataclass(frozen=True, eq=False, slots=True)
class GridDelta(Message):
    """Cells of the histogram grid changed since the previous delta of the same stream.

    Topics ``himm/{robot}/grid/delta`` (the scan stream: a delta after every scan) and
    ``himm/{robot}/grid/coalesced/delta`` (the coalesced stream: at most one a period,
    every cell changed since its previous one); each stream is numbered on its own.
    Cell (ix, iy) covers
    ``[ix*s, (ix+1)*s) x [iy*s, (iy+1)*s)`` of the map frame, s = cell_size_m.
    0 <= n <= 1_048_576 cells.

    Attributes:
        robot_id: robot whose map this is.
        map_id: one mapper session's map (1..64 of [A-Za-z0-9_-]); a new map_id means
            the mapper restarted and replicas must resync from a snapshot.
        seq: delta number within map_id and stream: 1, 2, 3, ... consecutively
            (uint64, >= 1).
        stamp_ns: instant of the newest reading included [ns].
        frame_id: frame of the grid (normally "map").
        cell_size_m: side of a square cell [m]; finite, > 0.
        cells: (n, 2) int32, columns ix, iy.
        values: new certainty value of each cell (uint8; the HIMM grid uses 0..15).
    """

    SCHEMA: ClassVar[str] = "himm.grid_delta"
    MAX_ITEMS: ClassVar[int] = 1_048_576

    robot_id: str = _wire(_ROBOT_ID)
    map_id: str = _wire(_MAP_ID)
    seq: int = _wire(_int_rule(1, UINT64_MAX))
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    cell_size_m: float = _wire(_POSITIVE)
    cells: CellArray = _wire(_CELLS)
    values: ByteArray = _wire(_VALUES)


#: Cells per side of a snapshot tile (the histogram grid's own tile).
SNAPSHOT_TILE = 64
#: Cells of one snapshot tile.
SNAPSHOT_TILE_CELLS = SNAPSHOT_TILE * SNAPSHOT_TILE
#: Largest state of a snapshot cell: 0 is unknown, 1 + CV for a known cell (CV 0..15).
MAX_SNAPSHOT_STATE = 16
#: Tiles a whole snapshot may declare: 2**20 tiles = 4 Gi cells (6.7 km square at
#: 10 cm). A receiver bounds what it accepts far below this (a maximum map size).
MAX_SNAPSHOT_TILES = 1_048_576
#: Largest |tile coordinate|, so every cell index (64 * tile + 63) fits int32.
MAX_TILE_COORDINATE = 2**25 - 1
#: Tiles per chunk: 224 tiles keep an encoded chunk under 1 MiB (SNAPSHOT_CHUNK_BYTES).
MAX_CHUNK_TILES = 224
#: Bound on the encoded size of one snapshot chunk [bytes].
SNAPSHOT_CHUNK_BYTES = 1024 * 1024


@dataclass(frozen=True, eq=False, slots=True)
class GridSnapshot(Message):
    """One chunk of a snapshot of the grid (version 2): a bounded part of every known tile.

    A snapshot is the reply stream of the ``himm/{robot}/grid/snapshot`` queryable (or,
    numbered as the coalesced stream, ``himm/{robot}/grid/coalesced/snapshot``): the
    mapper answers one query with ``chunks`` replies, chunk 0 .. chunks-1, all with the
    same ``map_id``, ``snapshot_id``, ``seq``, header and ``total_tiles``. Each carries
    0..224 whole 64 x 64-cell tiles, so an encoded chunk stays under 1 MiB whatever the
    map's size. Applying the deltas seq+1, seq+2, ... of the same map_id and stream to
    the reassembled tiles reproduces the mapper's grid. Fields as in :class:`GridDelta`,
    except:

    Attributes:
        seq: newest delta seq the snapshot includes; 0 if none yet (uint64).
        snapshot_id: identifies one snapshot among the sender's (uint64); every chunk
            of it carries the same value.
        chunk: index of this chunk, 0 <= chunk < chunks.
        chunks: number of chunks of the snapshot, 1..total_tiles (1 for an empty map).
        total_tiles: tiles of the whole snapshot, 0..1_048_576.
        first_tile: index of this chunk's first tile in the snapshot's tile sequence;
            first_tile + n <= total_tiles. The chunks' ranges tile 0..total_tiles-1
            without overlap.
        tiles: (n, 2) int32, columns tx, ty: tile (tx, ty) holds the cells
            ix = 64 tx + lx, iy = 64 ty + ly for lx, ly in 0..63; |tx|, |ty| < 2**25.
            No tile appears twice in a snapshot. A chunk of a non-empty snapshot has
            n >= 1.
        states: (n, 4096) uint8: the cells of each tile row by row from the lowest y,
            ``states[k, 64 ly + lx]``; 0 = unknown, 1 + CV (1..16) = known with that CV.
            A tile with no known cell may be left out.
    """

    SCHEMA: ClassVar[str] = "himm.grid_snapshot"
    VERSION: ClassVar[int] = 2
    MAX_ITEMS: ClassVar[int] = MAX_CHUNK_TILES

    robot_id: str = _wire(_ROBOT_ID)
    map_id: str = _wire(_MAP_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    cell_size_m: float = _wire(_POSITIVE)
    snapshot_id: int = _wire(_UINT64)
    chunk: int = _wire(_int_rule(0, MAX_SNAPSHOT_TILES - 1))
    chunks: int = _wire(_int_rule(1, MAX_SNAPSHOT_TILES))
    total_tiles: int = _wire(_int_rule(0, MAX_SNAPSHOT_TILES))
    first_tile: int = _wire(_int_rule(0, MAX_SNAPSHOT_TILES))
    tiles: CellArray = _wire(_array_rule("<i4", columns=2))
    states: ByteArray = _wire(_array_rule("u1", columns=SNAPSHOT_TILE_CELLS))

    def __post_init__(self) -> None:
        Message.__post_init__(self)
        n = len(self.tiles)
        if self.chunk >= self.chunks:
            raise MessageError(f"chunk: must be below chunks ({self.chunks}), got {self.chunk}")
        if self.chunks > max(1, self.total_tiles):
            raise MessageError(
                f"chunks: at most max(1, total_tiles) = {max(1, self.total_tiles)}, got {self.chunks}"
            )
        if self.first_tile + n > self.total_tiles:
            raise MessageError(
                f"tiles: first_tile {self.first_tile} + {n} tiles exceeds total_tiles {self.total_tiles}"
            )
        if n == 0 and self.total_tiles > 0:
            raise MessageError("tiles: a chunk of a non-empty snapshot must carry at least one tile")
        if n and int(np.abs(self.tiles.astype(np.int64)).max()) > MAX_TILE_COORDINATE:
            raise MessageError(
                f"tiles: coordinates must lie in -{MAX_TILE_COORDINATE}..{MAX_TILE_COORDINATE}"
            )
        if n and int(self.states.max()) > MAX_SNAPSHOT_STATE:
            raise MessageError(f"states: must be 0..{MAX_SNAPSHOT_STATE}, got {int(self.states.max())}")


@dataclass(frozen=True, eq=False, slots=True)
class PolarHistogram(Message):
    """The VFH polar obstacle density around the robot and the steering it chose.

    Topic ``himm/{robot}/vfh/histogram``. 1 <= n <= 720 sectors.

    Attributes:
        robot_id: robot the histogram was computed for.
        seq: message counter (uint64).
        stamp_ns: instant of the pose the histogram was computed at [ns].
        frame_id: frame of the angles (normally "map").
        sector_rad: width of one sector [rad]; finite, > 0 (normally n * sector_rad = 2 pi).
        density: smoothed polar obstacle density per sector (float32, finite, >= 0);
            sector k covers [k * sector_rad, (k + 1) * sector_rad) CCW from +x of frame_id.
        threshold: density above which a sector is blocked; finite, >= 0.
        target_rad: direction to the goal [rad, CCW from +x]; finite.
        steer_rad: direction chosen [rad, CCW from +x]; finite.
        speed_mps: speed chosen [m/s]; finite, >= 0.
        blocked: true when every sector is above threshold.
    """

    SCHEMA: ClassVar[str] = "himm.vfh_histogram"
    MIN_ITEMS: ClassVar[int] = 1
    MAX_ITEMS: ClassVar[int] = 720

    robot_id: str = _wire(_ROBOT_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    sector_rad: float = _wire(_POSITIVE)
    density: Float32Array = _wire(_array_rule("<f4", nonnegative=True))
    threshold: float = _wire(_NONNEGATIVE)
    target_rad: float = _wire(_FINITE)
    steer_rad: float = _wire(_FINITE)
    speed_mps: float = _wire(_NONNEGATIVE)
    blocked: bool = _wire(_BOOL)


@dataclass(frozen=True, eq=False, slots=True)
class DriveCommand(Message):
    """A speed and steering command for a synchro-drive robot.

    Topic ``himm/{robot}/drive/cmd``.

    Attributes:
        robot_id: robot to drive.
        seq: command counter (uint64).
        stamp_ns: instant the command was computed [ns].
        speed_mps: translational speed [m/s]; finite, >= 0.
        heading_rad: steering direction in the map frame [rad, CCW from +x]; finite.
        source: who computed it, e.g. "vfh" (0..256 characters).
    """

    SCHEMA: ClassVar[str] = "himm.drive_cmd"

    robot_id: str = _wire(_ROBOT_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    speed_mps: float = _wire(_NONNEGATIVE)
    heading_rad: float = _wire(_FINITE)
    source: str = _wire(_TEXT)


@dataclass(frozen=True, eq=False, slots=True)
class Goal(Message):
    """A goal position for a robot.

    Topic ``himm/{robot}/goal``.

    Attributes:
        robot_id: robot the goal is for.
        stamp_ns: instant the goal was set [ns].
        frame_id: frame of x_m, y_m (normally "map").
        x_m, y_m: goal position in frame_id [m]; finite.
        tolerance_m: the goal is reached within this distance [m]; finite, > 0.
    """

    SCHEMA: ClassVar[str] = "himm.goal"

    robot_id: str = _wire(_ROBOT_ID)
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    x_m: float = _wire(_FINITE)
    y_m: float = _wire(_FINITE)
    tolerance_m: float = _wire(_POSITIVE)


@dataclass(frozen=True, eq=False, slots=True)
class ServiceStatus(Message):
    """Health of one service.

    Topic ``himm/{robot}/status/{service}``.

    Attributes:
        robot_id: robot served, or "*" for a service serving many robots.
        service: service name (1..32 of [a-z0-9-]).
        stamp_ns: instant of the status [ns].
        state: one of "starting", "ok", "degraded", "error", "stopping".
        detail: human-readable explanation (0..256 characters).
        counters: up to 64 named non-negative integer counters (uint64); keys 1..64
            characters. Stored read-only with keys sorted.
    """

    SCHEMA: ClassVar[str] = "himm.status"

    robot_id: str = _wire(_ROBOT_ID_OR_ALL)
    service: str = _wire(_SERVICE)
    stamp_ns: int = _wire(_INT64)
    state: str = _wire(_STATE)
    detail: str = _wire(_TEXT)
    counters: Mapping[str, int] = _wire(_COUNTERS)


@dataclass(frozen=True, eq=False, slots=True)
class SimTruth(Message):
    """Ground truth from the drive gateway's simulator: the true pose and any collision.

    Topic ``himm/{robot}/sim/truth``. Only a simulator publishes it; a real robot has
    no such topic. The sonar gateway's simulator fires its sensors from these poses;
    tests and monitors read collisions from it.

    Attributes:
        robot_id: robot the truth belongs to.
        seq: message counter (uint64).
        stamp_ns: wall-clock instant of the pose [ns].
        sim_time_s: the simulation clock at that instant [s] (when the moving objects
            walk); finite, >= 0. A sonar simulator maps its firing instants through it.
        frame_id: frame of the pose (normally "map").
        x_m, y_m: true position [m]; finite.
        yaw_rad: true heading (the synchro-drive turret) [rad, CCW from +x]; finite.
        speed_mps: true speed [m/s]; finite, >= 0.
        collided: the robot has touched an obstacle and stopped.
        collision_what: what it touched ("" if it has not).
        collision_stamp_ns: when it touched [ns] (0 if it has not).
        collision_x_m, collision_y_m: where the robot's centre was then [m] (0 if not).
    """

    SCHEMA: ClassVar[str] = "himm.sim_truth"

    robot_id: str = _wire(_ROBOT_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    sim_time_s: float = _wire(_NONNEGATIVE)
    frame_id: str = _wire(_FRAME)
    x_m: float = _wire(_FINITE)
    y_m: float = _wire(_FINITE)
    yaw_rad: float = _wire(_FINITE)
    speed_mps: float = _wire(_NONNEGATIVE)
    collided: bool = _wire(_BOOL)
    collision_what: str = _wire(_TEXT)
    collision_stamp_ns: int = _wire(_INT64)
    collision_x_m: float = _wire(_FINITE)
    collision_y_m: float = _wire(_FINITE)


#: Largest :attr:`RobotState.command_age_s` [s]: an hour or more since the last drive
#: command, or none yet, is sent as this.
MAX_COMMAND_AGE_S = 3600.0


@dataclass(frozen=True, eq=False, slots=True)
class RobotState(Message):
    """A low-rate summary of a robot's drive, from its drive gateway (version 1).

    Topic ``himm/{robot}/drive/state``, at the gateway's ``state_hz`` (5 Hz by default):
    what a fleet view needs (pose, speed, the last command and the watchdog, a
    collision) without the 25 Hz odometry and the planner's command stream.

    Attributes:
        robot_id: robot the state belongs to.
        seq: message counter (uint64).
        stamp_ns: instant of the pose [ns].
        frame_id: frame of the pose (normally "odom", as the odometry's).
        x_m, y_m: position in frame_id [m]; finite.
        yaw_rad: heading in frame_id [rad, CCW from +x]; finite.
        speed_mps: translational speed [m/s]; finite, >= 0.
        command_source: source of the last drive command the gateway applied (e.g.
            "vfh+", "arrived", "waiting", "stale"); "" if none yet (0..256 characters).
        command_seq: seq of that command (uint64; 0 if none yet).
        command_speed_mps: speed that command asked for [m/s]; finite, >= 0 (0 if none).
        command_age_s: time since that command arrived at the gateway [s]; finite,
            0..3600: an hour or more, or no command yet, is sent as 3600 (the cap).
        watchdog_stopped: the gateway's watchdog holds the robot stopped: no command
            within its period (or none yet).
        collided: the robot has touched an obstacle and stopped (simulator; a real
            drive reports false).
        collision_what: what it touched ("" if it has not; 0..256 characters).
    """

    SCHEMA: ClassVar[str] = "himm.robot_state"

    robot_id: str = _wire(_ROBOT_ID)
    seq: int = _wire(_UINT64)
    stamp_ns: int = _wire(_INT64)
    frame_id: str = _wire(_FRAME)
    x_m: float = _wire(_FINITE)
    y_m: float = _wire(_FINITE)
    yaw_rad: float = _wire(_FINITE)
    speed_mps: float = _wire(_NONNEGATIVE)
    command_source: str = _wire(_TEXT)
    command_seq: int = _wire(_UINT64)
    command_speed_mps: float = _wire(_NONNEGATIVE)
    command_age_s: float = _wire(_float_rule(lo=0.0, hi=MAX_COMMAND_AGE_S))
    watchdog_stopped: bool = _wire(_BOOL)
    collided: bool = _wire(_BOOL)
    collision_what: str = _wire(_TEXT)


#: Every message class of the contract, in the order of proto/README.md.
MESSAGE_TYPES: tuple[type[Message], ...] = (
    SonarScan,
    Odometry,
    GridDelta,
    GridSnapshot,
    PolarHistogram,
    DriveCommand,
    Goal,
    ServiceStatus,
    SimTruth,
    RobotState,
)
