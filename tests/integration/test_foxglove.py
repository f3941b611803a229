"""``himm foxglove``: a real bus in, Foxglove's WebSocket protocol and an MCAP file out."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from websockets.sync.client import connect

from archive_support import BusMapper, wait_for
from himm.mapping.grid import HistogramGrid
from himm.wire import codec
from himm.wire.messages import SonarScan
from himm_services.runtime.bus import Bus
from himm_services.runtime.settings import HimmSettings
from himm_services.tools.foxglove_bridge import echo_cloud, echo_points, grid_layout, grid_message, serve

GOLDEN = Path(__file__).resolve().parents[2] / "proto" / "golden"
ROBOT = "carmel"  # the golden vectors' robot
CHANNELS = {
    f"/{ROBOT}/map": "foxglove.Grid",
    f"/{ROBOT}/pose": "foxglove.PoseInFrame",
    "/tf": "foxglove.FrameTransform",
    f"/{ROBOT}/sonar": "foxglove.PointCloud",
}


def golden(name: str) -> bytes:
    return (GOLDEN / f"{name}.msgpack").read_bytes()


def test_the_grid_goes_out_row_major_from_its_lowest_corner() -> None:
    grid = HistogramGrid()
    grid.apply_delta([[-3, 2], [-1, 2], [-3, 4]], [15, 7, 0])  # (ix, iy) -> CV; (-3, 4) known, CV 0
    layout = grid_layout(grid)
    assert layout is not None and layout.cells.shape == (3, 3, 2)  # rows iy 2..4, columns ix -3..-1
    assert layout.origin_x == pytest.approx(-0.3) and layout.origin_y == pytest.approx(0.2)
    cells = layout.cells
    assert cells[0, 0].tolist() == [15, 1] and cells[0, 2].tolist() == [7, 1]
    assert cells[2, 0].tolist() == [0, 1]  # observed, CV 0
    assert cells[1, 1].tolist() == [0, 0]  # never observed
    message = grid_message(grid, 1_500_000_000)
    assert message is not None and len(message.encode()) > cells.size  # the protobuf Foxglove reads
    assert grid_layout(HistogramGrid()) is None and grid_message(HistogramGrid(), 0) is None


def test_echoes_sit_at_the_end_of_their_axes() -> None:
    scan = codec.decode(golden("himm.sonar_scan_v1"), SonarScan)
    points = echo_points(scan)
    assert len(echo_cloud(scan).encode()) > points.nbytes
    echo = scan.range_m < 2.0
    assert len(points) == int(echo.sum()) > 0
    r = scan.range_m[echo]
    assert np.allclose(points[:, 0], scan.x_m[echo] + r * np.cos(scan.theta_rad[echo]), atol=1e-5)
    assert np.allclose(points[:, 1], scan.y_m[echo] + r * np.sin(scan.theta_rad[echo]), atol=1e-5)
    assert np.allclose(points[:, 3], r, atol=1e-6)


def publish_everything(mapper: BusMapper, source: Bus) -> None:
    publishers = {
        name: source.session.declare_publisher(key)
        for name, key in (
            ("himm.odometry_v1", f"himm/{ROBOT}/odom"),
            ("himm.sonar_scan_v1", f"himm/{ROBOT}/sonar/scan"),
            ("himm.vfh_histogram_v1", f"himm/{ROBOT}/vfh/histogram"),
            ("himm.drive_cmd_v1", f"himm/{ROBOT}/drive/cmd"),
        )
    }
    assert wait_for(
        lambda: all(p.matching_status.matching for p in publishers.values())
    )  # the bridge listens
    for name, publisher in publishers.items():
        publisher.put(golden(name))
        publisher.undeclare()
    for _ in range(5):
        mapper.step()
        time.sleep(0.05)


def read_mcap(path: Path) -> tuple[dict[str, str], dict[str, list[bytes]]]:
    with path.open("rb") as stream:
        reader = make_reader(stream)
        schemas: dict[str, str] = {}
        messages: dict[str, list[bytes]] = {}
        for schema, channel, message in reader.iter_messages():
            schemas[channel.topic] = schema.name if schema is not None else channel.message_encoding
            messages.setdefault(channel.topic, []).append(bytes(message.data))
    return schemas, messages


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_a_foxglove_client_sees_every_channel_and_gets_its_messages(
    subprotocol: str, zenoh_port: int, tmp_path: Path
) -> None:
    mapper = BusMapper(zenoh_port, robot=ROBOT, coalesced=False)
    client = HimmSettings(zenoh_mode="client", zenoh_connect=[f"tcp/127.0.0.1:{zenoh_port}"])
    stop = threading.Event()
    lines: list[str] = []
    mcap = tmp_path / "live.mcap"
    try:
        with Bus(client, "sonar-gateway") as source, Bus(client, "foxglove") as bus:
            thread = threading.Thread(
                target=serve,
                args=(bus, "*", "127.0.0.1", 0, str(mcap), stop.is_set, lines.append),
                daemon=True,
            )
            thread.start()
            assert wait_for(lambda: bool(lines)), "the bridge did not start"
            port = int(lines[0].split("ws://127.0.0.1:")[1].split(" ")[0])
            publish_everything(mapper, source)
            assert wait_for(lambda: mapper.snapshots_served > 0)  # the bridge's replica asked
            time.sleep(1.0)
            publish_everything(mapper, source)  # again, now that the channels exist for a client
            with connect(f"ws://127.0.0.1:{port}", subprotocols=[subprotocol]) as ws:
                assert ws.subprotocol == subprotocol
                advertised = advertised_channels(ws)
                for topic, schema in CHANNELS.items():
                    assert advertised[topic]["schemaName"] == schema, topic
                    assert advertised[topic]["encoding"] == "protobuf"
                assert advertised[f"/{ROBOT}/cmd"]["encoding"] == "json"
                ws.send(
                    json.dumps(
                        {
                            "op": "subscribe",
                            "subscriptions": [
                                {"id": 7, "channelId": advertised[f"/{ROBOT}/cmd"]["id"]},
                                {"id": 8, "channelId": advertised[f"/{ROBOT}/map"]["id"]},
                            ],
                        }
                    )
                )
                time.sleep(0.3)
                source.session.declare_publisher(f"himm/{ROBOT}/drive/cmd").put(golden("himm.drive_cmd_v1"))
                payload = next_message(ws, 7)
                command = json.loads(payload)
                golden_cmd = json.loads((GOLDEN / "himm.drive_cmd_v1.json").read_text())
                assert command["speed_mps"] == pytest.approx(golden_cmd["speed_mps"])
                assert command["heading_rad"] == pytest.approx(golden_cmd["heading_rad"])
                # The map no longer changes, yet a client that came late gets it (re-sent every 2 s).
                assert len(next_message(ws, 8)) > 0
            stop.set()
            thread.join(10)
    finally:
        mapper.close()
    schemas, messages = read_mcap(mcap)
    for topic, schema in CHANNELS.items():
        assert schemas[topic] == schema and messages[topic], topic
    vfh = json.loads(messages[f"/{ROBOT}/vfh"][0])
    assert len(vfh["density"]) > 0 and math.isfinite(vfh["steer_rad"])


def advertised_channels(ws) -> dict[str, dict]:
    """Read server messages until the advertisements stop coming; topic -> channel."""
    channels: dict[str, dict] = {}
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=0.5)
        except TimeoutError:
            if channels:
                break
            continue
        if isinstance(frame, str):
            message = json.loads(frame)
            if message.get("op") == "advertise":
                channels.update({c["topic"]: c for c in message["channels"]})
    return channels


def next_message(ws, subscription: int) -> bytes:
    """The payload of the next messageData frame (opcode 1) of ``subscription``."""
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        frame = ws.recv(timeout=5)
        if isinstance(frame, bytes) and frame[0] == 1:
            sub, _log_time = struct.unpack_from("<IQ", frame, 1)
            if sub == subscription:
                return frame[13:]
    raise AssertionError("no message on the subscription")


def test_the_command_as_a_user_runs_it(zenoh_port: int, tmp_path: Path) -> None:
    mapper = BusMapper(zenoh_port, robot=ROBOT, coalesced=False)
    try:
        endpoint = f"tcp/127.0.0.1:{zenoh_port}"
        args = [
            "foxglove",
            "--port",
            "0",
            "--duration",
            "1",
            "--connect",
            endpoint,
            "--mcap",
            str(tmp_path / "f.mcap"),
        ]
        done = subprocess.run(
            [sys.executable, "-m", "himm_services.cli", *args], capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 0, done.stderr
        assert "foxglove: ws://127.0.0.1:" in done.stderr and "every robot" in done.stderr
        assert "counters" in json.loads(done.stdout) and (tmp_path / "f.mcap").stat().st_size > 0
        bad = subprocess.run(
            [sys.executable, "-m", "himm_services.cli", "foxglove", "--robot", "a/b"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert bad.returncode == 2 and "invalid robot id" in bad.stderr
    finally:
        mapper.close()


def test_which_subprotocols_connect_and_why_others_do_not() -> None:
    """The pinned SDK accepts foxglove.sdk.v1 and v1.1; older clients offer only
    foxglove.websocket.v1 and connect too; anything else is refused with its reason."""
    from websockets.exceptions import InvalidStatus

    lone = HimmSettings(zenoh_mode="peer", zenoh_insecure=True, zenoh_multicast=False)
    stop = threading.Event()
    lines: list[str] = []
    with Bus(lone, "foxglove") as bus:
        thread = threading.Thread(
            target=serve, args=(bus, "*", "127.0.0.1", 0, None, stop.is_set, lines.append), daemon=True
        )
        thread.start()
        try:
            assert wait_for(lambda: bool(lines)), "the bridge did not start"
            url = "ws://127.0.0.1:" + lines[0].split("ws://127.0.0.1:")[1].split(" ")[0]
            for offer, chosen in (
                (["foxglove.websocket.v1"], "foxglove.websocket.v1"),
                (["foxglove.sdk.v1"], "foxglove.sdk.v1"),
                (["foxglove.sdk.v1.1", "foxglove.sdk.v1"], "foxglove.sdk.v1.1"),
                (["foxglove.websocket.v1", "foxglove.sdk.v1"], "foxglove.sdk.v1"),
            ):
                with connect(url, subprotocols=offer) as ws:
                    assert ws.subprotocol == chosen, offer
                    info = json.loads(ws.recv(timeout=5))
                    assert info["op"] == "serverInfo" and info["name"] == "himm", info
                    assert "/tf" in advertised_channels(ws), offer  # the bridge's first channel
            for offer in ([], ["ros1"]):
                with pytest.raises(InvalidStatus) as refused:
                    connect(url, subprotocols=offer or None)
                response = refused.value.response
                assert response.status_code == 400
                reason = response.body.decode()
                assert "foxglove.sdk.v1" in reason and "foxglove.websocket.v1" in reason, reason
                assert f"the client offered {', '.join(offer) or 'none'}" in reason
        finally:
            stop.set()
            thread.join(10)
    assert not thread.is_alive()
