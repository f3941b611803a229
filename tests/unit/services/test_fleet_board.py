"""The archive's fleet board: drive states from the drive gateways' robot states on a
simulated clock; the path and every table bounded; the bus side subscribes to robot
states, not to odometry, commands or truth; the stack's counters exposed to Prometheus
with service and robot labels."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import given, settings
from hypothesis import strategies as st
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.parser import text_string_to_metric_families

from himm.wire import keys
from himm.wire.codec import decode, encode
from himm.wire.messages import MAX_COMMAND_AGE_S, Goal, Message, RobotState, ServiceStatus
from himm_services.archive import fleet
from himm_services.archive.fleet import FleetBoard
from himm_services.archive.fleet_worker import FleetWorker
from himm_services.archive.metrics import StackCollector, stack_metric_name
from himm_services.runtime.bus import Counters, Inbound


def state(
    x: float = 1.0,
    speed: float = 0.5,
    source: str = "vfh+",
    command_speed: float = 0.5,
    age: float = 0.05,
    watchdog: bool = False,
    collided: str | None = None,
    robot: str = "r1",
) -> RobotState:
    return RobotState(
        robot, 1, 1_000, "odom", x, 2.0, 0.25, speed, source, 1 if source else 0, command_speed, age,
        watchdog, collided is not None, collided or "",
    )  # fmt: skip


def status(service: str, robot: str, counters: dict[str, int], state: str = "ok") -> ServiceStatus:
    return ServiceStatus(robot, service, 1, state, "", counters)


def test_a_robot_never_heard_of_is_none_and_one_without_a_state_has_no_data() -> None:
    board = FleetBoard()
    assert board.robot("r1", 0.0) is None
    board.on_goal(Goal("r1", 5, "map", 3.0, 4.0, 0.3), 0.0)
    view = board.robot("r1", 0.0)
    assert view is not None and view.goal is not None and (view.goal.x_m, view.goal.y_m) == (3.0, 4.0)
    assert view.drive_state == "no_data" and view.pose is None and "never" in view.drive_detail


def test_drive_states_follow_the_robot_state() -> None:
    board = FleetBoard()
    board.on_robot_state(
        state(speed=0.0, source="", command_speed=0.0, age=MAX_COMMAND_AGE_S, watchdog=True), 9.0
    )
    idle = board.robot("r1", 9.0)
    assert (
        idle is not None
        and idle.drive_state == "watchdog_stop"
        and idle.drive_detail == "no drive command yet"
    )
    board.on_robot_state(state(1.0), 10.0)
    view = board.robot("r1", 10.1)
    assert view is not None and view.drive_state == "driving" and "vfh+" in view.drive_detail
    assert view.pose is not None and (view.pose.x_m, view.pose.yaw_rad, view.speed_mps) == (1.0, 0.25, 0.5)
    assert view.pose.frame_id == "odom" and view.last_update_s == 10.0
    # Accelerating from a stand: still 0 m/s, but commanded to move.
    board.on_robot_state(state(1.0, speed=0.0), 10.2)
    assert board.robot("r1", 10.2).drive_state == "driving"  # type: ignore[union-attr]
    board.on_robot_state(state(1.0, speed=0.0, source="arrived", command_speed=0.0), 11.0)
    assert board.robot("r1", 11.2).drive_state == "arrived"  # type: ignore[union-attr]
    board.on_robot_state(state(1.0, speed=0.0, source="waiting", command_speed=0.0), 12.0)
    stopped = board.robot("r1", 12.1)
    assert stopped is not None and (stopped.drive_state, stopped.drive_detail) == ("stopped", "no goal")
    board.on_robot_state(state(1.0, speed=0.0, source="stale", command_speed=0.0), 12.2)
    assert board.robot("r1", 12.2).drive_detail == "the map is stale"  # type: ignore[union-attr]
    # Commands stop: the gateway says its watchdog has stopped the robot (still braking).
    board.on_robot_state(state(1.0, speed=0.3, age=0.4, watchdog=True), 13.0)
    braking = board.robot("r1", 13.1)
    assert braking is not None and braking.drive_state == "watchdog_stop"
    assert (
        braking.drive_detail == "no drive command for 0.5 s, braking" and "vfh+" not in braking.drive_detail
    )
    # States stop: 2 s later nothing is known of the drive.
    assert board.robot("r1", 13.0 + fleet.STATE_STALE_S - 0.01).drive_state == "watchdog_stop"  # type: ignore[union-attr]
    gone = board.robot("r1", 13.0 + fleet.STATE_STALE_S + 0.01)
    assert gone is not None and gone.drive_state == "no_data" and "2.0 s ago" in gone.drive_detail
    assert gone.pose is not None  # the last pose is still shown
    board.on_robot_state(state(1.0, collided="person"), 20.0)
    collided = board.robot("r1", 20.0)
    assert collided is not None and collided.drive_state == "collided" and "person" in collided.drive_detail
    board.on_robot_state(state(1.0, collided=""), 20.2)  # a collision with nothing named
    assert "something" in board.robot("r1", 20.2).drive_detail  # type: ignore[union-attr]
    board.on_robot_state(state(1.0), 20.4)  # the simulator was reset
    assert board.robot("r1", 20.4).drive_state == "driving"  # type: ignore[union-attr]


def test_the_path_keeps_a_point_per_5_cm_and_at_most_its_bound() -> None:
    board = FleetBoard()
    for i in range(fleet.PATH_POINTS * 2):
        board.on_robot_state(state(i / 64), i / 5)  # 1/64 m steps (exact): every fourth is kept
    path = board.robot("r1", 0.0).path  # type: ignore[union-attr]
    assert len(path) == fleet.PATH_POINTS * 2 // 4
    assert all(math.dist(a, b) >= fleet.PATH_SPACING_M - 1e-9 for a, b in zip(path, path[1:], strict=False))
    for i in range(fleet.PATH_POINTS * 10):
        board.on_robot_state(state(i * 0.1), i / 5)  # 0.5 m/s at 5 Hz: every state is a point
    path = board.robot("r1", 0.0).path  # type: ignore[union-attr]
    assert len(path) == fleet.PATH_POINTS and path[-1][0] == (fleet.PATH_POINTS * 10 - 1) * 0.1


def test_forged_robots_and_services_cost_a_bounded_table() -> None:
    board = FleetBoard(max_robots=3, max_statuses=2)
    for i in range(10):
        board.on_robot_state(state(robot=f"x{i}"), 0.0)
        board.on_status(status(f"s{i}", "r1", {"n": i}), 0.0)
    assert board.robot_ids() == ["x0", "x1", "x2"] and len(board.statuses()) == 2
    assert board.refused == 7 + 8
    board.on_status(status("s0", "r1", {"n": 99}), 1.0)  # a known one is still updated
    assert board.statuses()[0].counters == {"n": 99}


class FakeBus:
    """What the fleet worker uses of a bus: subscriptions (kept), decoding, counters."""

    def __init__(self) -> None:
        self.counters = Counters()
        self.subscriptions: list[tuple[str, str, float]] = []

    def subscribe(self, key: str, topic: str, inbox: object, min_interval_s: float = 0.0) -> None:
        self.subscriptions.append((key, topic, min_interval_s))

    def decode(self, inbound: Inbound, cls: type[Any]) -> Any:
        try:
            message = decode(inbound.payload, cls)
        except ValueError:
            self.counters.add(f"malformed_{inbound.topic}")
            return None
        self.counters.add(f"received_{inbound.topic}")
        return message


def inbound(topic: str, key: str, message: Message | bytes) -> Inbound:
    return Inbound(topic, key, message if isinstance(message, bytes) else encode(message), 0)


def test_the_worker_takes_robot_states_not_odometry_commands_or_truth() -> None:
    bus, board = FakeBus(), FleetBoard()
    worker = FleetWorker(bus, board)  # type: ignore[arg-type]
    worker.start()
    try:
        subscribed = {key for key, _, _ in bus.subscriptions}
        assert subscribed == {
            keys.drive_state_key("*"),
            keys.goal_key("*"),
            keys.goal_active_key("*"),
            keys.status_key("*", "*"),
        }
        assert all(interval == 0.0 for _, _, interval in bus.subscriptions)  # 5 Hz: nothing to thin
    finally:
        worker.stop()
    worker.handle(inbound("drive_state", keys.drive_state_key("r1"), state(3.0)), 5.0)
    view = board.robot("r1", 5.0)
    assert (
        view is not None and view.pose is not None and view.pose.x_m == 3.0 and view.drive_state == "driving"
    )
    # A state filed under another robot's key is dropped and counted; garbage too.
    worker.handle(inbound("drive_state", keys.drive_state_key("r2"), state(9.0)), 6.0)
    worker.handle(inbound("drive_state", keys.drive_state_key("r1"), b"\xc1"), 6.0)
    counts = bus.counters.snapshot()
    assert counts["fleet_key_mismatch"] == 1 and counts["malformed_drive_state"] == 1
    assert board.robot_ids() == ["r1"] and board.robot("r1", 6.0).pose.x_m == 3.0  # type: ignore[union-attr]
    worker.handle(
        inbound("goal_active", keys.goal_active_key("r1"), Goal("r1", 1, "map", 4.0, 5.0, 0.3)), 7.0
    )
    assert board.robot("r1", 7.0).goal.x_m == 4.0  # type: ignore[union-attr]


def test_the_staleness_bound_is_two_seconds() -> None:
    assert fleet.STATE_STALE_S == 2.0


def scrape(board: FleetBoard) -> dict[str, dict[tuple[str, str], float]]:
    registry = CollectorRegistry()
    registry.register(StackCollector(board.statuses, stale_s=5.0, clock=lambda: 1.0))
    text = generate_latest(registry).decode()
    out: dict[str, dict[tuple[str, str], float]] = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            labels = (sample.labels["service"], sample.labels["robot"])
            out.setdefault(sample.name, {})[labels] = sample.value
    return out


def test_every_services_counters_are_exposed_with_service_and_robot_labels() -> None:
    board = FleetBoard()
    board.on_status(status("mapper", "r1", {"received_sonar_scan": 120, "deltas_published": 7}), 0.0)
    board.on_status(status("planner", "r1", {"received_odometry": 500}, state="degraded"), 0.0)
    board.on_status(status("archive", "*", {"versions_written": 3, "odd-name.x": 1}), 0.0)
    metrics = scrape(board)
    assert metrics["himm_received_sonar_scan"] == {("mapper", "r1"): 120.0}
    assert metrics["himm_deltas_published"] == {("mapper", "r1"): 7.0}
    assert metrics["himm_versions_written"] == {("archive", "*"): 3.0}
    assert metrics["himm_odd_name_x"] == {("archive", "*"): 1.0}
    up = metrics["himm_service_up"]
    assert up[("mapper", "r1")] == 1.0 and up[("planner", "r1")] == 0.0  # degraded is not up
    assert set(metrics["himm_service_status_age_seconds"]) == {
        ("mapper", "r1"),
        ("planner", "r1"),
        ("archive", "*"),
    }


@settings(max_examples=200, deadline=None)
@given(st.text(min_size=1, max_size=64))
def test_any_counter_name_gives_a_valid_metric_name(name: str) -> None:
    metric = stack_metric_name(name)
    assert metric.startswith("himm_") and all(c.isascii() and (c.isalnum() or c == "_") for c in metric)
    board = FleetBoard()
    board.on_status(status("mapper", "r1", {name: 1}), 0.0)
    assert scrape(board)[metric] == {("mapper", "r1"): 1.0}


def test_the_goal_shown_is_the_planners_once_it_answers() -> None:
    board = FleetBoard()
    board.on_active_goal(Goal("r1", 1, "map", 9.0, 9.0, 0.3), 0.0)  # the course's, announced
    assert (board.robot("r1", 0.0).goal.x_m) == 9.0  # type: ignore[union-attr]
    board.on_goal(Goal("r1", 2, "map", 3.0, 3.0, 0.3), 1.0)  # asked for: shown until answered
    assert board.robot("r1", 1.0).goal.x_m == 3.0  # type: ignore[union-attr]
    board.on_active_goal(Goal("r1", 2, "map", 3.0, 3.0, 0.3), 1.01)  # accepted
    assert board.robot("r1", 1.01).goal.x_m == 3.0  # type: ignore[union-attr]
    board.on_goal(Goal("r1", 3, "map", 5000.0, 0.0, 0.3), 2.0)  # too far: the planner refuses it
    board.on_active_goal(Goal("r1", 2, "map", 3.0, 3.0, 0.3), 2.9)  # and keeps announcing its own
    assert board.robot("r1", 2.9).goal.x_m == 3.0  # type: ignore[union-attr]
