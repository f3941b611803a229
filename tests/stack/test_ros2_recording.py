"""``himm record --format ros2`` of a real running stack is a ROS 2 bag the ROS tools' readers
decode: the ``mcap`` reader with ``mcap-ros2-support``'s decoder, and, independently,
rosbags' CDR deserializer built from the definitions in the file and its rosbag2 reader. Its maps are the grid
the himm recording of the same run shows, cell for cell; odometry and ``/tf`` are in the
robot's frames; every reading is a Range in its sonar's frame."""

from __future__ import annotations

import math
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from stack_support import CORE_SERVICES, client_settings, stack_config

from himm.export.ros import quaternion_yaw
from himm.mapping.certainty import CV_MAX, PERMANENT_CV
from himm.mapping.replica import GridReplica
from himm.mapping.snapshots import SnapshotAssembler
from himm.wire import codec, keys
from himm.wire.messages import GridDelta, GridSnapshot
from himm_services.runtime.bus import Bus, Inbound, Inbox
from himm_services.tools.recorder import Ros2Options, read_recording, record
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow
N_SONARS = 24


def test_a_ros2_recording_of_a_running_stack_decodes_with_the_ros_readers(tmp_path: Path) -> None:
    run = stack_config(tmp_path / "run", course="pole")
    supervisor = Supervisor(run, services=CORE_SERVICES, log_dir=tmp_path)
    supervisor.start()
    ros_path, himm_path = tmp_path / "ros2.mcap", tmp_path / "himm.mcap"
    try:
        with (
            Bus(client_settings(run), "recorder") as bus,
            Bus(client_settings(run), "recorder") as himm_bus,
        ):
            # Start once the robot drives and its sonars fire (cold numba caches make a first start slow).
            for key, topic in (
                (keys.drive_cmd_key("r1"), "drive_cmd"),
                (keys.sonar_scan_key("r1"), "sonar_scan"),
            ):
                inbox: Inbox[Inbound] = Inbox()
                bus.subscribe(key, topic, inbox)
                assert inbox.take(timeout=90) is not None, f"no {topic} from the stack"
            # The same run recorded as himm samples, from before the ROS 2 recording to after it.
            himm_done = threading.Event()
            himm: dict[str, Any] = {}
            thread = threading.Thread(
                target=lambda: himm.update(summary=record(himm_bus, himm_path, "r1", 60.0, himm_done.is_set))
            )
            thread.start()
            try:
                summary = record(bus, ros_path, "r1", duration_s=5.0, ros2=Ros2Options("jazzy"))
            finally:
                himm_done.set()
                thread.join(30)
    finally:
        supervisor.stop()
    assert himm["summary"].messages["grid_snapshot"] == 1
    assert summary.messages["/r1/odom"] >= 20 and summary.messages["/r1/sonar"] >= 20, summary.as_dict()
    assert summary.messages["/r1/map"] >= 2 and summary.messages["/tf_static"] == 1

    with ros_path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2"
        assert {m.name: m.metadata for m in reader.iter_metadata()}["rosbag2"] == {"ROS_DISTRO": "jazzy"}
        schemas = reader.get_summary().schemas
        decoded = [(c.topic, m, d) for _, c, m, d in reader.iter_decoded_messages(log_time_order=True)]
        raw = [
            (c.topic, schemas[c.schema_id], m.data) for _, c, m in reader.iter_messages(log_time_order=True)
        ]
    topics = {topic for topic, _, _ in decoded}
    assert topics == {"/r1/map", "/r1/map_live", "/r1/odom", "/tf", "/tf_static", "/r1/sonar"}
    by_topic: dict[str, list[Any]] = {t: [d for topic, _, d in decoded if topic == t] for t in topics}

    # Odometry and /tf in the robot's frames, poses finite.
    for odom in by_topic["/r1/odom"]:
        assert odom.header.frame_id == "r1/odom" and odom.child_frame_id == "r1/base_link"
        p, q = odom.pose.pose.position, odom.pose.pose.orientation
        assert all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
        assert abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1.0) < 1e-9
    for tf in by_topic["/tf"]:
        chain = {(t.header.frame_id, t.child_frame_id): t for t in tf.transforms}
        assert set(chain) == {("r1/map", "r1/odom"), ("r1/odom", "r1/base_link")}
    last_odom, last_tf = by_topic["/r1/odom"][-1], by_topic["/tf"][-1]
    base = {t.child_frame_id: t for t in last_tf.transforms}["r1/base_link"]
    assert base.transform.translation.x == last_odom.pose.pose.position.x
    (static,) = by_topic["/tf_static"]
    assert {(t.header.frame_id, t.child_frame_id) for t in static.transforms} == {
        ("r1/base_link", f"r1/sonar_{k}") for k in range(N_SONARS)
    }

    # Every reading a Range in its sensor's frame, with the Jazzy layout's variance.
    frames = {r.header.frame_id for r in by_topic["/r1/sonar"]}
    assert frames <= {f"r1/sonar_{k}" for k in range(N_SONARS)} and len(frames) > 1
    for reading in by_topic["/r1/sonar"]:
        assert reading.radiation_type == 0 and reading.variance == 0.0
        assert reading.min_range <= reading.range <= reading.max_range or math.isinf(reading.range)

    # The maps are the himm recording's grid at the same delta, cell for cell.
    compared, why = _compare_maps(by_topic["/r1/map"], by_topic["/r1/map_live"], himm_path)
    assert compared >= 1, f"no map to compare: {why}; ros2 skipped {dict(summary.skipped)}"

    # A second, independent reader: rosbags, its types built from the file's own definitions.
    store = get_typestore(Stores.EMPTY)
    for schema in {s.id: s for _, s, _ in raw}.values():
        assert schema.encoding == "ros2msg"
        store.register(get_types_from_msg(schema.data.decode(), schema.name))
    assert len(raw) == len(decoded)
    for (topic, schema, data), (_, _, ours) in zip(raw, decoded, strict=True):
        theirs = store.deserialize_cdr(data, schema.name)
        if topic == "/r1/odom":
            assert theirs.pose.pose.position.x == ours.pose.pose.position.x
            assert theirs.header.frame_id == ours.header.frame_id
        elif topic == "/r1/map":
            assert theirs.info.width == ours.info.width and list(theirs.data) == list(ours.data)
        elif topic == "/r1/sonar":
            assert theirs.header.frame_id == ours.header.frame_id and theirs.range == ours.range

    # rosbags' rosbag2 reader opens the file as a bag: topics, types, the latched QoS.
    with AnyReader([ros_path]) as bag:
        connections = {c.topic: c for c in bag.connections}
        assert {t: c.msgtype for t, c in connections.items()} == {
            t: s.name for t, s, _ in raw
        } and bag.message_count == len(raw)
        for topic in ("/r1/map", "/tf_static"):
            (offered,) = connections[topic].ext.offered_qos_profiles
            assert offered.durability.name == "TRANSIENT_LOCAL" and offered.depth == 1
        assert sum(1 for _ in bag.messages()) == len(raw)


def _compare_maps(maps: list[Any], lives: list[Any], himm_path: Path) -> tuple[int, str]:
    """How many of the ROS 2 maps equal the himm recording's replica at their delta (all must
    that it can rebuild: those after its snapshot, up to a delta it lost, if any), and
    what the replica went through."""
    with himm_path.open("rb") as stream:
        samples = read_recording(stream, ["grid_snapshot", "grid_delta"])
    stamps = {
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec: (m, live)
        for m, live in zip(maps, lives, strict=True)
    }
    assert len(stamps) == len(maps), "two maps of the same instant"
    replica, assembler = GridReplica("r1"), SnapshotAssembler("r1")
    compared = 0
    for sample in samples:
        if sample.topic == "grid_snapshot":
            whole = assembler.add(codec.decode(sample.payload, GridSnapshot), 0.0)
            if whole is not None:
                replica.on_snapshot(whole)
        else:
            replica.on_delta(codec.decode(sample.payload, GridDelta))
        if replica.needs_snapshot or replica.last_stamp_ns not in stamps:
            continue
        grid, live = stamps.pop(replica.last_stamp_ns)
        assert replica.grid is not None
        cells, values = replica.grid.known_cells()
        _check_map(grid, cells, values, live=False)
        _check_map(live, cells, values, live=True)
        compared += 1
    why = (
        f"himm replica {replica.state.name} at seq {replica.seq}, {replica.counters}; {len(stamps)} unmatched"
    )
    return compared, why


def _check_map(grid: Any, cells: np.ndarray, values: np.ndarray, live: bool) -> None:
    info = grid.info
    assert grid.header.frame_id == "r1/map" and abs(info.resolution - 0.1) < 1e-6
    assert (
        quaternion_yaw(
            info.origin.orientation.x,
            info.origin.orientation.y,
            info.origin.orientation.z,
            info.origin.orientation.w,
        )
        == 0.0
    )
    ix0 = round(info.origin.position.x / info.resolution)
    iy0 = round(info.origin.position.y / info.resolution)
    data = np.asarray(grid.data, dtype=np.int8).reshape(info.height, info.width)
    expected = np.full_like(data, -1)
    cols, rows = cells[:, 0] - ix0, cells[:, 1] - iy0
    assert cols.min() >= 0 and rows.min() >= 0 and cols.max() < info.width and rows.max() < info.height
    if live:
        expected[rows, cols] = np.rint(values.astype(float) * 100.0 / CV_MAX).astype(np.int8)
    else:
        expected[rows, cols] = np.where(values >= PERMANENT_CV, 100, 0)
    assert np.array_equal(data, expected), f"{np.count_nonzero(data != expected)} cells differ"
