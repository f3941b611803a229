"""The planner service's replica after an outage longer than its window: it asks for a
snapshot at once and takes a newer one; a forged delta far ahead costs one query and
no resync."""

from __future__ import annotations

import time

import numpy as np

from conftest import free_port
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since, snapshot_of
from himm.wire import codec, keys
from himm.wire.messages import GridDelta
from himm_services.planner.service import Planner, PlannerSettings
from himm_services.runtime.bus import Bus, Inbound, Inbox


def delta_inbound(delta: GridDelta) -> Inbound:
    return Inbound("grid_delta", keys.grid_delta_key("r1"), codec.encode(delta), time.monotonic_ns())


def test_a_planner_that_missed_more_than_its_window_asks_for_a_snapshot_and_catches_up() -> None:
    settings = PlannerSettings(
        zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{free_port()}"], zenoh_insecure=True, robots=["r1"]
    )
    with Bus(settings, "planner") as bus:
        planner = Planner(settings, bus, Inbox())
        replica = planner.robots["r1"].replica
        grid, seq = HistogramGrid(), 0
        replica.on_snapshot(snapshot_of(grid, "r1", "m1", 0, 0))
        point = grid.checkpoint()

        def scan() -> GridDelta:
            nonlocal seq, point
            grid.apply(
                np.array([0.0]), np.array([0.0]), np.array([seq * 0.1]), np.array([1.0 + seq % 7 * 0.1])
            )
            seq += 1
            delta, point = delta_since(grid, point, "r1", "m1", seq, seq)
            return delta

        planner.handle(delta_inbound(scan()))
        assert replica.seq == 1
        for _ in range(replica.window + 10):
            scan()  # lost
        planner.handle(delta_inbound(scan()))
        assert replica.suspects_behind and replica.seq == 1
        queries = bus.counters.get("snapshot_queries")
        planner.watch()
        assert bus.counters.get("snapshot_queries") == queries + 1  # at once (no mapper here answers)
        # What the mapper's queryable would answer: its grid now.
        planner.on_snapshot(snapshot_of(grid, "r1", "m1", seq, seq))
        assert bus.counters.get("resyncs") == 1 and replica.seq == seq and replica.grid.same_as(grid)
        planner.handle(delta_inbound(scan()))
        assert replica.seq == seq and not replica.wants_snapshot

        # A forgery far ahead: one query, the answer is not newer, no resync, still synced.
        forged = GridDelta("r1", "m1", seq + 10_000, 0, "map", 0.1, [[0, 0]], [15])
        planner.handle(delta_inbound(forged))
        assert replica.suspects_behind
        planner.on_snapshot(snapshot_of(grid, "r1", "m1", seq, seq))
        assert bus.counters.get("resyncs") == 1 and not replica.wants_snapshot
        assert replica.grid.same_as(grid)
