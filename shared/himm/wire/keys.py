"""Zenoh key expressions of the himm topics.

Every key is ``himm/{robot}/...``; see :data:`TOPICS` for the message topics and
:data:`ALIVE_TEMPLATE` for the liveliness tokens. A robot id is 1..64 of
``[A-Za-z0-9_-]`` and a service name 1..32 of ``[a-z0-9-]``, so neither can
contain a key separator ('/') or a zenoh wildcard or special character ('*', '$',
'?', '#'). The key functions validate their arguments and raise ``ValueError``
naming a bad one; passing :data:`ALL_ROBOTS` (or :data:`ALL_SERVICES`) gives the
wildcard key expression a subscriber uses for every robot (or service), e.g.
``grid_delta_key(ALL_ROBOTS) == "himm/*/grid/delta"``.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import NamedTuple

from himm.wire.messages import (
    ALL_ROBOTS,
    ID_PATTERN,
    SERVICE_PATTERN,
    DriveCommand,
    Goal,
    GridDelta,
    GridSnapshot,
    Message,
    Odometry,
    PolarHistogram,
    RobotState,
    ServiceStatus,
    SimTruth,
    SonarScan,
)

__all__ = [
    "ALIVE_TEMPLATE",
    "ALL_ROBOTS",
    "ALL_SERVICES",
    "PREFIX",
    "TOPICS",
    "ParsedKey",
    "Topic",
    "alive_key",
    "drive_cmd_key",
    "drive_state_key",
    "goal_active_key",
    "goal_key",
    "grid_coalesced_delta_key",
    "grid_coalesced_snapshot_key",
    "grid_delta_key",
    "grid_snapshot_key",
    "odom_key",
    "parse_key",
    "robot_from_key",
    "sim_truth_key",
    "sonar_scan_key",
    "status_key",
    "validate_robot_id",
    "validate_service",
    "vfh_histogram_key",
]

PREFIX = "himm"

#: Wildcard service name: ``status_key(ALL_ROBOTS, ALL_SERVICES) == "himm/*/status/*"``.
ALL_SERVICES = "*"


class Topic(NamedTuple):
    """A message topic: its key template (``{robot}``, ``{service}`` placeholders) and class."""

    template: str
    message: type[Message]


#: Topic name -> (key template, message class). The grid snapshots are queryables:
#: a get on the key is answered with the GridSnapshot chunks of one snapshot, one
#: reply each. A grid has two delta streams, each with its snapshot: a delta after every
#: scan, and the coalesced one (at most one a period; :mod:`himm.mapping.streams`).
TOPICS: Mapping[str, Topic] = MappingProxyType(
    {
        "sonar_scan": Topic(f"{PREFIX}/{{robot}}/sonar/scan", SonarScan),
        "odometry": Topic(f"{PREFIX}/{{robot}}/odom", Odometry),
        "grid_delta": Topic(f"{PREFIX}/{{robot}}/grid/delta", GridDelta),
        "grid_snapshot": Topic(f"{PREFIX}/{{robot}}/grid/snapshot", GridSnapshot),
        "grid_coalesced_delta": Topic(f"{PREFIX}/{{robot}}/grid/coalesced/delta", GridDelta),
        "grid_coalesced_snapshot": Topic(f"{PREFIX}/{{robot}}/grid/coalesced/snapshot", GridSnapshot),
        "vfh_histogram": Topic(f"{PREFIX}/{{robot}}/vfh/histogram", PolarHistogram),
        "drive_cmd": Topic(f"{PREFIX}/{{robot}}/drive/cmd", DriveCommand),
        "goal": Topic(f"{PREFIX}/{{robot}}/goal", Goal),
        "goal_active": Topic(f"{PREFIX}/{{robot}}/goal/active", Goal),
        "status": Topic(f"{PREFIX}/{{robot}}/status/{{service}}", ServiceStatus),
        "sim_truth": Topic(f"{PREFIX}/{{robot}}/sim/truth", SimTruth),
        "drive_state": Topic(f"{PREFIX}/{{robot}}/drive/state", RobotState),
    }
)

#: Liveliness token of a running service (no payload).
ALIVE_TEMPLATE = f"{PREFIX}/{{robot}}/alive/{{service}}"


def validate_robot_id(robot: str, *, allow_wildcard: bool = False) -> str:
    """``robot`` if it is a valid robot id (or ``"*"`` when allow_wildcard); else ValueError."""
    if allow_wildcard and robot == ALL_ROBOTS:
        return robot
    if not isinstance(robot, str) or ID_PATTERN.fullmatch(robot) is None:
        wildcard = " (or '*')" if allow_wildcard else ""
        raise ValueError(f"invalid robot id {robot!r}: must match ^{ID_PATTERN.pattern}${wildcard}")
    return robot


def validate_service(service: str, *, allow_wildcard: bool = False) -> str:
    """``service`` if it is a valid service name (or ``"*"`` if allow_wildcard); else ValueError."""
    if allow_wildcard and service == ALL_SERVICES:
        return service
    if not isinstance(service, str) or SERVICE_PATTERN.fullmatch(service) is None:
        wildcard = " (or '*')" if allow_wildcard else ""
        raise ValueError(
            f"invalid service name {service!r}: must match ^{SERVICE_PATTERN.pattern}${wildcard}"
        )
    return service


def _key(topic: str, robot: str, service: str | None = None) -> str:
    robot = validate_robot_id(robot, allow_wildcard=True)
    if service is None:
        return TOPICS[topic].template.format(robot=robot)
    service = validate_service(service, allow_wildcard=True)
    return TOPICS[topic].template.format(robot=robot, service=service)


def sonar_scan_key(robot: str) -> str:
    """``himm/{robot}/sonar/scan``: SonarScan messages."""
    return _key("sonar_scan", robot)


def odom_key(robot: str) -> str:
    """``himm/{robot}/odom``: Odometry messages."""
    return _key("odometry", robot)


def grid_delta_key(robot: str) -> str:
    """``himm/{robot}/grid/delta``: GridDelta messages."""
    return _key("grid_delta", robot)


def grid_snapshot_key(robot: str) -> str:
    """``himm/{robot}/grid/snapshot``: the queryable answering with GridSnapshot chunks."""
    return _key("grid_snapshot", robot)


def grid_coalesced_delta_key(robot: str) -> str:
    """``himm/{robot}/grid/coalesced/delta``: GridDelta messages of the coalesced stream."""
    return _key("grid_coalesced_delta", robot)


def grid_coalesced_snapshot_key(robot: str) -> str:
    """``himm/{robot}/grid/coalesced/snapshot``: the queryable answering with the coalesced
    stream's GridSnapshot chunks."""
    return _key("grid_coalesced_snapshot", robot)


def vfh_histogram_key(robot: str) -> str:
    """``himm/{robot}/vfh/histogram``: PolarHistogram messages."""
    return _key("vfh_histogram", robot)


def drive_cmd_key(robot: str) -> str:
    """``himm/{robot}/drive/cmd``: DriveCommand messages."""
    return _key("drive_cmd", robot)


def drive_state_key(robot: str) -> str:
    """``himm/{robot}/drive/state``: RobotState messages (the drive gateway's summary)."""
    return _key("drive_state", robot)


def goal_key(robot: str) -> str:
    """``himm/{robot}/goal``: Goal messages."""
    return _key("goal", robot)


def goal_active_key(robot: str) -> str:
    """``himm/{robot}/goal/active``: the Goal the planner drives to (it may refuse a goal)."""
    return _key("goal_active", robot)


def sim_truth_key(robot: str) -> str:
    """``himm/{robot}/sim/truth``: SimTruth messages (simulator only)."""
    return _key("sim_truth", robot)


def status_key(robot: str, service: str) -> str:
    """``himm/{robot}/status/{service}``: ServiceStatus messages."""
    return _key("status", robot, service)


def alive_key(robot: str, service: str) -> str:
    """``himm/{robot}/alive/{service}``: the liveliness token of a running service."""
    robot = validate_robot_id(robot, allow_wildcard=True)
    service = validate_service(service, allow_wildcard=True)
    return ALIVE_TEMPLATE.format(robot=robot, service=service)


class ParsedKey(NamedTuple):
    """A concrete himm key taken apart: robot id, topic name ("alive" for liveliness
    tokens) and the service name for status and alive keys (else None)."""

    robot: str
    topic: str
    service: str | None


# Key segments after the robot id -> topic name, for the fixed keys; and the segment
# before "{service}" -> topic name, for the per-service keys.
_TEMPLATES = {name: topic.template for name, topic in TOPICS.items()} | {"alive": ALIVE_TEMPLATE}
_SUFFIXES: dict[tuple[str, ...], str] = {
    tuple(t.split("/")[2:]): name for name, t in _TEMPLATES.items() if "{service}" not in t
}
_SERVICE_SUFFIXES: dict[str, str] = {
    t.split("/")[2]: name for name, t in _TEMPLATES.items() if t.endswith("/{service}")
}


def parse_key(key: str) -> ParsedKey:
    """Robot, topic and service of a concrete himm key; ValueError if it is not one.

    Wildcards are not concrete: ``parse_key("himm/*/odom")`` and
    ``parse_key("himm/r1/status/*")`` are errors. The one exception is the robot
    ``"*"`` of a status or alive key, which is where a service serving every robot
    publishes (``ServiceStatus.robot_id == "*"``): ``parse_key("himm/*/status/mapper")``
    gives ``ParsedKey("*", "status", "mapper")``.
    """
    parts = key.split("/") if isinstance(key, str) else []
    if len(parts) < 3 or parts[0] != PREFIX:
        raise ValueError(f"not a himm key: {key!r}")
    robot, rest = parts[1], tuple(parts[2:])
    topic = _SUFFIXES.get(rest)
    service = None
    if topic is None and len(rest) == 2:
        topic, service = _SERVICE_SUFFIXES.get(rest[0]), rest[1]
    if topic is None:
        raise ValueError(f"not a himm key: {key!r} (unknown topic {'/'.join(rest)!r})")
    # A service serving every robot publishes its status (robot_id "*") and liveliness
    # token under robot "*"; those are the only keys where "*" stands for a robot.
    fleet_wide = robot == ALL_ROBOTS and service is not None
    if not fleet_wide and ID_PATTERN.fullmatch(robot) is None:
        raise ValueError(f"not a himm key: {key!r} (invalid robot id {robot!r})")
    if service is not None and SERVICE_PATTERN.fullmatch(service) is None:
        raise ValueError(f"not a himm key: {key!r} (invalid service name {service!r})")
    return ParsedKey(robot, topic, service)


def robot_from_key(key: str) -> str:
    """The robot id in a concrete himm key, e.g. ``"r1"`` from ``"himm/r1/grid/delta"``.

    Raises ValueError if ``key`` is not a himm key (see :func:`parse_key`); returns
    ``"*"`` for the status and alive keys of a service serving every robot.
    """
    return parse_key(key).robot
