"""The robot body's clearance from a course's obstacles, static and moving, compiled.

The simulator asks this after every drive step, and 24 more times when it locates a
contact by bisection; the simulated drive gateway asks it for every robot at 50 Hz. As
numpy on one point it cost ~80 us a call (most of it building (1, k, 2) arrays for the
moving objects' centres). Here one compiled call walks the primitives, the moving
objects' paths and the course bounds for one pose.

The arithmetic is the array form's (:meth:`himm.simulation.course.MovingObject.positions`,
:meth:`himm.simulation.course.Primitives.distances`), operation for operation, so a
simulated run is the same to the last bit either way; ``tests/unit/simulation/
test_clearance.py`` holds the array form and compares.

Who is nearest is encoded as an int: a static obstacle's index (>= 0) in
``Course.static_obstacles``, ``-2 - q`` for moving object q, -1 for the course bounds.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from himm.simulation.course import Course
from himm.simulation.geometry import first_edges, nearest_primitive

FloatArray = npt.NDArray[np.float64]

#: ``who`` for the course bounds.
BOUNDS = -1


@njit(cache=True)
def moving_centre(q, t, paths, path_start, cum, speed, start_time, loop):
    """Centre (x, y) [m] of moving object q at time t [s]: its path is
    ``paths[path_start[q]:path_start[q + 1]]`` with cumulative lengths ``cum`` alongside."""
    lo = path_start[q]
    n = path_start[q + 1] - lo
    length = cum[lo + n - 1]
    if length <= 0.0 or speed[q] <= 0.0:
        return paths[lo, 0], paths[lo, 1]
    s = max(t - start_time[q], 0.0) * speed[q]
    s = s % length if loop[q] else min(s, length)
    k = -1  # the last waypoint whose cumulative length is <= s (searchsorted, side right)
    for i in range(n):
        if cum[lo + i] <= s:
            k = i
    k = min(max(k, 0), n - 2)
    c0 = cum[lo + k]
    seg_len = cum[lo + k + 1] - c0
    frac = (s - c0) / seg_len if seg_len > 0.0 else 0.0
    ax, ay = paths[lo + k, 0], paths[lo + k, 1]
    bx, by = paths[lo + k + 1, 0], paths[lo + k + 1, 1]
    return ax + frac * (bx - ax), ay + frac * (by - ay)


@njit(cache=True)
def body_clearance(
    x, y, t, radius, segments, segment_loop, first_edge, n_loops, circles, owner, moving, bounds, parity
):
    """(clearance [m], who) of a disc of ``radius`` centred at (x, y) at time t [s];
    clearance <= 0 is contact. ``moving`` is (paths, path_start, cum, speed, start_time,
    loop, radius) of the moving objects; ``bounds`` is (xmin, xmax, ymin, ymax) [m]."""
    d, idx = nearest_primitive(x, y, segments, segment_loop, first_edge, n_loops, circles, parity)
    clearance = d - radius
    who = owner[idx] if idx >= 0 else BOUNDS
    paths, path_start, cum, speed, start_time, loop, mov_r = moving
    best = math.inf
    best_q = -1
    for q in range(mov_r.shape[0]):
        cx, cy = moving_centre(q, t, paths, path_start, cum, speed, start_time, loop)
        dm = math.hypot(cx - x, cy - y) - mov_r[q] - radius
        if dm < best:
            best = dm
            best_q = q
    if best_q >= 0 and best < clearance:
        clearance = best
        who = -2 - best_q
    db = min(min(min(x - bounds[0], bounds[1] - x), y - bounds[2]), bounds[3] - y) - radius
    if db < clearance:
        return db, BOUNDS
    return clearance, who


@njit(cache=True)
def body_clearances(
    x, y, t, radius, segments, segment_loop, first_edge, n_loops, circles, owner, moving, bounds, parity
):
    """:func:`body_clearance` at each pose (x[i], y[i]) and time t[i]: (clearances, who)."""
    out_c = np.empty(x.shape[0], dtype=np.float64)
    out_who = np.empty(x.shape[0], dtype=np.int64)
    for i in range(x.shape[0]):
        out_c[i], out_who[i] = body_clearance(
            x[i], y[i], t[i], radius, segments, segment_loop, first_edge, n_loops, circles, owner, moving,
            bounds, parity,
        )  # fmt: skip
    return out_c, out_who


class BodyClearance:
    """Clearance [m] of the robot's disc body from a course's obstacles; see the module
    docstring. Map frame, metres, seconds on the course's clock."""

    def __init__(self, course: Course, radius: float) -> None:
        prim = course.primitives
        movers = course.moving_objects
        paths = [mo.path for mo in movers]
        self._radius = float(radius)
        segment_loop = np.ascontiguousarray(prim.segment_loop, dtype=np.int64)
        first_edge = first_edges(segment_loop, int(prim.n_loops))
        self._static = (
            np.ascontiguousarray(prim.segments, dtype=np.float64).reshape(-1, 4),
            segment_loop,
            first_edge,
            int(prim.n_loops),
            np.ascontiguousarray(prim.circles, dtype=np.float64).reshape(-1, 3),
            np.concatenate([prim.segment_owner, prim.circle_owner]).astype(np.int64),
        )
        self._moving = (
            np.concatenate(paths) if paths else np.zeros((0, 2)),
            np.cumsum([0] + [len(p) for p in paths]).astype(np.int64),
            np.concatenate([mo.path_cumulative for mo in movers]) if movers else np.zeros(0),
            np.array([mo.speed for mo in movers], dtype=np.float64),
            np.array([mo.start_time for mo in movers], dtype=np.float64),
            np.array([mo.loop for mo in movers], dtype=np.bool_),
            course.moving_radii(),
        )
        b = course.bounds
        self._bounds = np.array([b.xmin, b.xmax, b.ymin, b.ymax], dtype=np.float64)
        self._parity = np.zeros(first_edge.shape[0], dtype=np.int64)  # scratch for nearest_primitive

    def at(self, x: float, y: float, t: float) -> tuple[float, int]:
        """(clearance [m], who) with the body centred at (x, y) [m] at time t [s]."""
        c, who = body_clearance(
            float(x),
            float(y),
            float(t),
            self._radius,
            *self._static,
            self._moving,
            self._bounds,
            self._parity,
        )
        return float(c), int(who)

    def many(self, x: FloatArray, y: FloatArray, t: FloatArray) -> tuple[FloatArray, npt.NDArray[np.int64]]:
        """:meth:`at` for each pose (x[i], y[i]) [m] at time t[i] [s]."""
        return body_clearances(
            np.ascontiguousarray(x, dtype=np.float64),
            np.ascontiguousarray(y, dtype=np.float64),
            np.ascontiguousarray(t, dtype=np.float64),
            self._radius,
            *self._static,
            self._moving,
            self._bounds,
            self._parity,
        )
