"""A split deployment (issue 17, point 3): each robot's router, gateways, mapper and planner
in a network namespace of its own (its computer), the fleet's router and archive in this
one, the routers meshed over mutual TLS. With the fleet's link cut for 30 s the robot
keeps avoiding obstacles and reaches its goal; once the link is back the archive catches
up (a snapshot) with every earlier version kept; a robot whose onboard planner dies still
stops within the drive's watchdog."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import httpx
import numpy as np
import pytest
from stack_support import Probe

from himm.mapping.replica import GridReplica
from himm.sensing.poses import Pose
from himm.simulation.course_files import load_course
from himm.wire.messages import SimTruth
from himm_services.runtime.snapshot_fetch import fetch_snapshot
from himm_services.tools.chaos.network import unavailable
from himm_services.tools.split_stack import RobotHost, SplitStack

pytestmark = pytest.mark.slow

#: Obstacles all the way to the goal: the robot avoids them while the fleet is away.
COURSE = "cluttered"
GOAL = tuple(float(v) for v in load_course(COURSE).goal)
CUT_S = 30.0
#: The least the robot must come closer to its goal during the cut [m] (30 s at its
#: 0.55 m/s mean on this course would be 16 m; the whole course is 11.3 m as the crow flies).
PROGRESS_M = 4.0
#: How far from its start the robot is when the link is cut [m].
UNDER_WAY_M = 2.0
WATCHDOG_MS = 300
TOKEN = "split-token-0123"


@pytest.fixture
def split(tmp_path) -> Iterator[tuple[SplitStack, Probe]]:
    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)
    stack = SplitStack(
        tmp_path,
        robots=1,
        course=COURSE,
        first_index=220,
        api_token=TOKEN,
        fleet_env={"archive": {"HIMM_VERSION_INTERVAL_S": "1.0"}},
        restart=False,  # a service that dies stays dead: the test kills the planner on purpose
    )
    with stack:
        assert stack.fleet_config is not None
        probe = Probe(stack.fleet_config)  # the fleet's monitor, on the fleet's router
        try:
            yield stack, probe
        finally:
            probe.close()


def versions(client: httpx.Client, robot: str = "r1") -> list[dict]:
    maps = client.get("/maps", params={"robot_id": robot}).json()["maps"]
    out = []
    for m in maps:
        out += [
            {"map_id": m["map_id"], **v}
            for v in client.get(f"/maps/{m['map_id']}/versions").json()["versions"]
        ]
    return out


def metric(client: httpx.Client, name: str) -> float:
    for line in client.get("/metrics").text.splitlines():
        if line.startswith(name + " ") or line.startswith(name + "{"):
            return float(line.rsplit(" ", 1)[1])
    return 0.0


def archive_says(client: httpx.Client) -> str:
    """The archive's own counters and its view of r1 (for an assertion's message)."""
    lines = [
        line
        for line in client.get("/metrics").text.splitlines()
        if line.startswith("himm_archive_") or "coalesced" in line or "snapshot" in line
    ]
    return "\n".join([*lines, str(client.get("/robots/r1").json())])


#: A monitor on the robot's own router, in its namespace: prints the wall-clock instant
#: [ns] each drive command reaches it, until its stdin closes.
COMMAND_WATCH = """
import sys, time
from himm.wire import keys
from himm.wire.messages import DriveCommand
from himm_services.runtime.settings import HimmSettings
from himm_services.tools.watch import BusWatcher
endpoint, identity, robot = sys.argv[1:4]
settings = HimmSettings(zenoh_mode="client", zenoh_connect=[endpoint], zenoh_identity=identity)
watcher = BusWatcher(settings, "probe")
def arrived(now, command):
    print(time.time_ns(), flush=True)
watcher.on(keys.drive_cmd_key(robot), "drive_cmd", DriveCommand, arrived)
sys.stdin.read()
watcher.close()
"""


@contextmanager
def robot_side_commands(host: RobotHost) -> Iterator[Callable[[], list[int]]]:
    """Watch the drive commands on the robot's side of the link (what the fleet cannot
    see while the link is down); yields a function that stops it and returns the instants."""
    watch = subprocess.Popen(
        [*host.network.prefix(), sys.executable, "-c", COMMAND_WATCH]
        + [host.config.client_endpoint, str(host.config.identity_dir("monitor")), host.robot],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert watch.stdin is not None and watch.stdout is not None

    def stop() -> list[int]:
        out, _ = watch.communicate(timeout=20)
        return [int(line) for line in out.split()]

    try:
        yield stop
    finally:
        if watch.poll() is None:
            watch.kill()
            watch.wait()


def silent_seconds(instants: list[int], since_ns: int, until_ns: int) -> list[int]:
    """The whole seconds of [since_ns, until_ns] in which no command arrived (0: the first)."""
    heard = {(t - since_ns) // 1_000_000_000 for t in instants if since_ns <= t < until_ns}
    return [s for s in range((until_ns - since_ns) // 1_000_000_000) if s not in heard]


def to_goal(truth: SimTruth) -> float:
    """Straight-line distance from the robot to the goal [m]."""
    return math.hypot(truth.x_m - GOAL[0], truth.y_m - GOAL[1])


def travelled(probe: Probe, start: Pose) -> float:
    """How far the robot is from its start [m] (0 before any truth)."""
    truth = probe.latest_truth()
    return 0.0 if truth is None else math.hypot(truth.x_m - start.x, truth.y_m - start.y)


def moving_since(probe: Probe, stamp_ns: int) -> bool:
    truth = probe.latest_truth()
    return truth is not None and truth.stamp_ns > stamp_ns and truth.speed_mps > 0.05


def robot_grid(probe: Probe) -> GridReplica | None:
    """The robot's own grid, from its mapper's snapshot (through both routers), numbered
    as the coalesced stream the archive follows."""
    snapshot = fetch_snapshot(probe.bus, "r1", timeout_s=5.0, coalesced=True)
    if snapshot is None:
        return None
    replica = GridReplica("r1")
    replica.on_snapshot(snapshot)
    return replica


def archive_matches_robot(client: httpx.Client, probe: Probe) -> bool:
    """The archive's live map is the robot's grid, cell for cell, at the same seq."""
    replica = robot_grid(probe)
    live = client.get("/robots/r1/map/live")
    if (
        replica is None
        or replica.grid is None
        or live.status_code != 200
        or live.json()["seq"] != replica.seq
    ):
        return False
    import msgpack

    r = client.get("/robots/r1/map/live/cells", headers={"Accept": "application/msgpack"})
    doc = msgpack.unpackb(r.content)
    h, w = doc["height"], doc["width"]
    cv = np.frombuffer(doc["cv"], dtype=np.uint8).reshape(h, w)
    known = np.frombuffer(doc["known"], dtype=np.uint8).reshape(h, w).astype(bool)
    b = replica.grid.bounds()
    return (
        b is not None
        and (doc["ix0"], doc["iy0"], doc["ix0"] + w, doc["iy0"] + h) == tuple(b)
        and np.array_equal(cv, replica.grid.region(*b))
        and np.array_equal(known, replica.grid.known_region(*b))
    )


def test_a_robot_without_the_fleet_keeps_going_and_the_archive_catches_up(split) -> None:
    stack, probe = split
    host = stack.hosts[0]

    def status_since(service: str, stamp_ns: int) -> bool:
        status = probe.statuses.get(("r1", service))
        return status is not None and status.stamp_ns > stamp_ns

    with httpx.Client(base_url=stack.api, timeout=10) as c:
        assert probe.wait_for(lambda: moving_since(probe, 0), 60, stack.fleet), "the robot never started"
        # The drive gateway's robot states cross the robot's router (its ACL relays them)
        # to the fleet's archive, whose board shows the robot under way.
        assert probe.wait_for(lambda: bool(probe.states), 10), "no robot state reached the fleet"
        assert probe.wait_for(
            lambda: c.get("/robots/r1").json().get("drive", {}).get("state") == "driving", 30
        ), c.get("/robots/r1").json()
        assert probe.wait_for(lambda: len(versions(c)) >= 1, 60, stack.fleet), "nothing archived"
        # Past the start (its snapshot, its first cycles on a loaded machine): under way.
        start = load_course(COURSE).start
        assert probe.wait_for(lambda: travelled(probe, start) >= UNDER_WAY_M, 60), probe.latest_truth()
        before = versions(c)
        # The drive's trips so far (start-up on a loaded machine may have had one), from a
        # status sent just now: the cut follows at once.
        asked_ns = time.time_ns()
        assert probe.wait_for(lambda: status_since("drive-gateway", asked_ns), 10)
        trips = probe.counter("drive-gateway", "watchdog_trips")
        resyncs = metric(c, "himm_archive_resyncs_total")
        at_cut = probe.latest_truth()
        assert at_cut is not None and at_cut.speed_mps > 0.05
        with robot_side_commands(host) as commands:
            time.sleep(1.0)  # its session joins the robot's router
            cut_ns = time.time_ns()
            host.network.down()
            time.sleep(CUT_S)  # the fault's own duration, not a wait for a condition
            host.network.up()
            back_ns = time.time_ns()
            instants = commands()
        # On the robot's side the planner drove on: commands all through the cut. (Whether
        # one ever came too late for the drive's 300 ms watchdog the drive itself says,
        # below: this watcher's own arrival times move by as much as its process waits
        # for a core on a loaded machine, half a second seen.)
        silent = silent_seconds(instants, cut_ns, back_ns)
        assert not silent, f"seconds of the cut without a drive command: {silent}"
        assert probe.wait_for(lambda: (t := probe.latest_truth()) is not None and t.stamp_ns > back_ns, 30)
        truth = probe.latest_truth()
        assert truth is not None
        # It drove on while the fleet was away (most of the way, or all of it: on a quiet
        # machine it stands at its goal by now), touching nothing.
        assert truth.sim_time_s - at_cut.sim_time_s >= CUT_S * 0.9
        assert to_goal(truth) < 0.5 or to_goal(at_cut) - to_goal(truth) >= PROGRESS_M, (at_cut, truth)
        assert not truth.collided, truth.collision_what
        assert probe.wait_for(lambda: probe.stopped_at(GOAL), 60), probe.latest_truth()
        truth = probe.latest_truth()
        assert truth is not None and not truth.collided, truth.collision_what
        # The planner never went quiet long enough for the drive to stop the robot (a
        # status the drive sent after the link's return says so).
        assert probe.wait_for(lambda: status_since("drive-gateway", back_ns), 10)
        assert probe.counter("drive-gateway", "watchdog_trips") == trips
        # The archive resyncs from a snapshot and loses no version archived before the cut.
        assert probe.wait_for(lambda: metric(c, "himm_archive_resyncs_total") > resyncs, 60), archive_says(c)
        after = {(v["map_id"], v["version"]): v for v in versions(c)}
        for v in before:
            assert after.get((v["map_id"], v["version"])) == v, v
        # The archive's map is the robot's: stop the sonar (the grid stands still), compare.
        host.supervisor.kill("sonar-gateway", signal.SIGTERM)
        assert probe.wait_for(lambda: archive_matches_robot(c, probe), 60), (
            "the archive's map is not the robot's"
        )
        assert all(child.restarts == 0 for s in stack.supervisors() for child in s.children.values())


def test_a_robot_whose_planner_dies_stops_within_the_watchdog(split) -> None:
    stack, probe = split
    host = stack.hosts[0]
    assert probe.wait_for(lambda: moving_since(probe, 0), 60, stack.fleet), "the robot never started"
    assert probe.wait_for(lambda: probe.statuses.get(("r1", "drive-gateway")) is not None, 10)
    trips = probe.counter("drive-gateway", "watchdog_trips")
    host.supervisor.kill("planner", signal.SIGKILL)
    assert probe.wait_for(lambda: probe.counter("drive-gateway", "watchdog_trips") > trips, 15)
    tripped = probe.counter("drive-gateway", "watchdog_last_trip_ms")
    assert 0 < tripped <= WATCHDOG_MS, f"told to stop {tripped} ms after the last command"
    killed_ns = time.time_ns()
    assert probe.wait_for(lambda: (t := probe.latest_truth()) is not None and t.stamp_ns > killed_ns, 10)
    assert probe.wait_for(lambda: (t := probe.latest_truth()) is not None and t.speed_mps < 0.05, 10)
