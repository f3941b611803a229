"""Key expressions: construction, validation, wildcards and parsing back."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.wire import keys
from himm.wire.keys import (
    ALL_ROBOTS,
    ALL_SERVICES,
    TOPICS,
    ParsedKey,
    alive_key,
    drive_cmd_key,
    drive_state_key,
    goal_key,
    grid_coalesced_delta_key,
    grid_coalesced_snapshot_key,
    grid_delta_key,
    grid_snapshot_key,
    odom_key,
    parse_key,
    robot_from_key,
    sonar_scan_key,
    status_key,
    validate_robot_id,
    validate_service,
    vfh_histogram_key,
)
from himm.wire.messages import MESSAGE_TYPES

ROBOT_KEYS = {
    "sonar_scan": (sonar_scan_key, "himm/{}/sonar/scan"),
    "odometry": (odom_key, "himm/{}/odom"),
    "grid_delta": (grid_delta_key, "himm/{}/grid/delta"),
    "grid_snapshot": (grid_snapshot_key, "himm/{}/grid/snapshot"),
    "grid_coalesced_delta": (grid_coalesced_delta_key, "himm/{}/grid/coalesced/delta"),
    "grid_coalesced_snapshot": (grid_coalesced_snapshot_key, "himm/{}/grid/coalesced/snapshot"),
    "vfh_histogram": (vfh_histogram_key, "himm/{}/vfh/histogram"),
    "drive_cmd": (drive_cmd_key, "himm/{}/drive/cmd"),
    "drive_state": (drive_state_key, "himm/{}/drive/state"),
    "goal": (goal_key, "himm/{}/goal"),
}

BAD_ROBOTS = [
    "",
    "a/b",
    "a*",
    "*a",
    "**",
    "a$b",
    "a?",
    "a#",
    "a b",
    " a",
    "x" * 65,
    "caf\u00e9",
    "r1\n",  # `$` in a regex would let this through; fullmatch must not
    "r.1",
    "r:1",
]
BAD_SERVICES = ["", "Mapper", "map_per", "a" * 33, "a/b", "a*", "vfh planner", "m\n", "**"]

robot_ids = st.from_regex(r"[A-Za-z0-9_-]{1,64}", fullmatch=True)
services = st.from_regex(r"[a-z0-9-]{1,32}", fullmatch=True)


@pytest.mark.parametrize("topic", sorted(ROBOT_KEYS))
def test_robot_keys(topic: str) -> None:
    func, pattern = ROBOT_KEYS[topic]
    assert func("carmel") == pattern.format("carmel")
    assert func(ALL_ROBOTS) == pattern.format("*")
    assert TOPICS[topic].template.format(robot="carmel") == func("carmel")


def test_service_keys() -> None:
    assert status_key("carmel", "mapper") == "himm/carmel/status/mapper"
    assert alive_key("carmel", "vfh-planner") == "himm/carmel/alive/vfh-planner"
    assert status_key(ALL_ROBOTS, ALL_SERVICES) == "himm/*/status/*"
    assert alive_key(ALL_ROBOTS, "mapper") == "himm/*/alive/mapper"
    assert TOPICS["status"].template.format(robot="r", service="s") == status_key("r", "s")
    assert keys.ALIVE_TEMPLATE.format(robot="r", service="s") == alive_key("r", "s")


def test_grid_delta_wildcard_example() -> None:
    assert grid_delta_key("*") == "himm/*/grid/delta"


@pytest.mark.parametrize("robot", BAD_ROBOTS + [42, None])
def test_bad_robot_ids_are_rejected_by_name(robot: object) -> None:
    for func, _ in ROBOT_KEYS.values():
        with pytest.raises(ValueError, match="invalid robot id") as info:
            func(robot)  # type: ignore[arg-type]
        assert repr(robot) in str(info.value)
    with pytest.raises(ValueError, match="invalid robot id"):
        status_key(robot, "mapper")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="invalid robot id"):
        validate_robot_id(robot)  # type: ignore[arg-type]


@pytest.mark.parametrize("service", BAD_SERVICES + [7])
def test_bad_services_are_rejected_by_name(service: object) -> None:
    with pytest.raises(ValueError, match="invalid service name") as info:
        status_key("carmel", service)  # type: ignore[arg-type]
    assert repr(service) in str(info.value)
    with pytest.raises(ValueError, match="invalid service name"):
        alive_key("carmel", service)  # type: ignore[arg-type]


def test_validators() -> None:
    assert validate_robot_id("x" * 64) == "x" * 64
    assert validate_robot_id("A-b_9") == "A-b_9"
    with pytest.raises(ValueError):
        validate_robot_id("*")
    assert validate_robot_id("*", allow_wildcard=True) == "*"
    assert validate_service("vfh-planner") == "vfh-planner"
    with pytest.raises(ValueError):
        validate_service("*")
    assert validate_service("*", allow_wildcard=True) == "*"


@settings(max_examples=200, deadline=None)
@given(robot=robot_ids, service=services)
def test_parse_inverts_every_key(robot: str, service: str) -> None:
    for topic, (func, _) in ROBOT_KEYS.items():
        assert parse_key(func(robot)) == ParsedKey(robot, topic, None)
        assert robot_from_key(func(robot)) == robot
    assert parse_key(status_key(robot, service)) == ParsedKey(robot, "status", service)
    assert parse_key(alive_key(robot, service)) == ParsedKey(robot, "alive", service)


def test_fleet_wide_service_keys_parse_to_star() -> None:
    assert parse_key("himm/*/status/mapper") == ParsedKey("*", "status", "mapper")
    assert robot_from_key("himm/*/alive/mapper") == "*"


@pytest.mark.parametrize(
    "key",
    [
        "",
        "himm",
        "himm/carmel",
        "himm/carmel/",
        "foo/carmel/odom",
        "HIMM/carmel/odom",
        "/himm/carmel/odom",
        "himm/carmel/odom/",
        "himm/carmel/odom/extra",
        "himm/carmel/teleport",
        "himm/carmel/grid",
        "himm/carmel/grid/snapshots",
        "himm/carmel/drive",
        "himm/carmel/drive/states",
        "himm/*/odom",  # wildcard robot: not concrete
        "himm/**/odom",
        "himm//odom",
        "himm/a b/odom",
        "himm/carmel/status",
        "himm/carmel/status/*",
        "himm/carmel/status/Mapper",
        "himm/carmel/status/{service}",
        "himm/carmel/alive/a/b",
        "himm/{robot}/odom",
    ],
)
def test_non_himm_keys_are_rejected(key: str) -> None:
    with pytest.raises(ValueError, match="not a himm key"):
        robot_from_key(key)


def test_non_string_key_is_rejected() -> None:
    with pytest.raises(ValueError, match="not a himm key"):
        robot_from_key(None)  # type: ignore[arg-type]


def test_topics_table() -> None:
    assert set(TOPICS) == {
        "sonar_scan",
        "odometry",
        "grid_delta",
        "grid_snapshot",
        "grid_coalesced_delta",
        "grid_coalesced_snapshot",
        "vfh_histogram",
        "drive_cmd",
        "goal",
        "goal_active",
        "status",
        "sim_truth",
        "drive_state",
    }
    classes = {topic.message for topic in TOPICS.values()}  # goal and goal_active share himm.goal
    assert sorted(c.__name__ for c in classes) == sorted(c.__name__ for c in MESSAGE_TYPES)
    for name, (template, message) in TOPICS.items():
        assert template.startswith("himm/{robot}/"), name
        assert message in MESSAGE_TYPES
    templates = [topic.template for topic in TOPICS.values()] + [keys.ALIVE_TEMPLATE]
    assert len(set(templates)) == len(templates)
