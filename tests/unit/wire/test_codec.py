"""The msgpack codec: round trips, every validation rule, limits, and fuzzing.

The fuzz tests assert the decoder's one promise about bad input: it raises
DecodeError and nothing else (no KeyError, TypeError, OverflowError, ...).
"""

from __future__ import annotations

import copy
import math
import pickle
import struct
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from himm.wire.codec import (
    ENCODING,
    MAX_MESSAGE_BYTES,
    SCHEMAS,
    DecodeError,
    EncodeError,
    decode,
    encode,
    encoding_with_schema,
    max_message_bytes,
)
from himm.wire.messages import (
    INT64_MAX,
    INT64_MIN,
    MAX_COMMAND_AGE_S,
    MAX_TILE_COORDINATE,
    MESSAGE_TYPES,
    SNAPSHOT_CHUNK_BYTES,
    SNAPSHOT_TILE_CELLS,
    UINT64_MAX,
    DriveCommand,
    Goal,
    GridDelta,
    GridSnapshot,
    Message,
    MessageError,
    Odometry,
    PolarHistogram,
    RobotState,
    ServiceStatus,
    SimTruth,
    SonarScan,
    wire_fields,
)

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------- strategies

ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
services = st.from_regex(r"[a-z0-9-]{1,32}", fullmatch=True)
texts = st.text(max_size=256)
frames = st.text(min_size=1, max_size=256)
u64 = st.integers(0, UINT64_MAX)
i64 = st.integers(INT64_MIN, INT64_MAX)
finite = st.floats(allow_nan=False, allow_infinity=False)
nonneg = st.floats(min_value=0.0, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=0.0, exclude_min=True, allow_nan=False, allow_infinity=False)


def f8(n: int, elements: st.SearchStrategy[float] = finite) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, n, elements=elements)


@st.composite
def sonar_scans(draw: st.DrawFn) -> SonarScan:
    n = draw(st.integers(0, 16))
    return SonarScan(
        robot_id=draw(ids),
        seq=draw(u64),
        stamp_ns=draw(i64),
        frame_id=draw(frames),
        sensor=draw(hnp.arrays(np.uint8, n)),
        range_m=draw(f8(n, st.floats(min_value=0.0, allow_nan=False))),  # includes +inf
        t_ns=draw(hnp.arrays(np.int64, n)),
        x_m=draw(f8(n)),
        y_m=draw(f8(n)),
        theta_rad=draw(f8(n)),
    )


@st.composite
def odometries(draw: st.DrawFn) -> Odometry:
    return Odometry(
        draw(ids), draw(u64), draw(i64), draw(frames), draw(finite), draw(finite), draw(finite),
        draw(nonneg), draw(finite),
    )  # fmt: skip


@st.composite
def grids(draw: st.DrawFn) -> GridDelta:
    n = draw(st.integers(0, 16))
    return GridDelta(
        robot_id=draw(ids),
        map_id=draw(ids),
        seq=draw(st.integers(1, UINT64_MAX)),
        stamp_ns=draw(i64),
        frame_id=draw(frames),
        cell_size_m=draw(positive),
        cells=draw(hnp.arrays(np.int32, (n, 2))),
        values=draw(hnp.arrays(np.uint8, n)),
    )


@st.composite
def snapshot_chunks(draw: st.DrawFn) -> GridSnapshot:
    """Any valid chunk: n tiles at first_tile of total_tiles, chunk of chunks."""
    n = draw(st.integers(0, 3))
    total = draw(st.integers(n, 100_000)) if n else 0
    chunks = draw(st.integers(1, max(1, total)))
    coordinate = st.integers(-MAX_TILE_COORDINATE, MAX_TILE_COORDINATE)
    return GridSnapshot(
        robot_id=draw(ids),
        map_id=draw(ids),
        seq=draw(u64),
        stamp_ns=draw(i64),
        frame_id=draw(frames),
        cell_size_m=draw(positive),
        snapshot_id=draw(u64),
        chunk=draw(st.integers(0, chunks - 1)),
        chunks=chunks,
        total_tiles=total,
        first_tile=draw(st.integers(0, total - n)),
        tiles=draw(hnp.arrays(np.int32, (n, 2), elements=coordinate)),
        states=draw(hnp.arrays(np.uint8, (n, SNAPSHOT_TILE_CELLS), elements=st.integers(0, 16))),
    )


@st.composite
def histograms(draw: st.DrawFn) -> PolarHistogram:
    n = draw(st.integers(1, 40))
    density = hnp.arrays(
        np.float32,
        n,
        elements=st.floats(min_value=0.0, width=32, allow_nan=False, allow_infinity=False),
    )
    return PolarHistogram(
        draw(ids), draw(u64), draw(i64), draw(frames), draw(positive), draw(density),
        draw(nonneg), draw(finite), draw(finite), draw(nonneg), draw(st.booleans()),
    )  # fmt: skip


@st.composite
def drive_commands(draw: st.DrawFn) -> DriveCommand:
    return DriveCommand(draw(ids), draw(u64), draw(i64), draw(nonneg), draw(finite), draw(texts))


@st.composite
def goals(draw: st.DrawFn) -> Goal:
    return Goal(draw(ids), draw(i64), draw(frames), draw(finite), draw(finite), draw(positive))


@st.composite
def statuses(draw: st.DrawFn) -> ServiceStatus:
    return ServiceStatus(
        robot_id=draw(ids | st.just("*")),
        service=draw(services),
        stamp_ns=draw(i64),
        state=draw(st.sampled_from(["starting", "ok", "degraded", "error", "stopping"])),
        detail=draw(texts),
        counters=draw(st.dictionaries(st.text(min_size=1, max_size=64), u64, max_size=8)),
    )


@st.composite
def sim_truths(draw: st.DrawFn) -> SimTruth:
    return SimTruth(
        draw(ids), draw(u64), draw(i64), draw(nonneg), draw(frames), draw(finite), draw(finite),
        draw(finite), draw(nonneg), draw(st.booleans()), draw(texts), draw(i64), draw(finite), draw(finite),
    )  # fmt: skip


@st.composite
def robot_states(draw: st.DrawFn) -> RobotState:
    return RobotState(
        draw(ids), draw(u64), draw(i64), draw(frames), draw(finite), draw(finite), draw(finite),
        draw(nonneg), draw(texts), draw(u64), draw(nonneg),
        draw(st.floats(0.0, MAX_COMMAND_AGE_S)), draw(st.booleans()), draw(st.booleans()), draw(texts),
    )  # fmt: skip


STRATEGIES: dict[type[Message], st.SearchStrategy[Any]] = {
    SonarScan: sonar_scans(),
    Odometry: odometries(),
    SimTruth: sim_truths(),
    RobotState: robot_states(),
    GridDelta: grids(),
    GridSnapshot: snapshot_chunks(),
    PolarHistogram: histograms(),
    DriveCommand: drive_commands(),
    Goal: goals(),
    ServiceStatus: statuses(),
}
messages = st.one_of(*STRATEGIES.values())

# Anything msgpack can pack (including non-string map keys and NaN).
leaves = (
    st.none()
    | st.booleans()
    | st.integers(INT64_MIN, UINT64_MAX)
    | st.floats()
    | st.text(max_size=20)
    | st.binary(max_size=64)
)
structures = st.recursive(
    leaves,
    lambda children: (
        st.lists(children, max_size=5)
        | st.dictionaries(st.text(max_size=10) | st.integers(-5, 5), children, max_size=5)
    ),
    max_leaves=20,
)
# The same with string keys only, so that the decoder gets past the unpacker.
str_key_structures = st.recursive(
    leaves,
    lambda children: (
        st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5)
    ),
    max_leaves=10,
)


def decode_or_reject(data: bytes, expected: type[Message] | None = None) -> Message | None:
    """decode(), where DecodeError is an acceptable outcome; any other exception propagates."""
    try:
        msg = decode(data, expected)
    except DecodeError as exc:
        assert exc.reason
        assert exc.schema is None or exc.schema in SCHEMAS
        return None
    assert isinstance(msg, Message)
    return msg


def wire_dict(msg: Message) -> dict[str, Any]:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(obj: Any) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def reason_of(data: bytes, expected: type[Message] | None = None) -> str:
    with pytest.raises(DecodeError) as info:
        decode(data, expected)
    return info.value.reason


GOAL = Goal("carmel", 1_700_000_000_000_000_000, "map", 5.0, -2.25, 0.3)
SCAN = SonarScan("carmel", 1, 2, "map", [0, 1], [1.5, math.inf], [3, 4], [0.0, 0.1], [0.0, 0.0], [0.0, 1.0])
DELTA = GridDelta("carmel", "m1", 3, 4, "map", 0.1, [[1, 2], [3, 4]], [5, 6])
STATUS = ServiceStatus("carmel", "mapper", 0, "ok", "fine", {"b": 2, "a": 1})
STATE = RobotState("carmel", 1, 2, "odom", 1.0, 2.0, 0.5, 0.4, "vfh+", 7, 0.5, 0.1, False, False, "")

# ---------------------------------------------------------------- round trips


@FAST
@given(messages)
def test_round_trip(msg: Message) -> None:
    data = encode(msg)
    assert decode(data) == msg
    again = decode(data, type(msg))
    assert again == msg
    assert encode(again) == data  # canonical: re-encoding gives the same bytes


@FAST
@given(messages)
def test_wire_layout(msg: Message) -> None:
    pairs = msgpack.unpackb(encode(msg), raw=False, object_pairs_hook=list)
    names = [key for key, _ in pairs]
    assert names == ["schema", "v", *(wf.name for wf in wire_fields(type(msg)))]
    assert pairs[0][1] == msg.SCHEMA and pairs[1][1] == msg.VERSION
    for (name, value), wf in zip(pairs[2:], wire_fields(type(msg)), strict=True):
        if wf.rule.kind == "array":
            assert isinstance(value, bytes), name
            assert value == getattr(msg, name).astype(wf.rule.dtype).tobytes()


def test_every_schema_is_registered() -> None:
    assert set(SCHEMAS) == {
        "himm.sonar_scan",
        "himm.odometry",
        "himm.grid_delta",
        "himm.grid_snapshot",
        "himm.vfh_histogram",
        "himm.drive_cmd",
        "himm.goal",
        "himm.status",
        "himm.sim_truth",
        "himm.robot_state",
    }
    assert set(SCHEMAS.values()) == set(MESSAGE_TYPES) == set(STRATEGIES)
    assert {cls: cls.VERSION for cls in MESSAGE_TYPES if cls.VERSION != 1} == {GridSnapshot: 2}


def test_encoding_names() -> None:
    assert ENCODING == "application/msgpack"
    assert encoding_with_schema(GridDelta) == "himm.grid_delta/1"
    zenoh = pytest.importorskip("zenoh")
    encoding = zenoh.Encoding(ENCODING).with_schema(encoding_with_schema(GridDelta))
    assert str(encoding) == "application/msgpack;himm.grid_delta/1"


def test_cells_travel_interleaved_little_endian() -> None:
    assert wire_dict(DELTA)["cells"] == struct.pack("<4i", 1, 2, 3, 4)
    assert wire_dict(DELTA)["values"] == bytes([5, 6])


def test_scalars_use_msgpack_types() -> None:
    data = encode(GOAL)
    assert b"\xcb" + struct.pack(">d", 5.0) in data  # float64 even for integral values
    odom = Odometry("r", UINT64_MAX, INT64_MIN, "odom", 0.0, 0.0, 0.0, 0.0, 0.0)
    assert b"\xcf" + b"\xff" * 8 in encode(odom)  # uint64
    assert b"\xd3\x80" + b"\x00" * 7 in encode(odom)  # int64
    hist = PolarHistogram("r", 0, 0, "map", 1.0, [0.0], 0.0, 0.0, 0.0, 0.0, True)
    assert b"\xa7blocked\xc3" in encode(hist)  # msgpack true


def test_counters_encode_sorted_whatever_the_insertion_order() -> None:
    other = ServiceStatus("carmel", "mapper", 0, "ok", "fine", {"a": 1, "b": 2})
    assert encode(STATUS) == encode(other)
    assert list(wire_dict(STATUS)["counters"]) == ["a", "b"]


def test_extreme_values_round_trip() -> None:
    scan = SonarScan(
        "x" * 64, UINT64_MAX, INT64_MIN, "\u00e9" * 256, [255], [math.inf],
        [INT64_MAX], [-1e300], [5e-324], [-0.0],
    )  # fmt: skip
    assert decode(encode(scan)) == scan
    assert math.copysign(1.0, decode(encode(scan)).theta_rad[0]) == -1.0  # -0.0 kept


# ---------------------------------------------------------------- decode rules


def test_version_error_names_schema_and_version() -> None:
    obj = wire_dict(DELTA) | {"v": 2}
    with pytest.raises(DecodeError) as info:
        decode(pack(obj))
    assert info.value.reason == "unsupported version 2 of himm.grid_delta"
    assert info.value.schema == "himm.grid_delta"
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("version", [True, "1", 1.0, None, 0])
def test_version_must_be_the_integer_1(version: Any) -> None:
    obj = wire_dict(GOAL)
    obj["v"] = version
    if version is None:
        del obj["v"]
    assert "v" in reason_of(pack(obj)) or "version" in reason_of(pack(obj))


def test_expected_schema() -> None:
    assert decode(encode(GOAL), Goal) == GOAL
    with pytest.raises(DecodeError) as info:
        decode(encode(GOAL), Odometry)
    assert info.value.reason == "expected himm.odometry, got himm.goal"
    assert info.value.schema == "himm.goal"


def test_bad_arguments_are_type_errors() -> None:
    with pytest.raises(TypeError):
        decode("not bytes")  # type: ignore[call-overload]
    with pytest.raises(TypeError):
        decode(encode(GOAL), dict)  # type: ignore[call-overload]
    with pytest.raises(TypeError):
        decode(encode(GOAL), Message)


def test_bytes_like_inputs() -> None:
    data = encode(GOAL)
    assert decode(bytearray(data)) == GOAL
    assert decode(memoryview(data)) == GOAL


@pytest.mark.parametrize(
    ("data", "fragment"),
    [
        (b"", "not valid msgpack"),
        (b"\xc1", "not valid msgpack"),
        (pack([1, 2]), "top level is array"),
        (pack("himm.goal"), "top level is str"),
        (pack({"v": 1}), "missing field 'schema'"),
        (pack({"schema": b"himm.goal", "v": 1}), "schema: must be a string"),
        (pack({"schema": "himm.nope", "v": 1}), "unknown schema 'himm.nope'"),
        (pack({"schema": "himm.goal"}), "missing field 'v'"),
        (pack({"schema": "himm.goal", "v": 1}), "missing field 'robot_id'"),
        (encode(GOAL) + b"\x00", "trailing bytes"),
        (encode(GOAL)[:-3], "not valid msgpack"),
        (pack({**wire_dict(GOAL), 3: 4}), "map key"),
        (pack(msgpack.ExtType(1, b"abc")), "not valid msgpack"),
    ],
)
def test_structural_errors(data: bytes, fragment: str) -> None:
    assert fragment in reason_of(data)


def test_duplicate_keys_are_rejected() -> None:
    data = encode(GOAL)
    doubled = bytes([data[0] + 1]) + data[1:] + pack("x_m") + pack(6.0)
    assert "duplicate map key 'x_m'" in reason_of(doubled)


def test_unknown_keys_are_ignored() -> None:
    obj = wire_dict(SCAN) | {"future": [1, {"a": None}], "more": b"\x00" * 100}
    assert decode(pack(obj)) == SCAN


def test_key_order_does_not_matter_to_the_decoder() -> None:
    obj = wire_dict(SCAN)
    assert decode(pack(dict(reversed(list(obj.items()))))) == SCAN


def test_int_is_accepted_where_a_float_is_expected() -> None:
    obj = wire_dict(GOAL) | {"x_m": 5, "tolerance_m": UINT64_MAX}
    goal = decode(pack(obj), Goal)
    assert goal.x_m == 5.0 and type(goal.x_m) is float
    assert goal.tolerance_m == float(UINT64_MAX)


def test_float32_scalars_are_accepted() -> None:
    goal = decode(msgpack.packb(wire_dict(GOAL), use_single_float=True), Goal)
    assert goal.x_m == 5.0 and goal.y_m == -2.25
    assert goal.tolerance_m == float(np.float32(0.3))


@pytest.mark.parametrize(
    ("field", "value", "fragment"),
    [
        ("seq", True, "seq: must be an integer, got bool"),
        ("seq", 1.0, "seq: must be an integer, got float"),
        ("seq", -1, "seq: must be in 0.."),
        ("stamp_ns", 2**63, "stamp_ns: must be in"),
        ("robot_id", "a/b", "robot_id: 'a/b' does not match"),
        ("robot_id", "*", "robot_id"),
        ("robot_id", b"carmel", "robot_id: must be a string"),
        ("frame_id", "", "frame_id: must be 1..256"),
        ("frame_id", "x" * 257, "frame_id: must be 1..256"),
        ("range_m", [1.0, 2.0], "range_m: must be bin"),
        ("range_m", b"\x00" * 15, "range_m: bin of 15 bytes"),
        ("range_m", struct.pack("<2d", math.nan, 1.0), "range_m: must not contain NaN"),
        ("range_m", struct.pack("<2d", -1.0, 1.0), "range_m: must be >= 0"),
        ("range_m", struct.pack("<2d", -math.inf, 1.0), "range_m: must be >= 0"),
        ("x_m", struct.pack("<2d", math.inf, 1.0), "x_m: must be finite"),
        ("theta_rad", struct.pack("<1d", 0.0), "theta_rad: has 1 elements but sensor has 2"),
        ("t_ns", b"\x00" * 12, "t_ns: bin of 12 bytes"),
        ("sensor", "ab", "sensor: must be bin"),
    ],
)
def test_field_errors(field: str, value: Any, fragment: str) -> None:
    obj = wire_dict(SCAN)
    obj[field] = value
    with pytest.raises(DecodeError) as info:
        decode(pack(obj), SonarScan)
    assert fragment in info.value.reason
    assert info.value.schema == "himm.sonar_scan"
    assert str(info.value).startswith("himm.sonar_scan: ")


@pytest.mark.parametrize(
    ("msg", "field", "value", "fragment"),
    [
        (GOAL, "x_m", math.nan, "x_m: must be finite"),
        (GOAL, "y_m", -math.inf, "y_m: must be finite"),
        (GOAL, "tolerance_m", 0.0, "tolerance_m: must be > 0"),
        (GOAL, "tolerance_m", None, "tolerance_m: must be a number, got None"),
        (GOAL, "x_m", "5", "x_m: must be a number, got str"),
        (GOAL, "x_m", True, "x_m: must be a number, got bool"),
        (DELTA, "seq", 0, "seq: must be in 1.."),
        (DELTA, "map_id", "", "map_id"),
        (DELTA, "map_id", "a" * 65, "map_id"),
        (DELTA, "cell_size_m", -0.1, "cell_size_m: must be > 0"),
        (DELTA, "cells", b"\x00" * 4, "cells: bin of 4 bytes"),
        (DELTA, "values", b"\x00", "values: has 1 elements but cells has 2"),
        (STATUS, "state", "OK", "state: must be one of"),
        (STATUS, "service", "Mapper", "service"),
        (STATUS, "detail", 5, "detail: must be a string"),
        (STATUS, "counters", [], "counters: must be a map"),
        (STATUS, "counters", {"a": -1}, "counters['a']: must be in 0.."),
        (STATUS, "counters", {"a": True}, "counters['a']: must be an integer"),
        (STATUS, "counters", {"": 1}, "counters key: must be 1..64"),
        (STATUS, "counters", {"k" * 65: 1}, "counters key: must be 1..64"),
        (STATUS, "counters", {"a": {"b": 1}}, "counters['a']: must be an integer"),
        (STATE, "command_age_s", math.inf, "command_age_s: must be finite"),
        (STATE, "command_age_s", math.nan, "command_age_s: must be finite"),
        (STATE, "command_age_s", -0.1, "command_age_s: must be >= 0"),
        (STATE, "command_age_s", MAX_COMMAND_AGE_S + 1, "command_age_s: must be <= 3600"),
        (STATE, "watchdog_stopped", 1, "watchdog_stopped: must be true or false"),
        (STATE, "collided", None, "collided: must be true or false"),
        (STATE, "command_source", "x" * 257, "command_source: must be 0..256"),
        (STATE, "collision_what", "x" * 257, "collision_what: must be 0..256"),
        (STATE, "speed_mps", -0.1, "speed_mps: must be >= 0"),
    ],
)
def test_more_field_errors(msg: Message, field: str, value: Any, fragment: str) -> None:
    obj = wire_dict(msg)
    obj[field] = value
    assert fragment in reason_of(pack(obj))


def test_histogram_sector_limits() -> None:
    hist = PolarHistogram("r", 0, 0, "map", 0.1, [1.0], 0.0, 0.0, 0.0, 0.0, False)
    obj = wire_dict(hist)
    assert decode(pack(obj | {"density": bytes(4 * 720)}), PolarHistogram).density.size == 720
    assert "over the limit of 720" in reason_of(pack(obj | {"density": bytes(4 * 721)}))
    assert "must have 1..720 elements, got 0" in reason_of(pack(obj | {"density": b""}))
    nan32 = np.array([np.nan], dtype="<f4").tobytes()
    assert "density: must be finite" in reason_of(pack(obj | {"density": nan32}))


def test_scan_reading_limit() -> None:
    n = 1025
    obj = wire_dict(SCAN) | {
        name: bytes(n * (1 if name == "sensor" else 8))
        for name in ("sensor", "range_m", "t_ns", "x_m", "y_m", "theta_rad")
    }
    assert "over the limit of 1024" in reason_of(pack(obj))
    obj = {k: (v[: len(v) // n * 1024] if isinstance(v, bytes) else v) for k, v in obj.items()}
    assert len(decode(pack(obj), SonarScan).range_m) == 1024


def test_delta_cell_limit() -> None:
    n = 1_048_576 + 1
    obj = wire_dict(DELTA) | {"cells": bytes(8 * (n - 1)), "values": bytes(n)}
    assert "values: 1048577 elements, over the limit of 1048576" in reason_of(pack(obj))
    # The delta's cells are the longest legal bin: one element more is refused unpacked.
    obj = wire_dict(DELTA) | {"cells": bytes(8 * n), "values": bytes(n)}
    assert "exceeds max_bin_len" in reason_of(pack(obj))


def test_total_size_limit() -> None:
    limit = max_message_bytes(Odometry)
    assert limit < max_message_bytes(GridSnapshot) <= SNAPSHOT_CHUNK_BYTES < max_message_bytes(GridDelta)
    assert max_message_bytes(GridDelta) == MAX_MESSAGE_BYTES
    # Checked before unpacking when the caller names the class...
    assert "over the limit" in reason_of(b"\x00" * (limit + 1), Odometry)
    # ... and once the schema is read otherwise: big unknown extras don't get through.
    odom = Odometry("r", 0, 0, "odom", 0.0, 0.0, 0.0, 0.0, 0.0)
    padded = pack(wire_dict(odom) | {"padding": bytes(limit)})
    with pytest.raises(DecodeError, match="over the limit") as info:
        decode(padded)
    assert info.value.schema == "himm.odometry"
    assert "over the limit" in reason_of(b"\x00" * (MAX_MESSAGE_BYTES + 1))


def test_decoded_arrays_are_read_only() -> None:
    scan = decode(encode(SCAN), SonarScan)
    with pytest.raises(ValueError):
        scan.range_m[0] = 2.0


# ---------------------------------------------------------------- encode rules


def test_encode_rejects_what_is_not_a_message() -> None:
    with pytest.raises(EncodeError, match="not a himm message"):
        encode({"schema": "himm.goal"})  # type: ignore[arg-type]
    with pytest.raises(EncodeError, match="not a himm message"):
        encode(Message())


def test_encode_revalidates_tampered_messages() -> None:
    goal = copy.copy(GOAL)
    object.__setattr__(goal, "x_m", math.nan)
    with pytest.raises(EncodeError, match="x_m: must be finite"):
        encode(goal)
    scan = copy.deepcopy(SCAN)
    scan.range_m.flags.writeable = True  # the message owns a private copy
    scan.range_m[0] = -1.0
    with pytest.raises(EncodeError, match="range_m"):
        encode(scan)
    assert issubclass(EncodeError, ValueError)


# ---------------------------------------------------------------- construction


def test_construction_validates_and_names_the_field() -> None:
    with pytest.raises(MessageError, match=r"^speed_mps: must be >= 0"):
        DriveCommand("r", 0, 0, -1.0, 0.0, "vfh")
    with pytest.raises(MessageError, match=r"^robot_id"):
        DriveCommand("r/1", 0, 0, 1.0, 0.0, "vfh")
    with pytest.raises(MessageError, match=r"^source: is not valid Unicode"):
        DriveCommand("r", 0, 0, 1.0, 0.0, "\ud800")
    with pytest.raises(MessageError, match=r"^cells: must have shape \(n, 2\)"):
        GridDelta("r", "m", 1, 0, "map", 0.1, [1, 2], [1, 2])
    with pytest.raises(MessageError, match=r"^cells: must be an array of int32"):
        GridDelta("r", "m", 1, 0, "map", 0.1, [[1.5, 2.0]], [1])
    with pytest.raises(MessageError, match=r"^cells: values must be in"):
        GridDelta("r", "m", 1, 0, "map", 0.1, np.array([[2**31, 0]]), [1])
    with pytest.raises(MessageError, match=r"^sensor: must be one-dimensional"):
        SonarScan("r", 0, 0, "map", [[1]], [1.0], [1], [0.0], [0.0], [0.0])
    with pytest.raises(MessageError, match=r"^sensor: must be an array"):
        SonarScan("r", 0, 0, "map", [True], [1.0], [1], [0.0], [0.0], [0.0])
    with pytest.raises(MessageError, match=r"^x_m: out of float64 range|^x_m: .* out of float64"):
        Goal("r", 0, "map", 10**400, 0.0, 1.0)
    with pytest.raises(MessageError, match=r"^counters: at most 64 entries"):
        ServiceStatus("r", "s", 0, "ok", "", {f"k{i}": i for i in range(65)})


def test_construction_normalises() -> None:
    odom = Odometry("r", np.uint64(5), np.int64(-5), np.str_("odom"), np.float32(0.5), 1, 0.0, 0.0, 0.0)
    assert type(odom.seq) is int and type(odom.stamp_ns) is int and type(odom.x_m) is float
    assert type(odom.frame_id) is str and odom.y_m == 1.0
    empty = GridDelta("r", "m", 1, 0, "map", 0.1, [], [])
    assert empty.cells.shape == (0, 2) and empty.cells.dtype == np.int32
    hist = PolarHistogram("r", 0, 0, "map", 0.1, np.array([0.1, 1.0]), 0.0, 0.0, 0.0, 0.0, False)
    assert hist.density.dtype == np.float32 and hist.density[0] == np.float32(0.1)
    with pytest.raises(MessageError, match="density: must be finite"):  # float32 overflow
        PolarHistogram("r", 0, 0, "map", 0.1, np.array([1e300]), 0.0, 0.0, 0.0, 0.0, False)


def test_arrays_are_private_and_read_only() -> None:
    ranges = np.array([1.0, 2.0])
    scan = SonarScan("r", 0, 0, "map", [0, 1], ranges, [0, 0], [0.0, 0.0], [0.0, 0.0], [0, 0])
    ranges[0] = 99.0
    assert scan.range_m[0] == 1.0
    assert not scan.range_m.flags.writeable and scan.range_m.flags.c_contiguous
    with pytest.raises(ValueError):
        scan.sensor[0] = 3


def test_equality_and_hashing() -> None:
    assert SCAN == copy.deepcopy(SCAN)
    assert SCAN != SCAN.__class__(**{**_fields(SCAN), "range_m": [1.5, 2.0]})
    assert GOAL != Odometry("carmel", 0, 0, "map", 5.0, -2.25, 0.0, 0.0, 0.0)
    assert DELTA != Odometry("carmel", 0, 0, "map", 5.0, -2.25, 0.0, 0.0, 0.0)  # other schema
    with pytest.raises(TypeError):
        hash(GOAL)


def test_counters_are_read_only_and_sorted() -> None:
    assert list(STATUS.counters) == ["a", "b"]
    with pytest.raises(TypeError):
        STATUS.counters["c"] = 3  # type: ignore[index]
    assert STATUS.counters == {"a": 1, "b": 2}


@pytest.mark.parametrize("msg", [SCAN, GOAL, DELTA, STATUS, STATE])
def test_pickle_and_copy(msg: Message) -> None:
    assert pickle.loads(pickle.dumps(msg)) == msg
    assert copy.deepcopy(msg) == msg


def _fields(msg: Message) -> dict[str, Any]:
    return {wf.name: getattr(msg, wf.name) for wf in wire_fields(type(msg))}


# ---------------------------------------------------------------- fuzzing


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=256))
def test_fuzz_random_bytes(data: bytes) -> None:
    decode_or_reject(data)


@settings(max_examples=300, deadline=None)
@given(structures)
def test_fuzz_random_structures(obj: Any) -> None:
    assert decode_or_reject(pack(obj)) is None


# Mostly keep a field: a message with several broken fields only ever shows the first.
NEAR_MISS_ACTIONS = ["keep"] * 30 + ["drop"] + ["random"] * 6 + ["bin"] * 3


@st.composite
def near_misses(draw: st.DrawFn) -> dict[str, Any]:
    """A valid message's map with some fields dropped or replaced by random values."""
    cls = draw(st.sampled_from(MESSAGE_TYPES))
    obj = wire_dict(draw(STRATEGIES[cls]))
    obj["v"] = draw(st.sampled_from([1] * 12 + [2, True, 1.0]))
    for wf in wire_fields(cls):
        choice = draw(st.sampled_from(NEAR_MISS_ACTIONS))
        if choice == "drop":
            del obj[wf.name]
        elif choice == "random":
            obj[wf.name] = draw(str_key_structures)
        elif choice == "bin" and wf.rule.kind == "array":
            obj[wf.name] = draw(st.binary(max_size=48))
    return obj


@settings(max_examples=300, deadline=None)
@given(near_misses())
def test_fuzz_near_misses(obj: dict[str, Any]) -> None:
    decode_or_reject(pack(obj))


MUTATIONS = [
    "delete",
    "random",
    "nan",
    "inf",
    "-inf",
    "negative",
    "uint64_max",
    "int64_min",
    "bool",
    "long_text",
    "huge_bin",
    "odd_bin",
    "as_list",
]


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=messages, data=st.data())
def test_fuzz_mutated_messages(msg: Message, data: st.DataObject) -> None:
    obj = wire_dict(msg)
    key = data.draw(st.sampled_from(sorted(obj)))
    mutation = data.draw(st.sampled_from(MUTATIONS))
    value = obj[key]
    if mutation == "delete":
        del obj[key]
    elif mutation == "random":
        obj[key] = data.draw(structures)
    elif mutation in ("nan", "inf", "-inf"):
        obj[key] = float(mutation)
    elif mutation == "negative":
        obj[key] = -1
    elif mutation == "uint64_max":
        obj[key] = UINT64_MAX
    elif mutation == "int64_min":
        obj[key] = INT64_MIN
    elif mutation == "bool":
        obj[key] = data.draw(st.booleans())
    elif mutation == "long_text":
        obj[key] = "\u00e9" * data.draw(st.integers(257, 2000))
    elif mutation == "huge_bin":
        obj[key] = bytes(data.draw(st.integers(1025, 200_000)))
    elif mutation == "odd_bin":
        obj[key] = (value if isinstance(value, bytes) else b"") + b"\x01"
    elif mutation == "as_list":
        obj[key] = list(value) if isinstance(value, bytes | str) else [value]
    result = decode_or_reject(pack(obj))
    if mutation in ("delete", "nan", "long_text", "as_list") or (
        mutation == "huge_bin" and type(msg) not in (GridDelta, GridSnapshot)
    ):
        # No field survives losing its key, a NaN, 257+ characters or a list; and
        # 1025+ bytes overflow every array of a scan or histogram, or any scalar field.
        assert result is None, (mutation, key)


@settings(max_examples=300, deadline=None)
@given(msg=messages, data=st.data())
def test_fuzz_mutated_bytes(msg: Message, data: st.DataObject) -> None:
    encoded = encode(msg)
    cut = data.draw(st.integers(0, len(encoded) - 1))
    assert decode_or_reject(encoded[:cut]) is None  # every proper prefix is incomplete
    position = data.draw(st.integers(0, len(encoded) - 1))
    flipped = bytearray(encoded)
    flipped[position] ^= data.draw(st.integers(1, 255))
    decode_or_reject(bytes(flipped))
    inserted = encoded[:position] + data.draw(st.binary(min_size=1, max_size=8)) + encoded[position:]
    decode_or_reject(inserted)
    decode_or_reject(encoded, data.draw(st.sampled_from(MESSAGE_TYPES)))
