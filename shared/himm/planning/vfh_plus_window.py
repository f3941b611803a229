"""VFH+'s pass over the active window, compiled: the enlarged polar histogram and the
turning limits in one loop over the window's cells.

Every cell the array form of the 1998 method touches is touched here in the same order
(row by row from the lowest y, then by x) with the same arithmetic, so the results are
the array form's to the last bit (``tests/unit/planning/test_vfh_plus_window.py`` holds
them to it): it is the same planner, without the ~40 array operations on small arrays a
cycle took, which cost more than the arithmetic.

Angles are radians in the map frame; distances metres.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

from himm.mapping.grid import HistogramGrid
from himm.sensing.poses import Pose

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


class WindowGeometry(NamedTuple):
    """What the pass needs to know of the window and the robot.

    Attributes:
        window_cells: side of the active window [cells] (odd).
        centers: direction of each sector's centre [rad, in [0, 2 pi)].
        r_rs: robot radius plus safety distance [m] (the enlargement).
        horizon: cells farther than this from the robot centre add nothing to the
            histogram [m] (they still bound the turning limits).
        turn_radius: radius of the robot's trajectory at its speed [m]; at most 1e-3,
            no turning limit (a synchro-drive at rest turns on the spot).
    """

    window_cells: int
    centers: FloatArray
    r_rs: float
    horizon: float
    turn_radius: float


def window_pass(
    grid: HistogramGrid, pose: Pose, heading: float, geometry: WindowGeometry
) -> tuple[FloatArray, BoolArray]:
    """(primary, reachable) at ``pose`` for a robot heading ``heading`` [rad], on the
    window of ``grid`` centred on the robot's cell.

    ``primary``: the polar histogram H^p of cells enlarged by ``r_rs``, magnitude
    ``c^2 (a - b d^2)`` with ``a - b d_max^2 = 1`` (d_max half the window's side).
    ``reachable``: the sectors the turning limits leave open (True = reachable).
    """
    s = grid.cell_size
    half = geometry.window_cells // 2
    cx, cy = math.floor(pose.x / s), math.floor(pose.y / s)
    states = grid.states(cx - half, cy - half, cx + half + 1, cy + half + 1)
    return _pass(
        states,
        (cx * s - pose.x, cy * s - pose.y),
        s,
        (geometry.window_cells - 1) / 2.0 * s,
        geometry.r_rs,
        geometry.horizon,
        geometry.centers,
        heading,
        geometry.turn_radius,
    )


@njit(cache=True)
def _pass(states, base, s, d_max, r_rs, horizon, centers, heading, radius):  # pragma: no cover - compiled
    """The loop of :func:`window_pass` over a window of grid states (0 unknown, CV + 1).

    Cell (row r, column c) lies at ``base + (k - half + 0.5) s`` from the robot centre
    on each axis (``base``: the corner of the robot's cell, relative to the robot), as
    ``active_window`` has it. Per occupied cell: distance d (hypot), direction a
    (atan2). Within the horizon it adds ``m`` to every sector whose centre lies within
    ``gamma = asin(min(1, r_rs / d))`` of a (the wrap as ``np.mod`` does it). Moving,
    a cell within ``radius + r_rs`` of a turning-circle centre bounds the directions on
    its side (relative to the heading, wrapped to [-pi, pi)).
    """
    base_x, base_y = base
    # Turning-circle centres, right (-90 deg) and left (+90 deg) of the heading.
    right_x, right_y = radius * math.cos(heading - math.pi / 2), radius * math.sin(heading - math.pi / 2)
    left_x, left_y = radius * math.cos(heading + math.pi / 2), radius * math.sin(heading + math.pi / 2)
    n = centers.size
    w = states.shape[0]
    half = w // 2
    two_pi = 2.0 * math.pi
    primary = np.zeros(n)
    turning = radius > 1e-3
    reach = radius + r_rs
    limit_right, limit_left = -math.pi, math.pi
    for r in range(w):
        y = base_y + (r - half + 0.5) * s
        for c in range(w):
            state = states[r, c]
            if state <= 1:  # unknown, or CV 0
                continue
            cv = float(state - 1)
            x = base_x + (c - half + 0.5) * s
            d = math.hypot(x, y)
            a = math.atan2(y, x)
            if d <= horizon:
                t = d / d_max
                m = cv * cv * max(0.0, 2.0 - t * t)
                beta = a % two_pi
                g = math.asin(min(1.0, r_rs / max(d, 1e-9)))
                for k in range(n):
                    # x % 2 pi for x in (-pi, 3 pi) without fmod: below 0 the remainder
                    # is x + 2 pi (the same addition % does), from 2 pi on x - 2 pi,
                    # exact (Sterbenz), as fmod is; else x itself.
                    u = centers[k] - beta + math.pi
                    if u >= two_pi:
                        u -= two_pi
                    elif u < 0.0:
                        u += two_pi
                    if abs(u - math.pi) <= g:
                        primary[k] += m
            if turning:
                rel = (a - heading + math.pi) % two_pi - math.pi
                if rel < 0 and math.hypot(x - right_x, y - right_y) < reach:
                    limit_right = max(limit_right, rel)
                if rel > 0 and math.hypot(x - left_x, y - left_y) < reach:
                    limit_left = min(limit_left, rel)
    reachable = np.empty(n, dtype=np.bool_)
    for k in range(n):
        rel = (centers[k] - heading + math.pi) % two_pi - math.pi
        reachable[k] = limit_right <= rel <= limit_left
    return primary, reachable
