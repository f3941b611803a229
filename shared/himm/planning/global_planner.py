"""A global path on the robot's own histogram grid, for VFH to follow.

VFH is a local method: a goal behind a wall or inside a U-shaped obstacle traps it
(the local-minimum problem every VFH user meets; VFH* answers it with a look-ahead).
Here the answer is the classic split: an A* path over a coarse occupancy grid made
from the HIMM map itself (cells with CV >= ``occupied_cv``, dilated by the robot's
radius plus a margin; unknown space counts as free, so the plan is optimistic and is
redone as the map fills in), and VFH steers toward a *carrot*, the point
``lookahead`` metres along that path. Nothing here knows the true world.

Distances are metres in the map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from himm.mapping.grid import HistogramGrid

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class GlobalPlannerParams:
    """Attributes:
    resolution: side of a planning cell [m].
    occupied_cv: HIMM cells with at least this CV are obstacles.
    inflation: obstacles are grown by this much (robot radius + margin) [m].
    lookahead: the carrot's distance along the path [m].
    margin: the search box extends this far beyond start and goal [m].
    replan_period: how often the harness or planner service replans [s].
    max_cells: the most planning cells one search may cover; a goal farther than the
        box this allows is planned toward through the farthest point on the way to it
        that fits (replanned as the robot moves), so memory is bounded whatever the goal.
    """

    resolution: float = 0.2
    occupied_cv: int = 4
    inflation: float = 0.45
    lookahead: float = 1.5
    margin: float = 4.0
    replan_period: float = 0.96
    max_cells: int = 250_000

    def __post_init__(self) -> None:
        for name in ("resolution", "inflation", "lookahead", "margin", "replan_period"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if self.occupied_cv < 1:
            raise ValueError(f"occupied_cv must be at least 1, got {self.occupied_cv}")
        if self.max_cells < 1024:
            raise ValueError(f"max_cells must be at least 1024, got {self.max_cells}")

    @property
    def reach(self) -> float:
        """The farthest [m] from the start a search goes: a square box of max_cells
        planning cells, less the margins."""
        return max(self.resolution, math.sqrt(self.max_cells) * self.resolution - 2.0 * self.margin)


def waypoint_within_reach(
    start: tuple[float, float], goal: tuple[float, float], params: GlobalPlannerParams
) -> tuple[float, float]:
    """``goal``, or the point toward it at the planner's reach if it lies farther [m]."""
    dx, dy = goal[0] - start[0], goal[1] - start[1]
    distance = math.hypot(dx, dy)
    if not math.isfinite(distance) or distance <= params.reach / math.sqrt(2.0):
        return goal
    scale = params.reach / math.sqrt(2.0) / distance
    return (start[0] + dx * scale, start[1] + dy * scale)


def occupancy(
    grid: HistogramGrid, x0: float, y0: float, x1: float, y1: float, params: GlobalPlannerParams
) -> tuple[npt.NDArray[np.bool_], float, float]:
    """Coarse blocked-cell mask of the box [x0, x1) x [y0, y1) and its lower-left corner [m]."""
    s = grid.cell_size
    k = max(1, round(params.resolution / s))  # fine cells per planning cell
    step = k * s
    cx0, cy0 = math.floor(x0 / step) * k, math.floor(y0 / step) * k
    cx1, cy1 = math.ceil(x1 / step) * k, math.ceil(y1 / step) * k
    cv = grid.region(cx0, cy0, cx1, cy1)
    h, w = cv.shape[0] // k, cv.shape[1] // k
    coarse = cv[: h * k, : w * k].reshape(h, k, w, k).max(axis=(1, 3)) >= params.occupied_cv
    return _dilate(coarse, params.inflation / step), cx0 * s, cy0 * s


@njit(cache=True)
def _dilate(coarse, radius):  # pragma: no cover - compiled
    """``coarse`` grown by a disc: every cell within ``radius`` [cells] (dx^2 + dy^2 <=
    radius^2, offsets in whole cells) of a True cell, clipped to the box."""
    h, w = coarse.shape
    r = math.ceil(radius)
    blocked = np.zeros_like(coarse)
    for y in range(h):
        for x in range(w):
            if not coarse[y, x]:
                continue
            for dy in range(-r, r + 1):
                yy = y + dy
                if yy < 0 or yy >= h:
                    continue
                for dx in range(-r, r + 1):
                    xx = x + dx
                    if 0 <= xx < w and dx * dx + dy * dy <= radius * radius:
                        blocked[yy, xx] = True
    return blocked


def plan_path(
    grid: HistogramGrid,
    start: tuple[float, float],
    goal: tuple[float, float],
    params: GlobalPlannerParams | None = None,
) -> FloatArray | None:
    """A* path (k, 2) [m] from start to goal around known obstacles, or None if there is
    none. A goal beyond the planner's reach is planned toward (see ``max_cells``)."""
    p = params if params is not None else GlobalPlannerParams()
    goal = waypoint_within_reach(start, goal, p)
    x0 = min(start[0], goal[0]) - p.margin
    y0 = min(start[1], goal[1]) - p.margin
    x1 = max(start[0], goal[0]) + p.margin
    y1 = max(start[1], goal[1]) + p.margin
    blocked, ox, oy = occupancy(grid, x0, y0, x1, y1, p)
    step = max(1, round(p.resolution / grid.cell_size)) * grid.cell_size
    h, w = blocked.shape

    def cell(pt: tuple[float, float]) -> tuple[int, int]:
        return (min(w - 1, max(0, int((pt[0] - ox) // step))), min(h - 1, max(0, int((pt[1] - oy) // step))))

    s_cell, g_cell = cell(start), cell(goal)
    # The robot is where it is: never let its own cell (or the goal's) be the obstacle.
    blocked[s_cell[1], s_cell[0]] = False
    blocked[g_cell[1], g_cell[0]] = False
    parent, found = _astar(blocked, s_cell[0], s_cell[1], g_cell[0], g_cell[1])
    if not found:
        return None
    cells = []
    node = g_cell[1] * w + g_cell[0]
    while node >= 0:
        cells.append((node % w, node // w))
        node = parent[node]
    cells.reverse()
    points = [(ox + (cx + 0.5) * step, oy + (cy + 0.5) * step) for cx, cy in cells]
    points[0], points[-1] = start, goal
    return np.asarray(points, dtype=np.float64)


@njit(cache=True)
def _astar(blocked, sx, sy, gx, gy):  # pragma: no cover - compiled
    """A* over the free cells of ``blocked`` (8-connected, no corner cutting, Euclidean
    heuristic). Returns (parent index per cell, -1 for none; whether the goal was reached)."""
    h, w = blocked.shape
    n = h * w
    best = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    heap_f = np.empty(8 * n + 1)
    heap_i = np.empty(8 * n + 1, dtype=np.int64)
    size = 0
    start, goal = sy * w + sx, gy * w + gx
    best[start] = 0.0
    heap_f[0] = math.hypot(gx - sx, gy - sy)
    heap_i[0] = start
    size = 1
    while size > 0:
        node = heap_i[0]
        size -= 1
        # pop: move the last item to the root and sift it down
        f_last, i_last = heap_f[size], heap_i[size]
        k = 0
        while True:
            child = 2 * k + 1
            if child >= size:
                break
            if child + 1 < size and heap_f[child + 1] < heap_f[child]:
                child += 1
            if heap_f[child] >= f_last:
                break
            heap_f[k], heap_i[k] = heap_f[child], heap_i[child]
            k = child
        heap_f[k], heap_i[k] = f_last, i_last
        if closed[node]:
            continue
        closed[node] = True
        if node == goal:
            return parent, True
        x, y = node % w, node // w
        for dy in range(-1, 2):
            for dx in range(-1, 2):
                if dx == 0 and dy == 0:
                    continue
                nx, ny = x + dx, y + dy
                if nx < 0 or ny < 0 or nx >= w or ny >= h or blocked[ny, nx]:
                    continue
                if dx != 0 and dy != 0 and (blocked[y, nx] or blocked[ny, x]):
                    continue  # no corner cutting between two blocked cells
                nb = ny * w + nx
                cost = best[node] + (1.4142135623730951 if dx != 0 and dy != 0 else 1.0)
                if cost < best[nb]:
                    best[nb] = cost
                    parent[nb] = node
                    # push and sift up
                    k = size
                    size += 1
                    f = cost + math.hypot(gx - nx, gy - ny)
                    while k > 0:
                        up = (k - 1) // 2
                        if heap_f[up] <= f:
                            break
                        heap_f[k], heap_i[k] = heap_f[up], heap_i[up]
                        k = up
                    heap_f[k], heap_i[k] = f, nb
    return parent, False


def carrot(path: FloatArray, position: tuple[float, float], lookahead: float) -> tuple[float, float]:
    """The point ``lookahead`` metres along ``path`` beyond the path point nearest ``position``
    (the first of equally near ones). ValueError for a path without points."""
    if len(path) == 0:
        raise ValueError("a carrot needs a path with at least one point")
    x, y = _carrot(
        np.ascontiguousarray(path, dtype=np.float64), float(position[0]), float(position[1]), lookahead
    )
    return float(x), float(y)


@njit(cache=True)
def _carrot(path, px, py, lookahead):  # pragma: no cover - compiled
    """:func:`carrot` in one compiled call, once a cycle: the nearest point by hypot,
    then a walk along the segments' lengths (hypot of each step) from there."""
    n = path.shape[0]
    if n == 1:
        return path[0, 0], path[0, 1]
    nearest, best = 0, math.inf
    for i in range(n):
        d = math.hypot(path[i, 0] - px, path[i, 1] - py)
        if d < best:
            nearest, best = i, d
    remaining = lookahead
    for i in range(nearest, n - 1):
        ax, ay, bx, by = path[i, 0], path[i, 1], path[i + 1, 0], path[i + 1, 1]
        seg = math.hypot(bx - ax, by - ay)
        if seg >= remaining:
            t = remaining / seg if seg > 0 else 0.0
            return ax + t * (bx - ax), ay + t * (by - ay)
        remaining -= seg
    return path[n - 1, 0], path[n - 1, 1]
