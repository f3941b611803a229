"""The whole stack as real processes on free ports: drive fig4, crash services or the router, send garbage."""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time

import httpx
import pytest
import yaml
from PIL import Image
from stack_support import WRITERS, Probe, busy_cores, client_settings, post_goal, stack_config

from himm.simulation.course_files import load_course
from himm.wire import codec, keys
from himm.wire.messages import GridDelta, GridSnapshot
from himm_services.runtime.bus import Bus
from himm_services.tools.stack import START_ORDER, StackConfig
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow

GARBAGE = [b"", b"\xc1", b"not msgpack at all", b"\x81\xa6schema\xa9himm.nope", b"\x92\x01\x02" * 100]


@pytest.fixture
def stack(tmp_path):
    config = stack_config(tmp_path, extra_env={"archive": {"HIMM_VERSION_INTERVAL_S": "1"}})
    supervisor = Supervisor(config, services=START_ORDER, log_dir=tmp_path)
    supervisor.start()
    probe = Probe(config)
    supervisor.api = f"http://127.0.0.1:{config.http_port}"  # type: ignore[attr-defined]
    yield supervisor, probe
    probe.close()
    supervisor.stop()
    for child in supervisor.children.values():
        assert child.process is not None and child.process.poll() is not None  # nothing left running


def moving(probe: Probe) -> bool:
    truth = probe.latest_truth()
    return truth is not None and truth.speed_mps > 0.3


def test_fig4_in_real_time_reaches_the_goal_despite_garbage_on_every_topic(stack) -> None:
    supervisor, probe = stack
    assert probe.wait_for(lambda: moving(probe), 30, supervisor), "the robot never started"
    config = probe.endpoint
    assert isinstance(config, StackConfig)
    buses = {name: Bus(client_settings(config, name), f"garbage-{name}") for name in set(WRITERS.values())}
    for bus in buses.values():
        bus.__enter__()
    try:
        raw = {key: buses[name]._session().declare_publisher(key) for key, name in WRITERS.items()}
        time.sleep(0.3)
        for _ in range(3):
            for pub in raw.values():
                for junk in GARBAGE:
                    pub.put(junk)
            time.sleep(0.5)
        # A well-formed delta 1000 ahead of the mapper's seq (issue 14: this halted the
        # robot for good): the replicas set it aside, a snapshot shows nothing was
        # missed, and the robot drives on.
        snap = next(buses["mapper"].get(keys.grid_snapshot_key("r1"), GridSnapshot, timeout=5.0))
        forged = GridDelta("r1", snap.map_id, snap.seq + 1000, 0, "map", 0.1, [[0, 0]], [0])
        raw[keys.grid_delta_key("r1")].put(codec.encode(forged))
    finally:
        for bus in buses.values():
            bus.close()
    goal = (3.0, 9.0)

    assert probe.wait_for(lambda: probe.stopped_at(goal), 60, supervisor), (
        f"not at the goal: {probe.latest_truth()}"
    )
    truth = probe.latest_truth()
    assert truth is not None and not truth.collided, truth.collision_what
    assert all(child.restarts == 0 for child in supervisor.children.values()), supervisor.events
    probe.wait_for(
        lambda: (
            probe.counter("planner", "malformed_drive_cmd") >= 0
            and probe.counter("mapper", "malformed_sonar_scan") > 0
        ),
        5,
    )
    assert probe.counter("mapper", "malformed_sonar_scan") >= len(GARBAGE)
    assert probe.counter("planner", "malformed_grid_delta") >= len(GARBAGE)
    # The planner takes only the newest odometry once a cycle: garbage the next sample
    # replaced never reaches it (tests/integration/test_planner_goals.py: garbage that is
    # the newest is dropped and counted, and the pose stays).
    assert probe.counter("planner", "malformed_goal") >= len(GARBAGE)
    assert probe.counter("drive-gateway", "malformed_drive_cmd") >= len(GARBAGE)
    assert probe.counter("sonar-gateway", "malformed_sim_truth") >= len(GARBAGE)

    # Afterwards the archive serves the robot's permanent map over HTTP.
    api = supervisor.api

    def synced_and_archived() -> bool:
        # A delta lost on a loaded bus makes the replica stale until its snapshot comes back.
        robot = httpx.get(f"{api}/robots/r1", timeout=10).json()
        maps = httpx.get(f"{api}/maps", params={"robot_id": "r1"}, timeout=10).json()["maps"]
        return robot["online"] and robot["live"]["state"] == "synced" and bool(maps)

    assert probe.wait_for(synced_and_archived, 30, supervisor), httpx.get(
        f"{api}/robots/r1", timeout=10
    ).json()
    map_id = httpx.get(f"{api}/maps", params={"robot_id": "r1"}, timeout=10).json()["maps"][0]["map_id"]
    png = httpx.get(f"{api}/maps/{map_id}/image.png", timeout=10)
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"
    meta = httpx.get(f"{api}/maps/{map_id}/map.yaml", timeout=10)
    pgm = httpx.get(f"{api}/maps/{map_id}/map.pgm", timeout=10)
    assert meta.status_code == 200 and pgm.status_code == 200
    info = yaml.safe_load(meta.text)
    image = Image.open(io.BytesIO(pgm.content))
    res, (ox, oy, _) = info["resolution"], info["origin"]
    # The 1.9 cm pole at (4.3, 3.4) is in the permanent map: an occupied (0) pixel within a cell of it.
    col, row = int((4.3 - ox) / res), image.height - 1 - int((3.4 - oy) / res)
    near = [
        image.getpixel((c, r))
        for c in range(col - 2, col + 3)
        for r in range(row - 2, row + 3)
        if 0 <= c < image.width and 0 <= r < image.height
    ]
    assert 0 in near, f"no occupied pixel at the pole: {near}"


def test_killing_the_planner_stops_the_robot_within_300ms_then_it_resyncs_and_moves_on(stack) -> None:
    supervisor, probe = stack
    assert probe.wait_for(lambda: moving(probe), 30, supervisor)
    time.sleep(1.0)
    trips_before = probe.counter("drive-gateway", "watchdog_trips")  # start-up may have tripped it
    supervisor.kill("planner", signal.SIGKILL)
    killed_at = time.monotonic()
    assert probe.wait_for(lambda: probe.latest_truth().speed_mps < 0.05, 5)
    # The drive watchdog measures it on the drive's clock: last command -> stop.
    assert probe.wait_for(lambda: probe.counter("drive-gateway", "watchdog_trips") > trips_before, 5)
    tripped_ms = probe.counter("drive-gateway", "watchdog_last_trip_ms")
    status = probe.statuses.get(("r1", "drive-gateway"))
    assert 0 < tripped_ms <= 300, f"watchdog: {tripped_ms} ms after the last command; {status}"
    # ...and the robot did brake from then on (seen in the simulator's ground truth).
    last_command = max(t for t, _ in probe.commands if t <= killed_at + 0.05)
    speeds = [truth.speed_mps for t, truth in probe.truths if t >= last_command]
    assert speeds[-1] < 0.05 < max(speeds)
    # The supervisor restarts the planner; it resyncs from a snapshot and drives on.
    assert probe.wait_for(lambda: moving(probe), 30, supervisor), supervisor.events
    assert supervisor.children["planner"].restarts == 1
    assert probe.wait_for(lambda: probe.counter("planner", "resyncs") >= 1, 10, supervisor)


def test_killing_the_router_stops_the_robot_and_every_session_reconnects(stack) -> None:
    supervisor, probe = stack
    assert probe.wait_for(lambda: moving(probe), 30, supervisor)
    time.sleep(1.0)
    trips_before = probe.counter("drive-gateway", "watchdog_trips")
    supervisor.kill("router", signal.SIGKILL)
    assert probe.wait_for(lambda: supervisor.children["router"].restarts == 1, 15, supervisor)
    # Without the bus the drive hears no commands: its watchdog stopped the robot...
    assert probe.wait_for(
        lambda: probe.counter("drive-gateway", "watchdog_trips") > trips_before, 20, supervisor
    )
    # ...and once the router is back, every service's session (and the probe's) reconnects
    # by itself: commands flow, the robot drives on, no service had to be restarted.
    commands = len(probe.commands)
    assert probe.wait_for(lambda: len(probe.commands) > commands + 10, 20, supervisor)
    assert probe.wait_for(lambda: moving(probe), 30, supervisor)
    assert [c.restarts for n, c in supervisor.children.items() if n != "router"] == [0] * (
        len(supervisor.children) - 1
    )


def health(config: StackConfig, service: str) -> int:
    env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
    env |= {
        "HIMM_ZENOH_MODE": "client",
        "HIMM_ZENOH_CONNECT": config.bus_endpoint,
        "HIMM_ZENOH_IDENTITY": str(config.identity_dir("monitor")),
    }
    return subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "health", service],
        env=env,
        capture_output=True,
        timeout=60,
    ).returncode


def test_killing_the_mapper_restarts_it_and_the_planner_resyncs_to_the_new_map(stack) -> None:
    with busy_cores():  # issue 14: this failed on a loaded 2-core machine
        _mapper_restart(stack)


def _mapper_restart(stack) -> None:
    supervisor, probe = stack
    assert probe.wait_for(lambda: moving(probe), 30, supervisor)
    for service in ("mapper", "planner", "drive-gateway", "sonar-gateway", "archive"):
        assert health(probe.endpoint, service) == 0, service
    assert health(probe.endpoint, "no-such-service") == 1
    assert probe.wait_for(lambda: probe.counter("planner", "resyncs") >= 1, 10, supervisor)
    supervisor.kill("mapper", signal.SIGKILL)
    assert probe.wait_for(lambda: supervisor.children["mapper"].restarts == 1, 15, supervisor), (
        supervisor.events
    )
    # A new mapper means a new map_id: the planner notices and resyncs rather than diverging.
    assert probe.wait_for(lambda: probe.counter("planner", "resyncs") >= 2, 20, supervisor)

    # The archive noticed the new map too, and follows it.
    def archive_has_two_maps() -> bool:
        maps = httpx.get(f"{supervisor.api}/maps", params={"robot_id": "r1"}, timeout=10).json()["maps"]
        return len(maps) >= 2

    assert probe.wait_for(archive_has_two_maps, 20, supervisor)
    # The planner steers on the new map: sent back to the start (on a loaded machine the
    # resync can take long enough for the robot to have reached its goal meanwhile).
    start = load_course("fig4").start
    posted = post_goal(supervisor.api, probe.endpoint.api_token, start[0], start[1])
    assert posted.status_code == 202, posted.text
    assert probe.wait_for(lambda: moving(probe), 30, supervisor)
    truth = probe.latest_truth()
    assert truth is not None and not truth.collided


def test_himm_monitor_attaches_and_shows_the_robot(stack) -> None:
    supervisor, probe = stack
    assert probe.wait_for(lambda: moving(probe), 30, supervisor)
    env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "monitor", "--connect", probe.endpoint.bus_endpoint]
        + ["--identity", str(probe.endpoint.identity_dir("monitor")), "--frames", "4"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
    )
    assert done.returncode == 0, done.stderr
    last = done.stdout.strip().split("\n\n")[-1]
    assert "replica synced" in last and "@" in last and "drive command:" in last
    assert "planner=ok" in last and "mapper=ok" in last
