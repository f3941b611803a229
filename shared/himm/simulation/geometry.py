"""Distances from points to obstacle primitives, and polygon checks.

Obstacles are compiled (see :class:`himm.simulation.course.Primitives`) into

* ``segments`` (m, 4): x0, y0, x1, y1 [m], each optionally an edge of a closed
  loop ``segment_loop[j] >= 0`` (a polygon or the rectangle of a thick wall segment;
  -1 for an open, zero-thickness segment), and
* ``circles`` (c, 3): centre x, y and radius [m].

The distance from a point to the obstacles is the distance to the nearest primitive
surface, 0 inside a closed loop or a disc. Kernels are numba-compiled; the helpers
at the bottom are plain numpy.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]


@njit(cache=True)
def point_segment_distance(px, py, x0, y0, x1, y1):
    """Distance [m] from point (px, py) to the segment (x0, y0)-(x1, y1)."""
    ex = x1 - x0
    ey = y1 - y0
    ee = ex * ex + ey * ey
    s = 0.0
    if ee > 0.0:
        s = ((px - x0) * ex + (py - y0) * ey) / ee
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
    dx = px - (x0 + s * ex)
    dy = py - (y0 + s * ey)
    return math.sqrt(dx * dx + dy * dy)


@njit(cache=True)
def first_edges(segment_loop, n_loops):
    """Index of each closed loop's first edge (-1 for a loop without edges), length >= 1."""
    first_edge = np.full(max(n_loops, 1), -1, dtype=np.int64)
    for j in range(segment_loop.shape[0]):
        loop = segment_loop[j]
        if loop >= 0 and first_edge[loop] < 0:
            first_edge[loop] = j
    return first_edge


@njit(cache=True)
def nearest_primitive(x, y, segments, segment_loop, first_edge, n_loops, circles, parity):
    """(distance [m], index) of the primitive nearest the point (x, y); see
    :func:`distances_to_primitives`. ``parity`` is scratch space of ``first_edge``'s length."""
    m = segments.shape[0]
    best = math.inf
    best_j = -1
    parity[:] = 0
    for j in range(m):
        x0 = segments[j, 0]
        y0 = segments[j, 1]
        x1 = segments[j, 2]
        y1 = segments[j, 3]
        d = point_segment_distance(x, y, x0, y0, x1, y1)
        if d < best:
            best = d
            best_j = j
        loop = segment_loop[j]
        if loop >= 0 and ((y0 > y) != (y1 > y)):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
            if x < xc:
                parity[loop] ^= 1
    for k in range(circles.shape[0]):
        dx = x - circles[k, 0]
        dy = y - circles[k, 1]
        d = math.sqrt(dx * dx + dy * dy) - circles[k, 2]
        if d < 0.0:
            d = 0.0
        if d < best:
            best = d
            best_j = m + k
    for loop in range(n_loops):
        if parity[loop]:
            return 0.0, first_edge[loop]
    return best, best_j


@njit(cache=True)
def distances_to_primitives(px, py, segments, segment_loop, n_loops, circles, out_d, out_index):
    """For each point, the distance to the nearest primitive and that primitive's index.

    Index ``j < m`` is segment j, ``m + k`` is circle k. A point inside a closed loop
    (even-odd rule) or a disc has distance 0 and the index of that loop's first edge
    or that disc.
    """
    first_edge = first_edges(segment_loop, n_loops)
    parity = np.zeros(first_edge.shape[0], dtype=np.int64)
    for i in range(px.shape[0]):
        out_d[i], out_index[i] = nearest_primitive(
            px[i], py[i], segments, segment_loop, first_edge, n_loops, circles, parity
        )


def point_distances(
    px: npt.ArrayLike,
    py: npt.ArrayLike,
    segments: FloatArray,
    segment_loop: npt.NDArray[np.int64],
    n_loops: int,
    circles: FloatArray,
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Distances [m] from points to the nearest primitive, and its index (-1 if none)."""
    x = np.ascontiguousarray(np.atleast_1d(px), dtype=np.float64)
    y = np.ascontiguousarray(np.atleast_1d(py), dtype=np.float64)
    out_d = np.empty(x.shape[0], dtype=np.float64)
    out_i = np.empty(x.shape[0], dtype=np.int64)
    distances_to_primitives(
        x,
        y,
        np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 4),
        np.ascontiguousarray(segment_loop, dtype=np.int64),
        int(n_loops),
        np.ascontiguousarray(circles, dtype=np.float64).reshape(-1, 3),
        out_d,
        out_i,
    )
    return out_d, out_i


def polygon_area(points: FloatArray) -> float:
    """Signed area [m^2] of a polygon (positive when counter-clockwise)."""
    p = np.asarray(points, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _segments_cross(a: FloatArray, b: FloatArray, c: FloatArray, d: FloatArray) -> bool:
    def orient(p: FloatArray, q: FloatArray, r: FloatArray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True

    def on(p: FloatArray, q: FloatArray, r: FloatArray, o: float) -> bool:
        return (
            o == 0
            and min(p[0], q[0]) <= r[0] <= max(p[0], q[0])
            and min(p[1], q[1]) <= r[1] <= max(p[1], q[1])
        )

    return on(a, b, c, o1) or on(a, b, d, o2) or on(c, d, a, o3) or on(c, d, b, o4)


def polygon_is_simple(points: FloatArray) -> bool:
    """Whether no two non-adjacent edges of the closed polygon touch or cross."""
    p = np.asarray(points, dtype=np.float64)
    n = len(p)
    for i in range(n):
        for j in range(i + 1, n):
            if j == i + 1 or (i == 0 and j == n - 1):
                continue
            if _segments_cross(p[i], p[(i + 1) % n], p[j], p[(j + 1) % n]):
                return False
    return True


def sample_polyline(points: FloatArray, spacing: float, closed: bool = False) -> FloatArray:
    """Points along a polyline every ``spacing`` metres or closer, ends included (n, 2)."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if closed:
        p = np.vstack([p, p[:1]])
    if len(p) == 1:
        return p.copy()
    out = [p[:1]]
    for a, b in zip(p[:-1], p[1:], strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / spacing))
        f = np.arange(1, n + 1, dtype=np.float64)[:, None] / n
        out.append(a + f * (b - a))
    return np.vstack(out)
