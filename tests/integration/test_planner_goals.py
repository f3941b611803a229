"""The planner service refuses a goal no robot could mean, and keeps planning (and its goal)."""

from __future__ import annotations

import time

import numpy as np

from conftest import free_port
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since, snapshot_of
from himm.wire import codec, keys
from himm.wire.messages import Goal, Odometry
from himm_services.planner.service import Planner, PlannerSettings
from himm_services.runtime.bus import Bus, Inbound, Inbox


def inbound(topic: str, key: str, message) -> Inbound:
    return Inbound(topic, key, codec.encode(message), time.monotonic_ns())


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
