"""What live pictures draw over the grid: the robot's pose, recent path and goal from the
archive's fleet board (:mod:`himm_services.archive.fleet`), as a
:class:`himm.export.picture.Overlay`.

Frames: himm maps in the odometry frame (it does not localise: ``map`` -> ``odom`` is the
identity, REP-105), so the robot states' poses (the odometry's, frame ``odom``) and the
goals are drawn on the grid as they are.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from himm.export.picture import MAX_PATH_POINTS, Overlay
from himm_services.archive.fleet import FleetBoard


def fleet_overlays(
    fleet: FleetBoard, clock: Callable[[], float] = time.monotonic
) -> Callable[[str], Overlay | None]:
    """A function giving the robot's overlay from ``fleet`` (None before its first
    robot state); ``clock`` is the board's (monotonic seconds)."""

    def overlay(robot_id: str) -> Overlay | None:
        view = fleet.robot(robot_id, clock())
        if view is None or view.pose is None:
            return None
        p, goal = view.pose, view.goal
        return Overlay(
            (p.x_m, p.y_m, p.yaw_rad),
            tuple(view.path[-MAX_PATH_POINTS:]),
            (goal.x_m, goal.y_m) if goal is not None else None,
        )

    return overlay
