"""VFH+'s compiled window pass is the array form of the 1998 method to the last bit.

The array form below is how :mod:`himm.planning.vfh_plus` computed the enlarged
histogram and the turning mask before the pass was compiled: whole-window numpy
arrays, the cells x sectors hits summed over the cells. Random grids, poses, headings,
speeds and horizons (seeded), and cells placed exactly on sector centres and borders.

The elementary functions are libm's (``math.atan2``, ``math.asin``), as numba compiles
the pass with them: numpy's own vectorised ``arctan2`` / ``arcsin`` (SVML on AVX-512
machines) may differ from libm's by an ulp, which decides a cell lying exactly on a
sector's enlargement border (seed 13095, 246 cells, on centres, 90 sectors, at rest).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.mapping.grid import HistogramGrid
from himm.planning.vfh import VfhParams, active_window
from himm.planning.vfh_plus import (
    VfhPlusParams,
    enlarged_histogram,
    plus_magnitudes,
    turning_mask,
    window_geometry,
)
from himm.planning.vfh_plus_window import window_pass
from himm.sensing.poses import Pose, wrap_angle


def libm(function: Callable[..., float], *arrays: np.ndarray) -> np.ndarray:
    """``function`` of libm applied element by element (numba's pass calls the same)."""
    return np.array([function(*args) for args in zip(*arrays, strict=True)], dtype=np.float64)


def array_histogram(grid: HistogramGrid, pose: Pose, params: VfhPlusParams, horizon: float) -> np.ndarray:
    p = params.base
    cv, dx, dy = active_window(grid, pose, p.window_cells)
    occupied = (cv > 0) & (np.hypot(dx, dy) <= horizon)
    if not occupied.any():
        return np.zeros(p.sectors)
    c, x, y = cv[occupied], dx[occupied], dy[occupied]
    d = np.hypot(x, y)
    magnitude = plus_magnitudes(c, d, p.window_cells, grid.cell_size)
    beta = np.mod(libm(math.atan2, y, x), 2.0 * math.pi)
    gamma = libm(
        math.asin, np.minimum(1.0, (params.robot_radius + params.safety_distance) / np.maximum(d, 1e-9))
    )
    centers = (np.arange(p.sectors) + 0.5) * p.sector_width
    hit = np.abs(wrap_angle(centers[None, :] - beta[:, None])) <= gamma[:, None]
    return (hit * magnitude[:, None]).sum(axis=0)


def array_mask(
    grid: HistogramGrid, pose: Pose, heading: float, speed: float, params: VfhPlusParams
) -> np.ndarray:
    p = params.base
    radius = speed / p.omega_max
    reachable = np.ones(p.sectors, dtype=bool)
    if radius <= 1e-3:
        return reachable
    cv, dx, dy = active_window(grid, pose, p.window_cells)
    x, y = dx[cv > 0], dy[cv > 0]
    if x.size == 0:
        return reachable
    r_rs = params.robot_radius + params.safety_distance
    right = (radius * math.cos(heading - math.pi / 2), radius * math.sin(heading - math.pi / 2))
    left = (radius * math.cos(heading + math.pi / 2), radius * math.sin(heading + math.pi / 2))
    rel = wrap_angle(libm(math.atan2, y, x) - heading)
    limit_right, limit_left = -math.pi, math.pi
    blocks_right = np.hypot(x - right[0], y - right[1]) < radius + r_rs
    blocks_left = np.hypot(x - left[0], y - left[1]) < radius + r_rs
    if np.any(blocks_right & (rel < 0)):
        limit_right = float(rel[blocks_right & (rel < 0)].max())
    if np.any(blocks_left & (rel > 0)):
        limit_left = float(rel[blocks_left & (rel > 0)].min())
    sector_rel = wrap_angle((np.arange(p.sectors) + 0.5) * p.sector_width - heading)
    return reachable & (sector_rel >= limit_right) & (sector_rel <= limit_left)


def random_grid(rng: np.random.Generator, pose: Pose, cells: int) -> HistogramGrid:
    grid = HistogramGrid()
    cx, cy = math.floor(pose.x / grid.cell_size), math.floor(pose.y / grid.cell_size)
    ix = rng.integers(cx - 18, cx + 19, cells)
    iy = rng.integers(cy - 18, cy + 19, cells)
    known = {(int(a), int(b)): int(v) for a, b, v in zip(ix, iy, rng.integers(0, 16, cells), strict=True)}
    if known:
        grid.apply_delta(list(known), list(known.values()))
    return grid


@settings(max_examples=300, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    cells=st.integers(0, 400),
    on_centres=st.booleans(),
    sectors=st.sampled_from([36, 72, 90]),
    speed=st.sampled_from([0.0, 0.001, 0.3, 0.78]),
    horizon=st.sampled_from([math.inf, 0.05, 0.8, 1.6]),
)
def test_the_pass_gives_the_array_forms_histogram_and_mask(
    seed: int, cells: int, on_centres: bool, sectors: int, speed: float, horizon: float
) -> None:
    rng = np.random.default_rng(seed)
    if on_centres:  # the robot on a cell's centre or corner, heading on sector centres and borders
        pose = Pose(
            float(rng.integers(-50, 50)) * 0.1 + rng.choice([0.0, 0.05]),
            float(rng.integers(-50, 50)) * 0.1,
            0.0,
        )
        heading = float(rng.integers(0, 2 * sectors)) * math.pi / sectors - math.pi
    else:
        pose = Pose(*rng.uniform(-30.0, 30.0, 2), 0.0)
        heading = float(rng.uniform(-math.pi, math.pi))
    pose = pose._replace(yaw=heading)
    params = VfhPlusParams(base=VfhParams(sectors=sectors, s_max=16, h_m=1000.0))
    grid = random_grid(rng, pose, cells)
    primary, reachable = window_pass(grid, pose, heading, window_geometry(params, horizon, speed))
    expected_h = array_histogram(grid, pose, params, horizon)
    expected_m = array_mask(grid, pose, heading, speed, params)
    assert primary.dtype == expected_h.dtype and np.array_equal(primary, expected_h)
    assert np.array_equal(reachable, expected_m)
    assert np.array_equal(enlarged_histogram(grid, pose, params, horizon), expected_h)
    assert np.array_equal(turning_mask(grid, pose, heading, speed, params), expected_m)
