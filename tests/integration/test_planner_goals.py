"""The planner service refuses a goal no robot could mean, and keeps planning (and its goal)."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from conftest import free_port
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since, snapshot_of
from himm.wire import codec, keys
from himm.wire.messages import DriveCommand, Goal, Odometry, PolarHistogram
from himm_services.planner.service import Planner, PlannerSettings
from himm_services.runtime.bus import Bus, Inbound, Inbox


def inbound(topic: str, key: str, message) -> Inbound:
    return Inbound(topic, key, codec.encode(message), time.monotonic_ns())


@contextmanager
def planner_beside(peer: str, **settings: object) -> Iterator[tuple[Planner, Bus, HistogramGrid]]:
    """A planner for r1 driving to (3, 0) on a session of its own, with its replica synced
    to an empty grid (returned: deltas of it follow the snapshot), and a peer session
    (named ``peer``) connected to it."""
    port = free_port()
    common = {"zenoh_insecure": True, "robots": ["r1"], "goal_x_m": 3.0, "goal_y_m": 0.0, **settings}
    own = PlannerSettings(zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{port}"], **common)
    other = PlannerSettings(zenoh_mode="peer", zenoh_connect=[f"tcp/127.0.0.1:{port}"], **common)
    with Bus(own, "planner") as bus, Bus(other, peer) as peer_bus:
        planner = Planner(own, bus, Inbox())
        grid = HistogramGrid()
        planner.robots["r1"].replica.on_snapshot(snapshot_of(grid, "r1", "m1", 0, 0))
        yield planner, peer_bus, grid


def test_a_goal_beyond_the_limit_is_refused_and_counted_and_a_near_one_is_taken() -> None:
    settings = PlannerSettings(
        zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{free_port()}"], zenoh_insecure=True, robots=["r1"]
    )
    with Bus(settings, "planner") as bus:
        planner = Planner(settings, bus, Inbox())
        grid = HistogramGrid()
        planner.robots["r1"].replica.on_snapshot(snapshot_of(grid, "r1", "m1", 0, 0))

        def tick() -> None:
            odom = Odometry("r1", 1, time.time_ns(), "odom", 0.0, 0.0, 0.0, 0.0, 0.0)
            planner.handle(inbound("odometry", keys.odom_key("r1"), odom))
            grid.apply(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]))
            tick.seq += 1  # type: ignore[attr-defined]
            delta, _ = delta_since(grid, 0, "r1", "m1", tick.seq, 0)  # type: ignore[attr-defined]
            planner.handle(inbound("grid_delta", keys.grid_delta_key("r1"), delta))

        tick.seq = 0  # type: ignore[attr-defined]
        far = Goal("r1", time.time_ns(), "map", 5000.0, 0.0, 0.3)
        planner.handle(inbound("goal", keys.goal_key("r1"), far))
        tick()
        assert planner.robots["r1"].goal is None and bus.counters.get("goals_refused") == 1
        near = Goal("r1", time.time_ns(), "map", 3.0, 0.0, 0.3)
        planner.handle(inbound("goal", keys.goal_key("r1"), near))
        tick()
        assert planner.robots["r1"].goal == (3.0, 0.0) and bus.counters.get("goals_refused") == 1
        # Once the robot's pose is known, a far goal is refused as it comes: the robot
        # keeps driving to the goal it had.
        absurd = Goal("r1", time.time_ns(), "map", 1e300, 0.0, 0.3)
        planner.handle(inbound("goal", keys.goal_key("r1"), absurd))
        tick()
        assert planner.robots["r1"].goal == (3.0, 0.0) and bus.counters.get("goals_refused") == 2


def test_the_newest_odometry_is_taken_once_a_cycle_and_garbage_in_its_place_is_dropped() -> None:
    port = free_port()
    settings = PlannerSettings(
        zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{port}"], zenoh_insecure=True, robots=["r1"]
    )
    drive_settings = PlannerSettings(
        zenoh_mode="peer", zenoh_connect=[f"tcp/127.0.0.1:{port}"], zenoh_insecure=True, robots=["r1"]
    )
    with Bus(settings, "planner") as bus, Bus(drive_settings, "drive-gateway") as drive:
        planner = Planner(settings, bus, Inbox())
        plan = planner.robots["r1"]
        raw = drive._session().declare_publisher(keys.odom_key("r1"))

        def taken(now: float) -> bool:
            planner.take_odometry(plan, now)
            planner.update_pose(plan)
            return plan.pose is not None

        def odom(x: float) -> bytes:
            return codec.encode(Odometry("r1", int(x), time.time_ns(), "odom", x, 0.0, 0.0, 0.5, 0.0))

        deadline = time.monotonic() + 30.0
        while not taken(time.monotonic()):  # until the two sessions have found each other
            assert time.monotonic() < deadline, "no odometry arrived"
            raw.put(odom(1.0))
            time.sleep(0.05)
        received = bus.counters.get("received_odometry")
        for x in (2.0, 3.0, 4.0):  # three samples before a take: the newest is the one kept
            raw.put(odom(x))
        while plan.pose.x != 4.0:
            assert time.monotonic() < deadline, f"the newest pose never came: {plan.pose}"
            time.sleep(0.01)
            taken(time.monotonic())
        assert bus.counters.get("received_odometry") - received < 3  # the replaced ones cost nothing
        raw.put(b"\xc1 not msgpack")
        while bus.counters.get("malformed_odometry") == 0:
            assert time.monotonic() < deadline, "the garbage was never taken"
            taken(time.monotonic())
            time.sleep(0.01)
        assert plan.pose.x == 4.0  # the pose it had


def test_odometry_taken_at_every_watch_stays_fresh_across_a_long_gap_between_deltas() -> None:
    """A loaded machine (or a mapper restart) can space deltas more than ``stale_after_s``
    apart. The pose the watch keeps taking must still count as fresh when the next delta
    comes: its command steers, it is not 'stale' (the robot would never move again)."""
    with planner_beside("drive-gateway") as (planner, drive, grid):
        settings = planner.settings
        plan = planner.robots["r1"]
        commands: Inbox[Inbound] = Inbox()
        drive.subscribe(keys.drive_cmd_key("r1"), "drive_cmd", commands)
        raw = drive._session().declare_publisher(keys.odom_key("r1"))

        def odometry_and_watch(x: float) -> None:
            deadline = time.monotonic() + 30.0
            while plan.pose is None or plan.pose.x != x:  # the watch takes it once it is here
                assert time.monotonic() < deadline, "the odometry never arrived"
                # again until taken: the sessions may not have found each other yet
                raw.put(codec.encode(Odometry("r1", 1, time.time_ns(), "odom", x, 0.0, 0.0, 0.0, 0.0)))
                time.sleep(0.01)
                with planner.lock:
                    planner.watch()

        seq = iter(range(1, 1_000_000))

        def delta_command() -> str | None:
            """The source of the command for one more delta (None: none came in 1 s)."""
            grid.apply(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]))
            delta, _ = delta_since(grid, 0, "r1", "m1", next(seq), 0)
            with planner.lock:
                planner.handle(inbound("grid_delta", keys.grid_delta_key("r1"), delta))
            while (arrived := commands.take(timeout=1.0)) is not None:
                command = codec.decode(arrived.payload, DriveCommand)
                if command.stamp_ns == delta.stamp_ns:
                    return command.source
            return None

        deadline = time.monotonic() + 30.0
        odometry_and_watch(0.01)
        while delta_command() != "vfh+":  # until the commands cross between the sessions
            assert time.monotonic() < deadline, "the planner never steered"
            odometry_and_watch(plan.pose.x + 0.01)
        gap_from = time.monotonic()
        x = plan.pose.x
        while time.monotonic() - gap_from < 3 * settings.stale_after_s:  # no deltas meanwhile
            x += 0.01  # odometry at 50 Hz, a watch after each sample
            raw.put(codec.encode(Odometry("r1", 1, time.time_ns(), "odom", x, 0.0, 0.0, 0.0, 0.0)))
            time.sleep(0.02)
            with planner.lock:
                planner.watch()
            # a steady odometry stream is never judged stale, whatever the deltas do
            assert time.monotonic() - plan.odom_at <= settings.stale_after_s
        assert delta_command() == "vfh+"


def next_on(heard: Inbox[Inbound], topic: str, timeout: float) -> Inbound | None:
    """The next message heard on ``topic`` within ``timeout`` seconds, passing over the
    others (a histogram of an earlier cycle may still be in flight)."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        arrived = heard.take(timeout=left)
        if arrived is not None and arrived.topic == topic:
            return arrived
    return None


def test_the_polar_histogram_waits_for_the_service_thread_after_the_command() -> None:
    """A cycle puts its command at once; its polar histogram (as much work as a command)
    is left for the service's thread, which puts it after OFF_PATH_DELAY_S, numbered as
    the command and computed from the cycle's pose."""
    with planner_beside("monitor", histogram_hz=100.0) as (planner, monitor, grid):
        heard: Inbox[Inbound] = Inbox()
        monitor.subscribe(keys.drive_cmd_key("r1"), "drive_cmd", heard)
        monitor.subscribe(keys.vfh_histogram_key("r1"), "vfh_histogram", heard)
        seq = iter(range(1, 1_000_000))

        def cycle() -> DriveCommand | None:
            odom = Odometry("r1", 1, time.time_ns(), "odom", 0.0, 0.0, 0.0, 0.0, 0.0)
            grid.apply(np.array([0.0]), np.array([0.0]), np.array([0.0]), np.array([1.0]))
            delta, _ = delta_since(grid, 0, "r1", "m1", next(seq), 0)
            with planner.lock:
                planner.handle(inbound("odometry", keys.odom_key("r1"), odom))
                planner.handle(inbound("grid_delta", keys.grid_delta_key("r1"), delta))
            arrived = next_on(heard, "drive_cmd", timeout=1.0)
            return None if arrived is None else codec.decode(arrived.payload, DriveCommand)

        def histograms_heard(within_s: float) -> list[PolarHistogram]:
            until = time.monotonic() + within_s
            found: list[PolarHistogram] = []
            while (arrived := next_on(heard, "vfh_histogram", until - time.monotonic())) is not None:
                found.append(codec.decode(arrived.payload, PolarHistogram))
            return found

        deadline = time.monotonic() + 30.0
        while (command := cycle()) is None or command.source != "vfh+":  # the sessions find each other
            assert time.monotonic() < deadline, "the planner never steered"
            with planner.lock:
                planner.off_path()
        assert planner.off_path_due() and "r1" in planner.histograms_due
        # the command came alone: no histogram of its cycle yet (earlier cycles' may land)
        assert command.seq not in [h.seq for h in histograms_heard(0.2)]
        with planner.lock:
            planner.off_path()
        assert not planner.off_path_due()
        deadline = time.monotonic() + 10.0
        while True:
            arrived = next_on(heard, "vfh_histogram", deadline - time.monotonic())
            assert arrived is not None, "the service thread's histogram never came"
            histogram = codec.decode(arrived.payload, PolarHistogram)
            if histogram.seq == command.seq:
                break
            assert histogram.seq < command.seq  # only an earlier cycle's may come first
        assert (histogram.steer_rad, histogram.speed_mps) == (command.heading_rad, command.speed_mps)
