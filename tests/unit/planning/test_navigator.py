"""Goal handling around a planner: arrival, the carrot on the global path, the horizon."""

from __future__ import annotations

import math

import pytest

from himm.mapping.grid import HistogramGrid
from himm.planning.global_planner import GlobalPlannerParams
from himm.planning.navigator import Navigator, NavigatorParams
from himm.planning.protocol import Command, PlanRequest
from himm.sensing.poses import Pose


class Recorder:
    """A planner that remembers what it was asked and answers straight for the target."""

    name = "recorder"
    uses_readings = False

    def __init__(self) -> None:
        self.requests: list[PlanRequest] = []

    def plan(self, request: PlanRequest) -> Command:
        self.requests.append(request)
        return Command(0.5, request.target_direction)

    def reset(self) -> None:
        self.requests.clear()


def wall(grid: HistogramGrid, ix: int, iy0: int, iy1: int) -> HistogramGrid:
    grid.apply_delta([(ix, iy) for iy in range(iy0, iy1)], [15] * (iy1 - iy0))
    return grid


def test_within_the_tolerance_it_has_arrived_without_asking_the_planner() -> None:
    planner = Recorder()
    nav = Navigator(planner, NavigatorParams(goal_tolerance=0.3))
    command = nav.step(HistogramGrid(), Pose(1.0, 1.0, 0.0), (1.1, 1.2), 0.4, 0.5, now=0.0, dt=0.16)
    assert command.arrived and command.speed == 0.0 and command.steer == 0.4
    assert planner.requests == []


def test_near_the_goal_the_planner_steers_straight_for_it_with_a_horizon_past_it() -> None:
    planner = Recorder()
    nav = Navigator(planner, NavigatorParams(robot_radius=0.4))
    nav.step(HistogramGrid(), Pose(0.0, 0.0, 0.0), (1.0, 0.0), 0.0, 0.3, now=2.0, dt=0.16)
    (request,) = planner.requests
    assert request.target == (1.0, 0.0) and request.goal_distance == pytest.approx(1.0)
    assert request.horizon == pytest.approx(1.4)
    assert (request.speed, request.time, request.dt) == (0.3, 2.0, 0.16)
    assert nav.target_direction(Pose(0.0, 0.0, 0.0)) == pytest.approx(0.0)


def test_far_from_the_goal_it_steers_for_a_carrot_around_a_wall() -> None:
    grid = wall(HistogramGrid(), 20, -20, 5)  # a wall at x = 2 m from y = -2 to 0.5 m
    planner = Recorder()
    params = NavigatorParams(global_planner=GlobalPlannerParams(lookahead=1.5))
    nav = Navigator(planner, params)
    nav.step(grid, Pose(0.05, 0.05, 0.0), (4.05, 0.05), 0.0, 0.0, now=0.0, dt=0.16)
    target = planner.requests[-1].target
    assert math.hypot(target[0] - 0.05, target[1] - 0.05) == pytest.approx(1.5, abs=0.3)
    assert target[1] > 0.3  # around the wall's open end, not through it
    assert nav.replans == 1
    nav.step(grid, Pose(0.05, 0.05, 0.0), (4.05, 0.05), 0.0, 0.0, now=0.5, dt=0.16)
    assert nav.replans == 1  # within the replan period
    nav.step(grid, Pose(0.05, 0.05, 0.0), (4.05, 0.05), 0.0, 0.0, now=1.0, dt=0.16)
    assert nav.replans == 2
    nav.step(grid, Pose(0.05, 0.05, 0.0), (0.05, 4.05), 0.0, 0.0, now=1.1, dt=0.16)
    assert nav.replans == 3  # a new goal is planned at once


def test_without_the_global_path_it_steers_straight_for_the_goal() -> None:
    grid = wall(HistogramGrid(), 20, -20, 5)
    planner = Recorder()
    nav = Navigator(planner, NavigatorParams(global_path=False))
    nav.step(grid, Pose(0.05, 0.05, 0.0), (4.05, 0.05), 0.0, 0.0, now=0.0, dt=0.16)
    assert planner.requests[-1].target == (4.05, 0.05) and nav.replans == 0


def test_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="goal_tolerance"):
        NavigatorParams(goal_tolerance=-1.0)


def test_a_goal_a_thousand_kilometres_away_plans_in_bounded_memory() -> None:
    import time

    from himm.mapping.grid import HistogramGrid
    from himm.planning.global_planner import GlobalPlannerParams, plan_path

    params = GlobalPlannerParams()
    for goal in ((1e6, 1e6), (1e300, 0.0), (-5e5, 3.0)):
        started = time.perf_counter()
        path = plan_path(HistogramGrid(), (0.0, 0.0), goal, params)
        assert path is not None and time.perf_counter() - started < 30
        end = path[-1]
        assert 0 < math.hypot(*end) <= params.reach  # toward the goal, within the box
        assert (end[0] * goal[0] >= 0) and (end[1] * goal[1] >= 0)


def test_a_deferred_replan_is_left_to_the_caller_but_a_new_goal_is_planned_at_once() -> None:
    grid = wall(HistogramGrid(), 20, -20, 5)
    planner = Recorder()
    nav = Navigator(planner, NavigatorParams(global_planner=GlobalPlannerParams(lookahead=1.5)))
    start, goal = Pose(0.05, 0.05, 0.0), (4.05, 0.05)
    nav.step(grid, start, goal, 0.0, 0.0, now=0.0, dt=0.16, defer_replan=True)
    assert nav.replans == 1 and not nav.replan_wanted  # the first path for a goal: at once
    first = nav.path
    nav.step(grid, start, goal, 0.0, 0.0, now=1.0, dt=0.16, defer_replan=True)
    assert nav.replans == 1 and nav.replan_wanted and nav.path is first  # due, deferred
    assert planner.requests[-1].target == planner.requests[0].target  # steered on the old path
    nav.replan(grid, start, goal, now=1.01)
    assert nav.replans == 2 and not nav.replan_wanted
    nav.step(grid, start, goal, 0.0, 0.0, now=1.5, dt=0.16, defer_replan=True)
    assert nav.replans == 2 and not nav.replan_wanted  # within the period of the last replan
    nav.step(grid, start, (0.05, 4.05), 0.0, 0.0, now=1.6, dt=0.16, defer_replan=True)
    assert nav.replans == 3  # a new goal: at once, deferred or not
