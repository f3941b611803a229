"""The closed loop (simulator -> HIMM -> VFH -> drive) and the global path it can follow."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from himm.evaluation.trails import trail_cells
from himm.mapping.grid import HistogramGrid
from himm.planning.global_planner import GlobalPlannerParams, carrot, plan_path
from himm.simulation.course_files import load_course
from himm.simulation.harness import RunConfig, run


def test_pole_is_avoided_at_top_speed_and_avoidance_begins_before_1m() -> None:
    result = run(load_course("pole"), RunConfig(seed=3))
    assert result.reached_goal and result.collision is None
    assert result.avoidance_start_distance is not None and result.avoidance_start_distance >= 1.0
    assert result.mean_speed > 0.5
    assert result.readings_applied == 24 * (len(result.path) - 1)


def test_fig4_person_is_avoided_and_leaves_no_permanent_trail() -> None:
    course = load_course("fig4")
    result = run(course, RunConfig(planner="vfh+"))
    assert result.reached_goal and result.collision is None
    assert len(trail_cells(result.grid, course, result.moving_paths)) == 0
    # the person did walk through the robot's view: its trail left (faint) cells
    seen = result.grid.known_cells(min_cv=1)[0]
    assert len(seen) > 0


def test_the_moment_avoiding_the_person_began_is_kept_with_the_grid_then() -> None:
    course = load_course("fig4")
    result = run(course, RunConfig(planner="vfh", time_limit=12.0))
    assert result.avoidance_time is not None and result.avoidance_grid is not None
    assert 3.0 < result.avoidance_time < result.sim_time
    # the grid then is a copy: it knows fewer cells than at the end, and the person's
    # cells near where it was at t1
    assert len(result.avoidance_grid.known_cells()[0]) < len(result.grid.known_cells()[0])
    at_t1 = course.moving_positions(np.float64(result.avoidance_time))[0]
    cells, _ = result.avoidance_grid.known_cells(min_cv=1)
    centres = (cells + 0.5) * 0.1
    assert (np.hypot(*(centres - at_t1).T) < 0.6).any()
    assert result.summary()["moving_avoidance_began_s"] == round(result.avoidance_time, 3)
    pole = run(load_course("pole"), RunConfig(seed=3))
    assert pole.avoidance_time is None  # nothing moves there


def test_the_planner_is_told_the_steering_direction_the_robot_has_not_the_last_command() -> None:
    from himm.planning.protocol import Command, PlanRequest

    class Zigzag:
        """Asks for a 90 deg turn every cycle: the drive (120 deg/s) never gets there."""

        name, uses_readings = "zigzag", False

        def __init__(self) -> None:
            self.seen: list[tuple[float, float]] = []
            self.sign = 1.0

        def plan(self, request: PlanRequest) -> Command:
            self.seen.append((request.heading, request.pose.yaw))
            self.sign = -self.sign
            return Command(0.3, request.pose.yaw + self.sign * math.pi / 2)

        def reset(self) -> None:
            pass

    planner = Zigzag()
    run(load_course("pole"), RunConfig(time_limit=2.0, global_path=False), planner=planner)
    assert len(planner.seen) > 5
    assert all(heading == yaw for heading, yaw in planner.seen)


def test_runs_are_deterministic() -> None:
    a = run(load_course("random:4"), RunConfig(seed=4))
    b = run(load_course("random:4"), RunConfig(seed=4))
    assert np.array_equal(a.path, b.path) and a.grid.same_as(b.grid)


def test_a_time_limit_ends_a_run_without_reaching() -> None:
    result = run(load_course("corridor"), RunConfig(time_limit=2.0))
    assert not result.reached_goal and result.collision is None
    assert result.sim_time == pytest.approx(2.08, abs=0.2)


@pytest.mark.parametrize(
    "kwargs, field",
    [({"planner": "a-star-dance"}, "planner"), ({"v_max": 1.5}, "v_max"), ({"time_limit": 0}, "time_limit")],
)
def test_bad_run_config_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RunConfig(**kwargs)


def test_global_path_goes_around_a_known_wall() -> None:
    grid = HistogramGrid()
    grid.apply_delta([[20, iy] for iy in range(-20, 21)], [15] * 41)  # wall x = 2.0 .. 2.1, y -2 .. 2
    path = plan_path(grid, (0.0, 0.0), (4.0, 0.0), GlobalPlannerParams(margin=4.0))
    assert path is not None
    assert tuple(path[0]) == (0.0, 0.0) and tuple(path[-1]) == (4.0, 0.0)
    at_wall = path[np.abs(path[:, 0] - 2.05) < 0.3]
    assert np.all(np.abs(at_wall[:, 1]) > 2.0 + 0.45 - 0.2)  # around an end, keeping the inflation
    assert carrot(path, (0.0, 0.0), 1.0) != (4.0, 0.0)


def test_no_global_path_when_the_goal_is_walled_in() -> None:
    grid = HistogramGrid()
    box = [[ix, iy] for ix in range(25, 56) for iy in range(-15, 16) if ix in (25, 55) or iy in (-15, 15)]
    grid.apply_delta(box, [15] * len(box))
    assert plan_path(grid, (0.0, 0.0), (4.0, 0.0)) is None


def test_carrot_walks_along_the_path() -> None:
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    assert carrot(path, (0.0, 0.0), 0.5) == (0.5, 0.0)
    assert carrot(path, (0.9, 0.1), 1.5) == pytest.approx((1.0, 1.0))
    assert carrot(path, (0.0, 0.0), 1.5) == pytest.approx((1.0, 0.5))
    assert carrot(path, (5.0, 5.0), 9.0) == (1.0, 1.0)  # past its end: the last point
    assert carrot(path[:1], (3.0, 3.0), 1.0) == (0.0, 0.0)
    with pytest.raises(ValueError, match="at least one point"):
        carrot(path[:0], (0.0, 0.0), 1.0)


def test_himm_sim_prints_the_summary_and_exits_zero(tmp_path) -> None:
    png = tmp_path / "pole.png"
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "sim", "--course", "pole", "--json", "--png", str(png)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    for key in (
        "reached_goal",
        "collided",
        "collision",
        "sim_time_s",
        "distance_m",
        "mean_speed_mps",
        "min_clearance_m",
        "readings_applied",
        "readings_rejected",
        "avoidance_start_distance_m",
        "realtime_factor",
    ):
        assert key in summary
    assert png.stat().st_size > 10_000
    assert math.isfinite(summary["sim_time_s"])


def test_himm_sim_draws_the_papers_two_panels_and_reports_the_encounter(tmp_path) -> None:
    from PIL import Image

    png = tmp_path / "fig4.png"
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "sim", "--course", "fig4", "--json"]
        + ["--planner", "vfh", "--png", str(png), "--panels"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    (meeting,) = summary["encounters"]
    assert meeting["seen_s"] is not None and "passed_behind" in meeting and "turned_toward_origin" in meeting
    assert summary["trail_cells"] >= 0 and summary["moving_avoidance_began_s"] is not None
    with Image.open(png) as image:
        width, height = image.size
    assert width > 1.8 * 800 and height > 700  # two 800 px panels side by side
    lonely = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "sim", "--course", "fig4", "--panels"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert lonely.returncode == 2 and "--panels needs --png" in lonely.stderr


@pytest.mark.parametrize(
    "args, message",
    [
        (["--course", "nowhere"], "nowhere"),
        (["--course", "pole", "--vmax", "2"], "v_max"),
        (["--course", "pole", "--planner", "x"], "invalid choice"),
    ],
)
def test_himm_sim_rejects_bad_arguments_clearly(args: list[str], message: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "sim", *args], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2 and message in done.stderr


def test_eval_nav_prints_figures_with_floors() -> None:
    from himm_services.tools.evals.nav import run_eval

    result = run_eval(seeds=2, workers=1, crossings=2, fig4_seeds=2)
    assert set(result["planners"]) == {"vfh+", "vfh", "dwa"}
    moving = result["planners"]["vfh"]
    assert moving["fig4"]["gro"]["runs"] == 2 and moving["fig4"]["no_gro"]["runs"] == 2
    assert moving["crossings"]["gro"]["runs"] == 2
    assert 0.0 <= result["figures"]["crossing_success_rate"] <= 1.0
    assert result["default_planner"] == "vfh+"
    assert {"figures", "floors", "meets_floors"} <= set(result)
    assert result["planners"]["vfh+"]["pole"]["seeds"] == 2
