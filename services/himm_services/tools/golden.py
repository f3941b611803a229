"""Golden vectors of the wire contract (``proto/golden/``), regenerated deterministically.

Each valid vector is a fixed example message written twice: ``<name>.msgpack``, its
exact encoding, and ``<name>.json``, its value in a language-neutral JSON form
(see :func:`to_json`). ``invalid/`` holds payloads every decoder must reject, with
``invalid/index.json`` saying why. A client in another language proves itself
against these files as described in ``proto/README.md``.

Regenerate with ``python -m himm_services.tools.golden [DIRECTORY]`` (default: the
repository's ``proto/golden``). The example values are literals, not computed with
libm functions, so the files come out byte-identical on every platform.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any, TypeVar

import msgpack
import numpy as np

from himm.wire.codec import SCHEMAS, encode
from himm.wire.messages import (
    INT64_MAX,
    INT64_MIN,
    MAX_COMMAND_AGE_S,
    MAX_COUNTER_KEY_CHARS,
    MAX_COUNTERS,
    MAX_TEXT_CHARS,
    SNAPSHOT_TILE_CELLS,
    UINT64_MAX,
    DriveCommand,
    Goal,
    GridDelta,
    GridSnapshot,
    Message,
    Odometry,
    PolarHistogram,
    RobotState,
    ServiceStatus,
    SimTruth,
    SonarScan,
    wire_fields,
)

M = TypeVar("M", bound=Message)

DEFAULT_DIRECTORY = Path(__file__).resolve().parents[3] / "proto" / "golden"  # <repo>/proto/golden
INVALID_SUBDIR = "invalid"

# ---------------------------------------------------------------- JSON form

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _json_float(x: float) -> float | str:
    """JSON has no inf/NaN: they are written as the strings "inf", "-inf", "nan"."""
    if math.isfinite(x):
        return x
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def _float_from_json(value: Any) -> Any:
    return _NON_FINITE.get(value, value) if isinstance(value, str) else value


def to_json(msg: Message) -> dict[str, Any]:
    """The JSON form of a message: ``{"schema": ..., "v": 1, <fields in wire order>}``.

    Packed arrays become ``{"dtype": "<f8", "values": [...]}`` (grid cells as the flat
    interleaved list ix0, iy0, ix1, iy1, ...); non-finite floats become the strings
    "inf", "-inf", "nan"; float32 values are written as the float64 of the same value.
    """
    obj: dict[str, Any] = {"schema": msg.SCHEMA, "v": msg.VERSION}
    for wf in wire_fields(type(msg)):
        value = getattr(msg, wf.name)
        if wf.rule.kind == "array":
            flat = value.reshape(-1).tolist()
            if value.dtype.kind == "f":
                flat = [_json_float(x) for x in flat]
            obj[wf.name] = {"dtype": wf.rule.dtype, "values": flat}
        elif wf.rule.kind == "counters":
            obj[wf.name] = dict(value)
        elif wf.rule.kind == "float":
            obj[wf.name] = _json_float(value)
        else:
            obj[wf.name] = value
    return obj


def from_json(obj: dict[str, Any]) -> Message:
    """The message whose JSON form (see :func:`to_json`) is ``obj``; ValueError if malformed."""
    if not isinstance(obj, dict):
        raise ValueError("JSON form of a message must be an object")
    cls = SCHEMAS.get(obj.get("schema"))  # type: ignore[arg-type]
    if cls is None:
        raise ValueError(f"unknown schema {obj.get('schema')!r}")
    if obj.get("v") != cls.VERSION:
        raise ValueError(f"unsupported version {obj.get('v')!r} of {cls.SCHEMA}")
    values: dict[str, Any] = {}
    for wf in wire_fields(cls):
        if wf.name not in obj:
            raise ValueError(f"{cls.SCHEMA}: missing field {wf.name!r}")
        value = obj[wf.name]
        if wf.rule.kind == "array":
            if not isinstance(value, dict) or value.get("dtype") != wf.rule.dtype:
                raise ValueError(f"{wf.name}: must be {{'dtype': {wf.rule.dtype!r}, 'values': [...]}}")
            dtype = np.dtype(wf.rule.dtype)
            items = value["values"]
            if dtype.kind == "f":
                items = [_float_from_json(x) for x in items]
            array = np.array(items, dtype=dtype.newbyteorder("="))
            values[wf.name] = array.reshape(-1, wf.rule.columns) if wf.rule.columns > 1 else array
        elif wf.rule.kind == "float":
            values[wf.name] = _float_from_json(value)
        else:
            values[wf.name] = value
    return cls(**values)


def json_text(obj: dict[str, Any]) -> str:
    """Deterministic, ASCII-only JSON text: one top-level field per line, values compact."""

    def dump(value: Any) -> str:
        return json.dumps(value, ensure_ascii=True, allow_nan=False, separators=(", ", ": "))

    lines = [f"  {dump(key)}: {dump(value)}" for key, value in obj.items()]
    return "{\n" + ",\n".join(lines) + "\n}\n"


# ---------------------------------------------------------------- examples

T0 = 1_700_000_000_000_000_000  # 2023-11-14T22:13:20Z [ns]
PI = 3.141592653589793
HALF_PI = 1.5707963267948966
SECTOR_5DEG = 0.08726646259971647  # 2 pi / 72 [rad]
TWO_PI = 6.283185307179586


def _histogram_density() -> np.ndarray:
    # A bump of obstacles around sector 18 (90 degrees), from integer arithmetic so the
    # float32 values are exact; one 0.1 shows how a non-dyadic float32 is written.
    density = np.array([max(0, 30 - 3 * abs(k - 18)) * 0.25 for k in range(72)], dtype=np.float32)
    density[40] = np.float32(0.1)
    return density


def _snapshot_states() -> np.ndarray:
    """Two tiles of the example snapshot chunk: the cells of the grid-delta example that
    fall in tiles (0, -1) and (-1, -1), state 1 + CV, every other cell unknown (0)."""
    states = np.zeros((2, SNAPSHOT_TILE_CELLS), dtype=np.uint8)
    states[0, 63 * 64 + 0] = 1 + 12  # cell (0, -1): lx 0, ly 63
    states[1, 63 * 64 + 63] = 1 + 1  # cell (-1, -1): lx 63, ly 63
    states[1, 0] = 1 + 0  # cell (-64, -64): known, CV 0
    return states


def examples() -> dict[str, Message]:
    """Vector name -> example message: a typical one per schema plus edge cases."""
    sonar = SonarScan(
        robot_id="carmel",
        seq=42,
        stamp_ns=T0,
        frame_id="map",
        sensor=np.array([0, 6, 12, 18, 1, 7], dtype=np.uint8),
        range_m=np.array([1.234, math.inf, 0.5, 2.0, 0.3125, math.inf]),
        t_ns=np.array([T0 + 6_666_667 * k for k in range(6)], dtype=np.int64),
        x_m=np.array([3.0, 3.0015, 3.003, 3.0045, 3.006, 3.0075]),
        y_m=np.array([-1.5, -1.5, -1.4995, -1.4995, -1.499, -1.499]),
        theta_rad=np.array([0.0, HALF_PI, PI, -HALF_PI, 0.2617993877991494, 1.832595714594046]),
    )
    empty = np.array([], dtype=np.float64)
    cells = np.array([[10, 4], [11, 4], [-3, 7], [0, -1], [-1, -1]], dtype=np.int32)
    cvs = np.array([3, 15, 0, 12, 1], dtype=np.uint8)
    return {
        "himm.sonar_scan_v1": sonar,
        "himm.sonar_scan_v1_empty": SonarScan(
            robot_id="carmel",
            seq=0,
            stamp_ns=0,
            frame_id="map",
            sensor=np.array([], dtype=np.uint8),
            range_m=empty,
            t_ns=np.array([], dtype=np.int64),
            x_m=empty,
            y_m=empty,
            theta_rad=empty,
        ),
        "himm.odometry_v1": Odometry(
            robot_id="carmel",
            seq=1000,
            stamp_ns=T0 + 25_000_000,
            frame_id="odom",
            x_m=3.25,
            y_m=-1.5,
            yaw_rad=0.7853981633974483,
            speed_mps=0.78,
            yaw_rate_radps=-0.1,
        ),
        "himm.odometry_v1_limits": Odometry(
            robot_id="R2_d2-" + "x" * 58,  # 64 characters: the longest id
            seq=UINT64_MAX,
            stamp_ns=INT64_MAX,
            frame_id="odom",
            x_m=-1.0e6,
            y_m=1.0e6,
            yaw_rad=-PI,
            speed_mps=0.0,
            yaw_rate_radps=0.0,
        ),
        "himm.grid_delta_v1": GridDelta(
            robot_id="carmel",
            map_id="carmel-20231114T221320Z",
            seq=17,
            stamp_ns=T0 + 160_000_000,
            frame_id="map",
            cell_size_m=0.1,
            cells=cells,
            values=cvs,
        ),
        "himm.grid_delta_v1_extremes": GridDelta(
            robot_id="carmel",
            map_id="m",
            seq=UINT64_MAX,
            stamp_ns=INT64_MIN,
            frame_id="map",
            cell_size_m=0.001,
            cells=np.array([[-(2**31), 2**31 - 1], [2**31 - 1, -(2**31)], [0, 0]], dtype=np.int32),
            values=np.array([0, 255, 128], dtype=np.uint8),
        ),
        "himm.grid_delta_v1_empty": GridDelta(
            robot_id="carmel",
            map_id="carmel-20231114T221320Z",
            seq=18,
            stamp_ns=T0 + 320_000_000,
            frame_id="map",
            cell_size_m=0.1,
            cells=np.zeros((0, 2), dtype=np.int32),
            values=np.array([], dtype=np.uint8),
        ),
        "himm.grid_snapshot_v2": GridSnapshot(
            robot_id="carmel",
            map_id="carmel-20231114T221320Z",
            seq=17,
            stamp_ns=T0 + 160_000_000,
            frame_id="map",
            cell_size_m=0.1,
            snapshot_id=3,
            chunk=1,
            chunks=2,
            total_tiles=3,
            first_tile=1,
            tiles=np.array([[0, -1], [-1, -1]], dtype=np.int32),
            states=_snapshot_states(),
        ),
        "himm.grid_snapshot_v2_empty": GridSnapshot(
            robot_id="carmel",
            map_id="carmel-20231114T221320Z",
            seq=0,
            stamp_ns=T0,
            frame_id="map",
            cell_size_m=0.1,
            snapshot_id=1,
            chunk=0,
            chunks=1,
            total_tiles=0,
            first_tile=0,
            tiles=np.zeros((0, 2), dtype=np.int32),
            states=np.zeros((0, SNAPSHOT_TILE_CELLS), dtype=np.uint8),
        ),
        "himm.vfh_histogram_v1": PolarHistogram(
            robot_id="carmel",
            seq=7,
            stamp_ns=T0 + 100_000_000,
            frame_id="map",
            sector_rad=SECTOR_5DEG,
            density=_histogram_density(),
            threshold=12.5,
            target_rad=0.0,
            steer_rad=0.6108652381980153,
            speed_mps=0.5,
            blocked=False,
        ),
        "himm.vfh_histogram_v1_blocked": PolarHistogram(
            robot_id="carmel",
            seq=8,
            stamp_ns=T0 + 200_000_000,
            frame_id="map",
            sector_rad=TWO_PI,
            density=np.array([40.0], dtype=np.float32),
            threshold=10.0,
            target_rad=HALF_PI,
            steer_rad=HALF_PI,
            speed_mps=0.0,
            blocked=True,
        ),
        "himm.drive_cmd_v1": DriveCommand(
            robot_id="carmel",
            seq=7,
            stamp_ns=T0 + 100_500_000,
            speed_mps=0.5,
            heading_rad=0.6108652381980153,
            source="vfh",
        ),
        "himm.drive_cmd_v1_stop": DriveCommand(
            robot_id="carmel",
            seq=8,
            stamp_ns=T0 + 200_500_000,
            speed_mps=0.0,
            heading_rad=-PI,
            source="",
        ),
        "himm.sim_truth_v1": SimTruth(
            robot_id="carmel",
            seq=310,
            stamp_ns=T0,
            sim_time_s=6.2,
            frame_id="map",
            x_m=3.0,
            y_m=4.25,
            yaw_rad=1.5,
            speed_mps=0.75,
            collided=False,
            collision_what="",
            collision_stamp_ns=0,
            collision_x_m=0.0,
            collision_y_m=0.0,
        ),
        "himm.sim_truth_v1_collided": SimTruth(
            robot_id="carmel",
            seq=311,
            stamp_ns=T0 + 20_000_000,
            sim_time_s=6.22,
            frame_id="map",
            x_m=2.875,
            y_m=4.375,
            yaw_rad=1.5,
            speed_mps=0.0,
            collided=True,
            collision_what="person",
            collision_stamp_ns=T0 + 12_500_000,
            collision_x_m=2.875,
            collision_y_m=4.375,
        ),
        "himm.robot_state_v1": RobotState(
            robot_id="carmel",
            seq=42,
            stamp_ns=T0 + 200_000_000,
            frame_id="odom",
            x_m=3.0,
            y_m=4.25,
            yaw_rad=1.5,
            speed_mps=0.5,
            command_source="vfh+",
            command_seq=1234,
            command_speed_mps=0.625,
            command_age_s=0.0625,
            watchdog_stopped=False,
            collided=False,
            collision_what="",
        ),
        "himm.robot_state_v1_stopped": RobotState(
            robot_id="carmel",
            seq=43,
            stamp_ns=T0 + 400_000_000,
            frame_id="odom",
            x_m=2.875,
            y_m=4.375,
            yaw_rad=-1.5,
            speed_mps=0.0,
            command_source="",
            command_seq=0,
            command_speed_mps=0.0,
            command_age_s=MAX_COMMAND_AGE_S,  # no command yet: the cap
            watchdog_stopped=True,
            collided=True,
            collision_what="person",
        ),
        "himm.goal_v1": Goal(
            robot_id="carmel",
            stamp_ns=T0,
            frame_id="map",
            x_m=5.0,
            y_m=-2.25,
            tolerance_m=0.3,
        ),
        "himm.status_v1": ServiceStatus(
            robot_id="carmel",
            service="mapper",
            stamp_ns=T0 + 1_000_000_000,
            state="ok",
            detail="mapping at 6.25 Hz \u2014 0 rejects",  # an em dash: non-ASCII UTF-8
            counters={
                "readings_applied": 987_654,
                "readings_rejected": 0,
                "deltas_published": 1234,
            },
        ),
        "himm.status_v1_fleet": ServiceStatus(
            robot_id="*",
            service="vfh-planner",
            stamp_ns=T0,
            state="starting",
            detail="",
            counters={},
        ),
        "himm.status_v1_max": ServiceStatus(
            robot_id="carmel",
            service="a" * 32,
            stamp_ns=T0,
            state="degraded",
            detail="\u00e9" * MAX_TEXT_CHARS,  # 256 characters, 512 UTF-8 bytes
            counters={
                f"c{k:02d}".ljust(MAX_COUNTER_KEY_CHARS, "_"): (UINT64_MAX if k == 0 else k)
                for k in range(MAX_COUNTERS)
            },
        ),
    }


# ---------------------------------------------------------------- invalid payloads

_DROP = object()


def _mutated(msg: Message, **changes: Any) -> bytes:
    """The encoding of ``msg`` with some map entries replaced (or dropped with _DROP)."""
    obj = msgpack.unpackb(encode(msg), raw=False)
    for key, value in changes.items():
        if value is _DROP:
            del obj[key]
        else:
            obj[key] = value
    return msgpack.packb(obj, use_bin_type=True)


def _f8(*values: float) -> bytes:
    return np.array(values, dtype="<f8").tobytes()


def _example(ex: dict[str, Message], name: str, cls: type[M]) -> M:
    msg = ex[name]
    assert isinstance(msg, cls)
    return msg


def invalid_examples() -> dict[str, tuple[bytes, dict[str, Any]]]:
    """Name -> (payload, description) of payloads every decoder must (or should) reject.

    The description has "schema" (the schema the payload claims, or None), "field"
    (the field at fault, or None), "level" ("must" or "should") and "why".
    """
    ex = examples()
    sonar = _example(ex, "himm.sonar_scan_v1", SonarScan)
    odom = _example(ex, "himm.odometry_v1", Odometry)
    goal = _example(ex, "himm.goal_v1", Goal)
    delta = _example(ex, "himm.grid_delta_v1", GridDelta)
    chunk = _example(ex, "himm.grid_snapshot_v2", GridSnapshot)
    hist = _example(ex, "himm.vfh_histogram_v1", PolarHistogram)
    drive = _example(ex, "himm.drive_cmd_v1", DriveCommand)
    status = _example(ex, "himm.status_v1", ServiceStatus)
    state = _example(ex, "himm.robot_state_v1", RobotState)
    n = len(sonar.range_m)

    def scan_with(count: int) -> bytes:
        return _mutated(
            sonar,
            sensor=bytes(count),
            range_m=_f8(*[1.0] * count),
            t_ns=np.zeros(count, dtype="<i8").tobytes(),
            x_m=_f8(*[0.0] * count),
            y_m=_f8(*[0.0] * count),
            theta_rad=_f8(*[0.0] * count),
        )

    def histogram_with(count: int) -> bytes:
        return _mutated(hist, density=np.zeros(count, dtype="<f4").tobytes())

    goal_bytes = encode(goal)
    cases: list[tuple[str, bytes, str | None, str | None, str]] = [
        ("not_msgpack", b"\xc1", None, None, "0xc1 is never used in msgpack"),
        ("empty", b"", None, None, "no bytes at all"),
        ("truncated", encode(odom)[:-1], None, None, "last byte missing"),
        ("trailing_bytes", goal_bytes + b"\xc0", None, None, "a nil after the message"),
        ("top_level_array", msgpack.packb(["himm.goal", 1]), None, None, "top level must be a map"),
        ("missing_schema", _mutated(goal, schema=_DROP), None, "schema", "no schema key"),
        (
            "unknown_schema",
            _mutated(goal, schema="himm.teleport"),
            None,
            "schema",
            "no such schema",
        ),
        ("schema_not_string", _mutated(goal, schema=7), None, "schema", "schema must be a str"),
        ("unsupported_version", _mutated(odom, v=2), "himm.odometry", "v", "only version 1 exists"),
        ("missing_version", _mutated(odom, v=_DROP), "himm.odometry", "v", "no v key"),
        ("missing_field", _mutated(odom, yaw_rad=_DROP), "himm.odometry", "yaw_rad", "required"),
        ("bool_as_int", _mutated(odom, seq=True), "himm.odometry", "seq", "bool is not an int"),
        ("float_as_int", _mutated(drive, seq=7.0), "himm.drive_cmd", "seq", "7.0 is not an int"),
        ("string_as_float", _mutated(goal, x_m="5.0"), "himm.goal", "x_m", "str is not a number"),
        ("nil_as_float", _mutated(goal, x_m=None), "himm.goal", "x_m", "nil is not a number"),
        ("nan_float", _mutated(odom, x_m=math.nan), "himm.odometry", "x_m", "must be finite"),
        ("inf_float", _mutated(goal, y_m=math.inf), "himm.goal", "y_m", "must be finite"),
        ("negative_speed", _mutated(drive, speed_mps=-0.5), "himm.drive_cmd", "speed_mps", ">= 0"),
        ("negative_seq", _mutated(odom, seq=-1), "himm.odometry", "seq", "uint64"),
        ("stamp_over_int64", _mutated(odom, stamp_ns=2**63), "himm.odometry", "stamp_ns", "int64"),
        ("robot_id_slash", _mutated(goal, robot_id="carmel/1"), "himm.goal", "robot_id", "bad id"),
        ("robot_id_wildcard", _mutated(goal, robot_id="*"), "himm.goal", "robot_id", "only status"),
        ("robot_id_empty", _mutated(goal, robot_id=""), "himm.goal", "robot_id", "1..64 chars"),
        ("robot_id_as_bin", _mutated(goal, robot_id=b"carmel"), "himm.goal", "robot_id", "bin"),
        (
            "invalid_utf8",
            goal_bytes.replace(b"\xa6carmel", b"\xa6carm\xff\xfe", 1),
            None,
            None,
            "a str that is not UTF-8",
        ),
        ("frame_id_empty", _mutated(goal, frame_id=""), "himm.goal", "frame_id", "1..256 chars"),
        ("text_too_long", _mutated(drive, source="x" * 257), "himm.drive_cmd", "source", "256"),
        ("zero_tolerance", _mutated(goal, tolerance_m=0.0), "himm.goal", "tolerance_m", "> 0"),
        ("delta_seq_zero", _mutated(delta, seq=0), "himm.grid_delta", "seq", "deltas start at 1"),
        ("delta_bad_map_id", _mutated(delta, map_id="map 1"), "himm.grid_delta", "map_id", "space"),
        (
            "delta_zero_cell",
            _mutated(delta, cell_size_m=0),
            "himm.grid_delta",
            "cell_size_m",
            "> 0",
        ),
        (
            "delta_ragged_cells",
            _mutated(delta, cells=bytes(12)),
            "himm.grid_delta",
            "cells",
            "12 bytes is 1.5 (ix, iy) pairs",
        ),
        (
            "delta_count_mismatch",
            _mutated(delta, values=bytes(len(delta.values) - 1)),
            "himm.grid_delta",
            "values",
            "one value fewer than cells",
        ),
        (
            "delta_cells_as_array",
            _mutated(delta, cells=delta.cells.reshape(-1).tolist()),
            "himm.grid_delta",
            "cells",
            "packed arrays must be bin, not msgpack arrays",
        ),
        (
            "snapshot_version_1",
            _mutated(chunk, v=1),
            "himm.grid_snapshot",
            "v",
            "version 1 (one message of cell lists) is replaced by chunked version 2",
        ),
        (
            "snapshot_chunk_out_of_range",
            _mutated(chunk, chunk=2),
            "himm.grid_snapshot",
            "chunk",
            "chunk must be below chunks",
        ),
        (
            "snapshot_tiles_beyond_total",
            _mutated(chunk, first_tile=2),
            "himm.grid_snapshot",
            "tiles",
            "first_tile + n must not exceed total_tiles",
        ),
        (
            "snapshot_state_over_16",
            _mutated(chunk, states=bytes([17]) + chunk.states.tobytes()[1:]),
            "himm.grid_snapshot",
            "states",
            "a state is 0 (unknown) or 1 + CV, at most 16",
        ),
        (
            "snapshot_ragged_states",
            _mutated(chunk, states=chunk.states.tobytes()[:-1]),
            "himm.grid_snapshot",
            "states",
            "not a whole number of 4096-cell tiles",
        ),
        (
            "snapshot_too_many_tiles",
            _mutated(
                chunk,
                total_tiles=300,
                chunks=2,
                first_tile=0,
                tiles=bytes(8 * 225),
                states=bytes(4096 * 225),
            ),
            "himm.grid_snapshot",
            "tiles",
            "at most 224 tiles per chunk (< 1 MiB)",
        ),
        (
            "scan_nan_range",
            _mutated(sonar, range_m=_f8(math.nan, *[1.0] * (n - 1))),
            "himm.sonar_scan",
            "range_m",
            "NaN",
        ),
        (
            "scan_negative_range",
            _mutated(sonar, range_m=_f8(-0.5, *[1.0] * (n - 1))),
            "himm.sonar_scan",
            "range_m",
            ">= 0",
        ),
        (
            "scan_minus_inf_range",
            _mutated(sonar, range_m=_f8(-math.inf, *[1.0] * (n - 1))),
            "himm.sonar_scan",
            "range_m",
            "only +inf",
        ),
        (
            "scan_inf_position",
            _mutated(sonar, x_m=_f8(math.inf, *[1.0] * (n - 1))),
            "himm.sonar_scan",
            "x_m",
            "must be finite",
        ),
        (
            "scan_length_mismatch",
            _mutated(sonar, y_m=_f8(*[1.0] * (n - 1))),
            "himm.sonar_scan",
            "y_m",
            "5 y_m for 6 readings",
        ),
        ("scan_too_many", scan_with(1025), "himm.sonar_scan", None, "at most 1024 readings"),
        ("histogram_empty", histogram_with(0), "himm.vfh_histogram", "density", "at least 1"),
        ("histogram_too_many", histogram_with(721), "himm.vfh_histogram", "density", "at most 720"),
        (
            "histogram_negative",
            _mutated(hist, density=np.full(72, -1.0, dtype="<f4").tobytes()),
            "himm.vfh_histogram",
            "density",
            ">= 0",
        ),
        (
            "histogram_int_as_bool",
            _mutated(hist, blocked=0),
            "himm.vfh_histogram",
            "blocked",
            "bool",
        ),
        (
            "state_inf_command_age",
            _mutated(state, command_age_s=math.inf),
            "himm.robot_state",
            "command_age_s",
            "finite: no command yet is sent as the cap, 3600",
        ),
        (
            "state_command_age_over_cap",
            _mutated(state, command_age_s=MAX_COMMAND_AGE_S * 2),
            "himm.robot_state",
            "command_age_s",
            "at most 3600 s",
        ),
        (
            "state_negative_command_age",
            _mutated(state, command_age_s=-0.5),
            "himm.robot_state",
            "command_age_s",
            ">= 0",
        ),
        (
            "state_int_as_bool",
            _mutated(state, watchdog_stopped=1),
            "himm.robot_state",
            "watchdog_stopped",
            "bool",
        ),
        (
            "state_source_too_long",
            _mutated(state, command_source="x" * 257),
            "himm.robot_state",
            "command_source",
            "256",
        ),
        ("status_unknown_state", _mutated(status, state="fine"), "himm.status", "state", "enum"),
        ("status_bad_service", _mutated(status, service="Mapper"), "himm.status", "service", "a-z"),
        (
            "status_negative_counter",
            _mutated(status, counters={"x": -1}),
            "himm.status",
            "counters",
            "counters are >= 0",
        ),
        (
            "status_float_counter",
            _mutated(status, counters={"x": 1.5}),
            "himm.status",
            "counters",
            "counters are integers",
        ),
        (
            "status_too_many_counters",
            _mutated(status, counters={f"c{k}": k for k in range(MAX_COUNTERS + 1)}),
            "himm.status",
            None,  # the Python decoder stops it at the map-length limit, before the field
            "at most 64 counters",
        ),
        (
            "non_string_key",
            msgpack.packb({**msgpack.unpackb(goal_bytes), 1: 2}),
            None,
            None,
            "map keys must be str",
        ),
    ]
    result: dict[str, tuple[bytes, dict[str, Any]]] = {
        name: (data, {"schema": schema, "field": field_name, "level": "must", "why": why})
        for name, data, schema, field_name, why in cases
    }
    # x_m twice, either one valid: many msgpack libraries keep the last and accept it,
    # hence only a "should". (The goal is a fixmap: its first byte is 0x80 + entries.)
    assert 0x80 <= goal_bytes[0] < 0x8F
    duplicate = bytes([goal_bytes[0] + 1]) + goal_bytes[1:] + msgpack.packb("x_m") + msgpack.packb(6.0)
    result["duplicate_key"] = (
        duplicate,
        {"schema": "himm.goal", "field": "x_m", "level": "should", "why": "the same key twice"},
    )
    return result


# ---------------------------------------------------------------- writer


def write_golden(directory: str | Path) -> list[Path]:
    """Write every golden vector into ``directory`` (created if needed); returns the paths.

    Valid vectors go to ``<name>.msgpack`` / ``<name>.json``; invalid payloads to
    ``invalid/<name>.msgpack`` with ``invalid/index.json``. Output is deterministic.
    """
    root = Path(directory)
    (root / INVALID_SUBDIR).mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def write(path: Path, data: bytes) -> None:
        path.write_bytes(data)
        written.append(path)

    for name, msg in examples().items():
        write(root / f"{name}.msgpack", encode(msg))
        write(root / f"{name}.json", json_text(to_json(msg)).encode("ascii"))
    index: dict[str, Any] = {}
    for name, (data, description) in invalid_examples().items():
        write(root / INVALID_SUBDIR / f"{name}.msgpack", data)
        index[f"{name}.msgpack"] = description
    write(root / INVALID_SUBDIR / "index.json", json_text(index).encode("ascii"))
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m himm_services.tools.golden", description="Regenerate the golden vectors."
    )
    parser.add_argument("directory", nargs="?", type=Path, default=DEFAULT_DIRECTORY)
    args = parser.parse_args(argv)
    paths = write_golden(args.directory)
    print(f"wrote {len(paths)} files to {args.directory}")
    return 0


if __name__ == "__main__":
    sys.exit(main())


__all__: list[str] = [
    "examples",
    "from_json",
    "invalid_examples",
    "json_text",
    "main",
    "to_json",
    "write_golden",
]
