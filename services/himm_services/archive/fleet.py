"""The fleet board: what the archive knows of each robot beyond its map, and every
service's counters, from the bus messages the archive watches.

Pure: the :class:`FleetBoard` takes decoded messages and the caller's clock (seconds on
a monotonic clock) and holds, per robot, what its drive gateway's robot state
(``himm/{robot}/drive/state``, 5 Hz) says: pose and speed, the last drive command (its
source says what the planner did: a planner's name while driving, "arrived",
"waiting", "stale"), whether the gateway's watchdog holds the robot stopped, a
collision (the simulator's); its recent path (from those poses); its goal
(``himm/{robot}/goal``) and the goal the planner announces it drives to
(``goal/active``); and the last status of every service. From those,
:meth:`FleetBoard.drive_state` says what the robot's drive is doing. The bus side
(``fleet_worker``) feeds it; the REST API reads copies. Every table is bounded: a forged
robot id or service name costs at most one entry, and past the bounds new ones are
refused and counted, never stored.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

from himm.wire.messages import MAX_COMMAND_AGE_S, Goal, RobotState, ServiceStatus

DriveState = Literal["driving", "arrived", "collided", "watchdog_stop", "stopped", "no_data"]

#: A robot state older than this [s] (ten of the gateway's 5 Hz states missed) means
#: the board has no data on the robot's drive.
STATE_STALE_S = 2.0
#: The robot stands below this speed [m/s].
STANDING_MPS = 0.05
#: Path points are at least this far apart [m] ...
PATH_SPACING_M = 0.05
#: ... and at most this many are kept per robot (about 100 m of path at 5 cm).
PATH_POINTS = 2000
#: At most this many robots, and this many (service, robot) statuses, are tracked.
MAX_ROBOTS = 1024
MAX_STATUSES = 4096


@dataclass(frozen=True)
class Pose:
    """A robot's pose in ``frame_id`` (the odometry's, normally "odom"; REP-103/105: x
    forward/east, yaw counter-clockwise from +x) [m, m, rad], with the robot state's
    stamp [ns since the epoch]."""

    x_m: float
    y_m: float
    yaw_rad: float
    frame_id: str
    stamp_ns: int


@dataclass(frozen=True)
class GoalView:
    """The robot's last goal [m] in ``frame_id``, its tolerance [m] and stamp [ns]."""

    x_m: float
    y_m: float
    tolerance_m: float
    frame_id: str
    stamp_ns: int


@dataclass(frozen=True)
class StatusView:
    """The last status of one service for one robot (robot "*": for all robots)."""

    service: str
    robot_id: str
    state: str
    detail: str
    counters: dict[str, int]
    stamp_ns: int
    received_s: float


@dataclass(frozen=True)
class RobotFleetView:
    """A copy of what the board holds of one robot, with its drive state worked out."""

    robot_id: str
    pose: Pose | None
    speed_mps: float | None
    goal: GoalView | None
    drive_state: DriveState
    drive_detail: str
    path: list[tuple[float, float]]
    last_update_s: float | None


@dataclass
class _Robot:
    pose: Pose | None = None
    speed_mps: float | None = None
    state_s: float | None = None  # when the last robot state came [s]
    goal: GoalView | None = None  # the last goal asked for ...
    goal_s: float = -math.inf  # ... and when it came [s]
    active_goal: GoalView | None = None  # the one the planner says it drives to ...
    active_goal_s: float = -math.inf  # ... and when it said so [s]
    command_source: str = ""  # the last drive command the gateway applied ...
    command_speed: float = 0.0
    command_age_s: float = MAX_COMMAND_AGE_S  # ... its age when the state was sent [s]
    watchdog_stopped: bool = True
    collided_what: str | None = None
    path: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=PATH_POINTS))
    last_s: float | None = None


class FleetBoard:
    """Every robot's pose, path, goal and drive, and every service's last status.

    Thread-safe: one thread feeds it (``on_*``), any thread reads (``robot``,
    ``robot_ids``, ``statuses``); reads return copies.
    """

    def __init__(self, max_robots: int = MAX_ROBOTS, max_statuses: int = MAX_STATUSES) -> None:
        self._lock = threading.Lock()
        self._robots: dict[str, _Robot] = {}
        self._statuses: dict[tuple[str, str], StatusView] = {}
        self._max_robots = max_robots
        self._max_statuses = max_statuses
        #: Messages refused because a table was full.
        self.refused = 0

    # -- feeding
    def _entry(self, robot_id: str) -> _Robot | None:
        entry = self._robots.get(robot_id)
        if entry is None:
            if len(self._robots) >= self._max_robots:
                self.refused += 1
                return None
            entry = self._robots[robot_id] = _Robot()
        return entry

    def on_robot_state(self, state: RobotState, now_s: float) -> None:
        """The drive gateway's summary: pose [m, rad] and speed [m/s], the last command,
        the watchdog and any collision; the path grows by a point per 5 cm moved."""
        with self._lock:
            if (entry := self._entry(state.robot_id)) is None:
                return
            entry.pose = Pose(state.x_m, state.y_m, state.yaw_rad, state.frame_id, state.stamp_ns)
            entry.speed_mps = state.speed_mps
            entry.state_s = entry.last_s = now_s
            entry.command_source = state.command_source
            entry.command_speed = state.command_speed_mps
            entry.command_age_s = state.command_age_s
            entry.watchdog_stopped = state.watchdog_stopped
            entry.collided_what = (state.collision_what or "something") if state.collided else None
            point = (state.x_m, state.y_m)
            if not entry.path or math.dist(entry.path[-1], point) >= PATH_SPACING_M:
                entry.path.append(point)

    def on_goal(self, goal: Goal, now_s: float) -> None:
        with self._lock:
            if (entry := self._entry(goal.robot_id)) is None:
                return
            entry.goal = GoalView(goal.x_m, goal.y_m, goal.tolerance_m, goal.frame_id, goal.stamp_ns)
            entry.goal_s = entry.last_s = now_s

    def on_active_goal(self, goal: Goal, now_s: float) -> None:
        """The planner's word on the goal it drives to (it may have refused the last one asked)."""
        with self._lock:
            if (entry := self._entry(goal.robot_id)) is None:
                return
            entry.active_goal = GoalView(goal.x_m, goal.y_m, goal.tolerance_m, goal.frame_id, goal.stamp_ns)
            entry.active_goal_s = now_s

    def on_status(self, status: ServiceStatus, now_s: float) -> None:
        key = (status.service, status.robot_id)
        with self._lock:
            if key not in self._statuses and len(self._statuses) >= self._max_statuses:
                self.refused += 1
                return
            self._statuses[key] = StatusView(
                status.service,
                status.robot_id,
                status.state,
                status.detail,
                dict(status.counters),
                status.stamp_ns,
                now_s,
            )

    # -- reading
    def robot_ids(self) -> list[str]:
        with self._lock:
            return sorted(self._robots)

    def robot(self, robot_id: str, now_s: float) -> RobotFleetView | None:
        """A copy of the robot's entry, its drive state judged at ``now_s``; None if unseen."""
        with self._lock:
            entry = self._robots.get(robot_id)
            if entry is None:
                return None
            state, detail = drive_state(entry, now_s)
            return RobotFleetView(
                robot_id=robot_id,
                pose=entry.pose,
                speed_mps=entry.speed_mps,
                goal=entry.active_goal if entry.active_goal_s >= entry.goal_s else entry.goal,
                drive_state=state,
                drive_detail=detail,
                path=list(entry.path),
                last_update_s=entry.last_s,
            )

    def statuses(self) -> list[StatusView]:
        """The last status of every (service, robot), sorted by service then robot."""
        with self._lock:
            return [self._statuses[k] for k in sorted(self._statuses)]


def drive_state(entry: _Robot, now_s: float) -> tuple[DriveState, str]:
    """What the robot's drive does, and why, from the last robot state the board heard [s]."""
    if entry.state_s is None or now_s - entry.state_s > STATE_STALE_S:
        age = "never" if entry.state_s is None else f"{now_s - entry.state_s:.1f} s ago"
        return "no_data", f"last robot state: {age}"
    if entry.collided_what is not None:
        return "collided", f"collided with {entry.collided_what}"
    moving = (entry.speed_mps or 0.0) >= STANDING_MPS
    source = entry.command_source
    if entry.watchdog_stopped:
        if entry.command_age_s >= MAX_COMMAND_AGE_S and not source:
            why = "no drive command yet"
        else:
            why = f"no drive command for {entry.command_age_s + (now_s - entry.state_s):.1f} s"
        return "watchdog_stop", why + (", braking" if moving else "")
    if source == "arrived":
        return "arrived", "at the goal"
    if moving or entry.command_speed > 0:
        return "driving", f"commanded by {source}"
    return "stopped", {"waiting": "no goal", "stale": "the map is stale"}.get(source, source)
