"""``himm record --format ros2`` on real zenoh sessions: the samples become the ROS 2 bridge's
messages in a ROS 2 bag (map from the snapshot a mapper answers and the deltas after it,
odometry and /tf, a Range per reading, /tf_static once); what is not a message of the
robot its key names is skipped and counted; ``himm replay`` refuses a ROS 2 bag."""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from archive_support import wait_for
from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import snapshot_chunks, snapshot_of
from himm.wire import codec, keys
from himm.wire.messages import DriveCommand, GridDelta, Odometry, SonarScan
from himm_services.ros2.bag import Ros2McapWriter
from himm_services.ros2.recording import Ros2Recording
from himm_services.runtime.bus import Bus, Inbound, Inbox
from himm_services.runtime.follow import GridFollower
from himm_services.runtime.settings import HimmSettings
from himm_services.tools.recorder import RecordingError, Ros2Options, read_recording, record

T0 = 1_700_000_000_000_000_000


@pytest.fixture
def buses(zenoh_port: int):
    """A listening peer (the router's part) and three clients: publisher, recorder, listener."""
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    client = HimmSettings(zenoh_mode="client", zenoh_connect=[endpoint])
    with (
        Bus(HimmSettings(zenoh_mode="peer", zenoh_listen=[endpoint], zenoh_insecure=True), "router"),
        Bus(client, "mapper") as source,
        Bus(client, "recorder") as recorder,
        Bus(client, "monitor") as listener,
    ):
        yield source, recorder, listener


def traffic() -> list[tuple[str, bytes]]:
    odom = [Odometry("r1", k, T0 + k, "odom", 0.1 * k, 0.0, 0.2 * k, 0.3, 0.0) for k in range(3)]
    scan = SonarScan("r1", 1, T0, "map", [0, 5], [1.5, math.inf], [T0 + 10, T0 + 20], [0, 0], [0, 0], [0, 1])
    delta = GridDelta("r1", "m1", 1, T0 + 99, "map", 0.1, [[2, 1], [0, 0]], [13, 3])
    return [
        *((keys.odom_key("r1"), codec.encode(o)) for o in odom),
        (keys.sonar_scan_key("r1"), codec.encode(scan)),
        (keys.grid_delta_key("r1"), codec.encode(delta)),
        (keys.odom_key("r1"), b"\xc1 not msgpack"),
        (keys.odom_key("r1"), codec.encode(Odometry("r2", 9, T0, "odom", 0, 0, 0, 0, 0))),  # not its key's
        (keys.drive_cmd_key("r1"), codec.encode(DriveCommand("r1", 1, T0, 0.2, 0.0, "vfh"))),
    ]


def test_a_ros2_recording_holds_the_bridges_messages(buses, tmp_path: Path) -> None:
    source, recorder, listener = buses
    grid = HistogramGrid.from_cells([[0, 0], [1, 0]], [15, 0])
    [chunk] = snapshot_chunks(snapshot_of(grid, "r1", "m1", 0, T0), snapshot_id=1)
    snapshot = codec.encode(chunk)
    answered: list[str] = []

    def answer(query) -> None:  # the mapper's part: its snapshot
        query.reply(keys.grid_snapshot_key("r1"), snapshot)
        answered.append(str(query.key_expr))

    queryable = source.session.declare_queryable(keys.grid_snapshot_key("r1"), answer)
    path = tmp_path / "ros2.mcap"
    done = threading.Event()
    result = {}
    thread = threading.Thread(
        target=lambda: result.update(summary=record(recorder, path, "r1", 30.0, done.is_set, Ros2Options()))
    )
    heard: Inbox[Inbound] = Inbox()
    for topic in ("odometry", "sonar_scan", "grid_delta", "drive_cmd"):
        listener.subscribe(keys.TOPICS[topic].template.format(robot="r1"), topic, heard)
    thread.start()
    sent = traffic()
    publishers = {key: source.session.declare_publisher(key) for key, _ in sent}
    assert wait_for(lambda: all(p.matching_status.matching for p in publishers.values()), 10)
    assert wait_for(
        lambda: answered, 10
    )  # the recorder has asked for the snapshot (and has it before the deltas)
    for key, data in sent:
        publishers[key].put(data)
    # The listener hears everything, then a fence sent after it: the router has passed all of
    # it on to the recorder's session too.
    assert wait_for(lambda: len(heard) == len(sent), 10)
    publishers[keys.odom_key("r1")].put(sent[-2][1])  # the fence: skipped like its twin
    assert wait_for(lambda: len(heard) == len(sent) + 1, 10)
    done.set()
    thread.join(20)
    queryable.undeclare()
    summary = result["summary"]
    assert set(summary.messages) == {
        "/r1/odom",
        "/tf",
        "/r1/sonar",
        "/tf_static",
        "/r1/map",
        "/r1/map_live",
    }, summary.as_dict()
    assert summary.messages["/r1/odom"] == 3 and summary.messages["/tf"] == 3
    assert summary.messages["/r1/sonar"] == 2 and summary.messages["/tf_static"] == 1
    assert summary.skipped == {"malformed": 1, "robot_not_its_key": 2}  # drive commands not subscribed

    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded: dict[str, list] = {}
        for _, channel, _, ros in reader.iter_decoded_messages(log_time_order=True):
            decoded.setdefault(channel.topic, []).append(ros)
    assert [o.pose.pose.position.x for o in decoded["/r1/odom"]] == [0.0, 0.1, 0.2]
    near, far = decoded["/r1/sonar"]
    assert (near.header.frame_id, near.range, far.header.frame_id) == ("r1/sonar_0", 1.5, "r1/sonar_5")
    assert math.isinf(far.range)
    # The last map: the snapshot's cells with the delta applied, (0,0) .. (2,1), -1 elsewhere.
    grid = decoded["/r1/map"][-1]
    assert (grid.info.width, grid.info.height) == (3, 2)
    assert np.array_equal(np.array(grid.data).reshape(2, 3), [[0, 0, -1], [-1, -1, 100]])
    assert (grid.header.stamp.sec, grid.header.stamp.nanosec) == divmod(T0 + 99, 10**9)
    assert list(decoded["/r1/map_live"][-1].data) == [20, 0, -1, -1, -1, 87]

    with pytest.raises(RecordingError, match="ROS 2 bag"):
        read_recording(io.BytesIO(path.read_bytes()))


def test_the_ros2_format_from_the_command_line(buses, tmp_path: Path, zenoh_port: int) -> None:
    source, _, _ = buses
    source.liveliness_token("r1")  # a mapper of r1 is on the bus: himm record checks the robot is
    out = tmp_path / "quiet.mcap"
    command = [sys.executable, "-m", "himm_services.cli", "record", str(out), "--duration", "0.5"]
    command += ["--connect", f"tcp/127.0.0.1:{zenoh_port}", "--robot", "r1", "--format", "ros2"]
    done = subprocess.run([*command, "--ros-distro", "humble"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["format"] == "ros2" and summary["per_topic"] == {"/tf_static": 1}
    with out.open("rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        assert {m.name: m.metadata for m in reader.iter_metadata()}["rosbag2"] == {"ROS_DISTRO": "humble"}
    replayed = subprocess.run(
        [
            sys.executable,
            "-m",
            "himm_services.cli",
            "replay",
            str(out),
            "--connect",
            f"tcp/127.0.0.1:{zenoh_port}",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert replayed.returncode == 2 and "ros2 bag play" in replayed.stderr


def test_every_robot_seen_joins_tf_static_and_gets_its_own_topics(buses) -> None:
    _, recorder, _ = buses
    stream = io.BytesIO()
    ros = Ros2Recording(Ros2McapWriter(stream, "jazzy", "2026-12-15T00:00:00Z"), GridFollower(recorder))
    assert dict(ros.written) == {}  # every robot: nothing is known before a robot shows itself
    for robot in ("r1", "r2", "r1"):
        odom = Odometry(robot, 1, T0, "odom", 1.0, 2.0, 0.0, 0.0, 0.0)
        ros.take(Inbound("odometry", keys.odom_key(robot), codec.encode(odom), 0), T0)
    ros.finish(T0 + 1)
    reader = make_reader(io.BytesIO(stream.getvalue()), decoder_factories=[DecoderFactory()])
    statics = [d for _, c, _, d in reader.iter_decoded_messages() if c.topic == "/tf_static"]
    assert [len(s.transforms) for s in statics] == [24, 48]  # the second holds both robots' mounts
    assert {t.header.frame_id for t in statics[-1].transforms} == {"r1/base_link", "r2/base_link"}
    assert ros.written["/r1/odom"] == 2 and ros.written["/r2/odom"] == 1 and ros.written["/tf"] == 3
