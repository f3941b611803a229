"""VFH and VFH+ on hand-built histogram grids."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.mapping.grid import HistogramGrid
from himm.planning.protocol import Command, PlanRequest
from himm.planning.vfh import (
    VfhParams,
    VfhPlanner,
    choose_direction,
    commanded_speed,
    polar_histogram,
    smooth,
    valleys,
)
from himm.planning.vfh_plus import VfhPlusParams, VfhPlusPlanner, enlarged_histogram, turning_mask
from himm.sensing.poses import Pose, wrap_angle


def grid_with(cells: list[tuple[int, int]], cv: int = 15) -> HistogramGrid:
    grid = HistogramGrid()
    grid.apply_delta(cells, [cv] * len(cells))
    return grid


def wall_ahead(distance_cells: int = 10, half_width: int = 5) -> HistogramGrid:
    return grid_with([(distance_cells, iy) for iy in range(-half_width, half_width + 1)])


def angle_diff(a: float, b: float) -> float:
    return abs(float(wrap_angle(a - b)))


def request(
    grid: HistogramGrid, pose: Pose, target: tuple[float, float], heading: float, speed: float = 0.0
) -> PlanRequest:
    distance = math.hypot(target[0] - pose.x, target[1] - pose.y)
    return PlanRequest(grid, pose, target, distance, heading, speed, time=0.0, dt=0.16)


def density(command: Command) -> np.ndarray:
    assert command.histogram is not None
    return command.histogram.density


def test_polar_histogram_puts_a_cell_in_its_sector_with_the_paper_magnitude() -> None:
    params = VfhParams()
    grid = grid_with([(10, 0)], cv=15)  # centre (1.05, 0.05) from a robot at (0.05, 0.05)
    h = polar_histogram(grid, Pose(0.05, 0.05, 0.0), params)
    d_max = math.sqrt(2) * 16 * 0.1
    assert h[0] == pytest.approx(225 * (1 - 1.0 / d_max))
    assert np.count_nonzero(h) == 1
    h_left = polar_histogram(grid_with([(0, 10)]), Pose(0.05, 0.05, 0.0), params)
    assert np.argmax(h_left) == 18  # 90 degrees / 5


def test_cells_outside_the_window_are_ignored() -> None:
    h = polar_histogram(grid_with([(17, 0)]), Pose(0.05, 0.05, 0.0), VfhParams())
    assert not h.any()


def test_smoothing_weights_and_wraparound() -> None:
    h = np.zeros(72)
    h[0] = 11.0
    hs = smooth(h, 5)
    assert hs[0] == pytest.approx(5.0)
    assert hs[1] == pytest.approx(4.0) and hs[71] == pytest.approx(4.0)
    assert hs[4] == pytest.approx(1.0) and hs[5] == 0.0
    assert hs.sum() == pytest.approx(11.0 * 25 / 11)


def test_valleys_wrap_around() -> None:
    free = np.ones(10, dtype=bool)
    free[[3, 4]] = False
    assert valleys(free) == [(5, 8)]
    assert valleys(np.zeros(10, dtype=bool)) == []
    assert valleys(np.ones(10, dtype=bool)) == [(0, 10)]
    assert valleys(np.zeros(0, dtype=bool)) == [(0, 0)]  # no sectors at all: one empty run


@settings(max_examples=300, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=100))
def test_valleys_are_the_maximal_free_runs_from_the_first_blocked_sector_on(bits: list[bool]) -> None:
    free = np.array(bits)
    n = free.size
    runs = valleys(free)
    if free.all():
        assert runs == [(0, n)]
        return
    covered = [(start + i) % n for start, length in runs for i in range(length)]
    assert sorted(covered) == list(np.flatnonzero(free))  # every free sector, once
    for start, length in runs:  # maximal: blocked on both sides
        assert not free[(start - 1) % n] and not free[(start + length) % n]
    first = int(np.argmin(free))
    assert [(start - first) % n for start, _ in runs] == sorted((start - first) % n for start, _ in runs)


def test_free_space_steers_straight_at_the_goal_at_full_speed() -> None:
    planner = VfhPlanner()
    goal = (3.0, 2.0)
    decision = planner.plan(request(HistogramGrid(), Pose(0.0, 0.0, 0.0), goal, math.atan2(2, 3)))
    assert decision.steer == pytest.approx(math.atan2(2, 3))
    assert decision.speed == pytest.approx(0.78)
    assert not decision.blocked and not decision.arrived
    assert density(decision).shape == (72,)


def test_a_wall_ahead_turns_the_robot_away_from_it() -> None:
    decision = VfhPlanner().plan(request(wall_ahead(), Pose(0.05, 0.05, 0.0), (4.0, 0.05), 0.0))
    assert angle_diff(decision.steer, 0.0) > math.radians(30)
    assert not decision.blocked


def test_wide_valley_keeps_half_s_max_from_the_obstacle_border() -> None:
    params = VfhParams()
    free = np.ones(72, dtype=bool)
    free[66:72] = False
    free[0:6] = False  # blocked -30..+30 degrees; the target at 0 degrees
    steer = choose_direction(free, 0.0, params)
    assert steer is not None
    # The border nearest the target is sector 6 (or 65, symmetric): steer s_max / 2 = 9
    # sectors into the valley, to sector 15 (or 56), whose centre is 77.5 degrees off.
    assert math.degrees(abs(steer)) == pytest.approx(77.5)


def test_narrow_valley_steers_at_its_centre() -> None:
    params = VfhParams()
    free = np.zeros(72, dtype=bool)
    free[10:15] = True  # 5 sectors: 50..75 degrees
    steer = choose_direction(free, 0.0, params)
    assert math.degrees(steer) == pytest.approx(62.5)


def test_all_blocked_stops_and_turns_to_the_least_blocked_sector() -> None:
    ring = [(ix, iy) for ix in range(-6, 7) for iy in range(-6, 7) if max(abs(ix), abs(iy)) == 6]
    grid = grid_with(ring)
    grid.apply_delta([(6, iy) for iy in range(-6, 7)], [2] * 13)  # the east side is weakest
    decision = VfhPlanner(VfhParams(threshold=1.0)).plan(
        request(grid, Pose(0.05, 0.05, 0.0), (0.05, 5.0), 0.0)
    )
    assert decision.blocked and decision.speed == 0.0
    assert angle_diff(decision.steer, 0.0) < math.radians(30)


def test_speed_falls_with_density_ahead_and_with_steering_rate() -> None:
    params = VfhParams(h_m=100.0, omega_max=2.0)
    h = np.zeros(72)
    assert commanded_speed(h, 0.0, 0.0, 0.16, 10.0, params) == pytest.approx(0.78)
    h[0] = 50.0
    assert commanded_speed(h, 0.0, 0.0, 0.16, 10.0, params) == pytest.approx(0.39)
    h[0] = 500.0
    assert commanded_speed(h, 0.0, 0.0, 0.16, 10.0, params) == 0.0
    slow = commanded_speed(np.zeros(72), 0.0, 0.16, 0.16, 10.0, params)  # 1 rad/s
    assert slow == pytest.approx(0.39)
    near = commanded_speed(np.zeros(72), 0.0, 0.0, 0.16, 0.3, params)
    assert near == pytest.approx(0.39)


def test_the_response_grows_with_the_evidence() -> None:
    """Weak evidence, a mild manoeuvre; strong evidence, a sharper one (the paper's claim)."""
    cells = [(10, iy) for iy in range(-2, 3)]
    turns = []
    for cv in (3, 15):
        d = VfhPlanner(VfhParams(threshold=20.0)).plan(
            request(grid_with(cells, cv), Pose(0.05, 0.05, 0.0), (4.0, 0.05), 0.0)
        )
        turns.append(angle_diff(d.steer, 0.0))
    assert turns[0] < turns[1]


def test_parameters_are_validated() -> None:
    with pytest.raises(ValueError, match="window_cells"):
        VfhParams(window_cells=32)
    with pytest.raises(ValueError, match="threshold"):
        VfhParams(threshold=math.nan)
    with pytest.raises(ValueError, match="tau_low"):
        VfhPlusParams(tau_low=10.0, tau_high=5.0)


# ---------------------------------------------------------------- VFH+


def test_enlargement_spreads_a_cell_over_the_angle_of_the_robot_width() -> None:
    params = VfhPlusParams()
    h = enlarged_histogram(grid_with([(10, 0)]), Pose(0.05, 0.05, 0.0), params)
    gamma = math.asin(0.55 / 1.0)
    spread = np.count_nonzero(h) * params.base.sector_width
    assert spread == pytest.approx(2 * gamma, abs=2 * params.base.sector_width)


def test_hysteresis_keeps_a_sector_blocked_between_the_thresholds() -> None:
    params = VfhPlusParams(tau_low=100.0, tau_high=300.0)
    planner = VfhPlusPlanner(params)
    pose, goal = Pose(0.05, 0.05, 0.0), (4.0, 0.05)
    strong = wall_ahead()
    first = planner.plan(request(strong, pose, goal, 0.0))
    assert density(first)[0] == 1.0
    weak = grid_with([(10, iy) for iy in range(-5, 6)], cv=1)
    weak.apply_delta([(10, 0)], [10])  # between tau_low and tau_high in sector 0
    h0 = enlarged_histogram(weak, pose, params)[0]
    assert params.tau_low < h0 < params.tau_high
    assert density(planner.plan(request(weak, pose, goal, 0.0)))[0] == 1.0
    fresh = VfhPlusPlanner(params)
    assert density(fresh.plan(request(weak, pose, goal, 0.0)))[0] == 0.0


def test_turning_mask_closes_directions_beyond_a_near_side_obstacle() -> None:
    params = VfhPlusParams()
    grid = grid_with([(0, 6), (1, 6), (2, 6)])  # just left of a robot heading +x
    at_speed = turning_mask(grid, Pose(0.05, 0.05, 0.0), 0.0, 0.78, params)
    at_rest = turning_mask(grid, Pose(0.05, 0.05, 0.0), 0.0, 0.0, params)
    assert at_rest.all()  # a synchro-drive at rest can turn to any direction
    assert at_speed[0] and at_speed[63]  # ahead and to the right stay open
    assert not at_speed[20]  # 100 degrees: beyond the obstacle on the left
    assert at_speed[36]  # behind is still reachable by turning right


def test_vfh_plus_goes_straight_in_free_space_and_around_a_wall() -> None:
    planner = VfhPlusPlanner()
    free = planner.plan(request(HistogramGrid(), Pose(0.0, 0.0, 0.0), (5.0, 0.0), 0.0))
    assert free.steer == pytest.approx(0.0) and free.speed == pytest.approx(0.78)
    around = VfhPlusPlanner().plan(request(wall_ahead(), Pose(0.05, 0.05, 0.0), (4.0, 0.05), 0.0))
    assert angle_diff(around.steer, 0.0) > math.radians(30)


# ---------------------------------------------------------------- the default thresholds
def blocked_by_one_cell(planner: VfhPlanner | VfhPlusPlanner, cv: int, distance: float) -> bool:
    """Whether one cell of CV ``cv`` at ``distance`` [m] straight ahead blocks its own direction."""
    ix = int(round(distance / 0.1 - 0.5))
    pose = Pose(0.05, 0.05, 0.0)
    command = planner.plan(request(grid_with([(ix, 0)], cv), pose, (5.0, 0.05), 0.0))
    hist = density(command)
    assert command.histogram is not None
    return bool(hist[0] >= command.histogram.threshold or hist[-1] >= command.histogram.threshold)


@pytest.mark.parametrize("make", [VfhPlanner, VfhPlusPlanner], ids=["vfh", "vfh+"])
def test_a_single_reading_never_blocks_and_two_at_1m_do(make: type) -> None:
    # The paper's SCV separates recurring readings from single ones (noise, crosstalk):
    # one reading (CV 3) must not block a direction even in the nearest cell a sonar
    # can fill (ring 0.40 m + r_min 0.27 m); two in one cell (CV 6) nearer than D = 1 m must.
    for distance in (0.7, 1.0, 1.5):
        assert not blocked_by_one_cell(make(), 3, distance), distance
    assert blocked_by_one_cell(make(), 6, 0.9)
    assert not blocked_by_one_cell(make(), 6, 1.6)


def test_the_default_thresholds_are_derived_not_tuned() -> None:
    from himm.planning.vfh import SINGLE_READING_DENSITY, cell_density, recurring_reading_threshold
    from himm.planning.vfh_plus import plus_magnitude, plus_thresholds

    assert VfhParams().threshold == recurring_reading_threshold() == pytest.approx(9.13, abs=0.01)
    assert cell_density(6, 1.0) == VfhParams().threshold
    assert SINGLE_READING_DENSITY < VfhParams().threshold / 3
    low, high = plus_thresholds()
    assert (VfhPlusParams().tau_low, VfhPlusParams().tau_high) == (low, high)
    assert (low, high) == (plus_magnitude(3, 1.0), plus_magnitude(6, 1.0))
    assert (low, high) == pytest.approx((14.48, 57.94), abs=0.01)
