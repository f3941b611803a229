"""Goal handling around a local planner: arrival, the global path, the carrot, the horizon.

The in-process harness and the planner service both drive through a
:class:`Navigator`, so they steer the same way whatever the planner:

* within ``goal_tolerance`` of the goal the robot has arrived (speed 0);
* farther than the global planner's look-ahead, and with ``global_path`` on, an A*
  path on the robot's own map is planned every ``replan_period`` (and for every new
  goal), and the planner steers for a *carrot* ``lookahead`` metres along it
  (:mod:`himm.planning.global_planner`); otherwise straight for the goal. A caller on a
  deadline (the planner service, between a scan and its command) may defer the periodic
  replan (``defer_replan``): the cycle steers along the path it has, and the caller runs
  :meth:`Navigator.replan` once the command is out. A new goal, or no path yet, is
  planned at once either way;
* cells farther than the goal plus the robot's radius are beyond the planner's
  horizon: they cannot block the way, and without this a goal beside a wall is
  unreachable.

Distances metres, angles radians (map frame), times seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from himm.mapping.grid import HistogramGrid
from himm.planning.global_planner import GlobalPlannerParams, carrot, plan_path
from himm.planning.protocol import Command, Planner, PlanRequest, Readings
from himm.sensing.poses import Pose

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class NavigatorParams:
    """Attributes:
    goal_tolerance: the goal is reached within this distance [m].
    robot_radius: body radius [m] (the planner's horizon reaches this far past the goal).
    global_path: steer for a carrot on an A* path instead of straight for the goal.
    global_planner: the A* path's parameters.
    """

    goal_tolerance: float = 0.3
    robot_radius: float = 0.40
    global_path: bool = True
    global_planner: GlobalPlannerParams = field(default_factory=GlobalPlannerParams)

    def __post_init__(self) -> None:
        for name in ("goal_tolerance", "robot_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")


class Navigator:
    """One robot's way to its goal through a local planner; :meth:`step` once per cycle."""

    def __init__(self, planner: Planner, params: NavigatorParams | None = None) -> None:
        self.planner = planner
        self.params = params if params is not None else NavigatorParams()
        self.path: FloatArray | None = None
        self.target: tuple[float, float] | None = None  # what the planner last steered for
        self._planned_at = -math.inf
        self._planned_for: tuple[float, float] | None = None
        self.replans = 0
        #: A periodic replan was due in a cycle that deferred it: call :meth:`replan`.
        self.replan_wanted = False

    def step(
        self,
        grid: HistogramGrid,
        pose: Pose,
        goal: tuple[float, float],
        heading: float,
        speed: float,
        now: float,
        dt: float,
        readings: Readings | None = None,
        defer_replan: bool = False,
    ) -> Command:
        """Plan one cycle toward ``goal`` [m] at time ``now`` [s].

        ``heading`` is the measured steering direction [rad], ``speed`` the measured
        speed [m/s], ``dt`` the control period [s]. With ``defer_replan``, a periodic
        replan of the global path that falls due is left to the caller
        (:attr:`replan_wanted`, :meth:`replan`).
        """
        distance = math.hypot(goal[0] - pose.x, goal[1] - pose.y)
        if distance <= self.params.goal_tolerance:
            self.target = goal
            return Command(0.0, heading, arrived=True)
        target = self._target(grid, pose, goal, distance, now, defer_replan)
        self.target = target
        request = PlanRequest(
            grid=grid,
            pose=pose,
            target=target,
            goal_distance=distance,
            heading=heading,
            speed=speed,
            time=now,
            dt=dt,
            horizon=distance + self.params.robot_radius,
            readings=readings,
        )
        return self.planner.plan(request)

    def target_direction(self, pose: Pose) -> float:
        """Direction [rad] from ``pose`` to what the planner last steered for (NaN before)."""
        if self.target is None:
            return math.nan
        return math.atan2(self.target[1] - pose.y, self.target[0] - pose.x)

    def replan(self, grid: HistogramGrid, pose: Pose, goal: tuple[float, float], now: float) -> None:
        """Plan the global path from ``pose`` to ``goal`` [m] on ``grid`` now (time ``now`` [s])."""
        self.path = plan_path(grid, (pose.x, pose.y), goal, self.params.global_planner)
        self._planned_at, self._planned_for = now, goal
        self.replans += 1
        self.replan_wanted = False

    def _target(
        self,
        grid: HistogramGrid,
        pose: Pose,
        goal: tuple[float, float],
        distance: float,
        now: float,
        defer_replan: bool,
    ) -> tuple[float, float]:
        global_params = self.params.global_planner
        if not self.params.global_path or distance <= global_params.lookahead:
            return goal
        due = now - self._planned_at >= global_params.replan_period
        if goal != self._planned_for or (due and not defer_replan):
            self.replan(grid, pose, goal, now)
        elif due:
            self.replan_wanted = True
        if self.path is None:
            return goal
        return carrot(self.path, (pose.x, pose.y), global_params.lookahead)
