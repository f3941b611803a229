"""Vector Field Histogram (Borenstein & Koren, IEEE T-RA 7(3), 1991).

From the histogram grid around the robot to a steering direction and a speed:

1. the *active window*, ``window_cells`` x ``window_cells`` cells centred on the robot;
2. each cell with CV c at distance d [m] from the robot centre adds a magnitude
   ``m = c^2 (a - b d)`` (with ``a - b d_max = 0``) to the sector of its direction,
   giving the *polar histogram* h of ``sectors`` sectors (sector k covers directions
   ``[k alpha, (k + 1) alpha)`` CCW from map +x);
3. smoothing: ``h'_k = sum_{|i| < l} (l - |i|) h_{k+i} / (2 l + 1)``, wrapping around;
4. *candidate valleys* are runs of sectors with ``h' < threshold`` (by default the
   density of *recurring* readings, :func:`recurring_reading_threshold`); the valley
   nearest the target direction is chosen. In a wide valley (more than ``s_max``
   sectors) the robot steers ``s_max / 2`` sectors in from the border nearest the
   target (or straight at the target when it lies that far inside); in a narrow
   valley, at its centre;
5. speed ``V' = V_max (1 - min(h'_c, h_m) / h_m)``, with h'_c the smoothed density in
   the current direction of travel, then reduced for high steering rates:
   ``V = V' (1 - min(|omega|, omega_max) / omega_max)``, floored at ``v_min``;
6. when every sector is blocked the robot stops and turns toward the least-blocked
   sector.

All angles are radians in the map frame (REP-103); distances metres; speeds m/s.
:mod:`himm.planning.vfh_plus` adds the refinements of VFH+ on top of the same histogram.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from himm.mapping.certainty import CELL_SIZE, I_PLUS, R_MIN
from himm.mapping.grid import HistogramGrid
from himm.planning.protocol import Command, PlanRequest, RobotLimits, SectorHistogram
from himm.sensing.poses import Pose, wrap_angle

FloatArray = npt.NDArray[np.float64]

#: CARMEL must begin avoiding an obstacle by this distance at V_max (the paper's D, Fig. 2) [m].
AVOIDANCE_DISTANCE = 1.0
#: Distance from the robot centre to its sonar ring [m] (CARMEL's, :class:`himm.sensing.ring.SonarRing`).
RING_RADIUS = 0.40


def window_reach(window_cells: int, cell_size: float = CELL_SIZE) -> float:
    """d_max: distance [m] from the robot centre to the active window's corner cell."""
    return math.sqrt(2.0) * (window_cells - 1) / 2.0 * cell_size


def magnitude(cv: npt.ArrayLike, distance: npt.ArrayLike, d_max: float) -> FloatArray:
    """``m = c^2 (a - b d)`` with a = 1 and ``a - b d_max = 0``: the magnitude falls
    linearly to zero at the window's corner (CVs, distances [m] of any shape)."""
    c = np.asarray(cv, dtype=np.float64)
    return c * c * np.maximum(0.0, 1.0 - np.asarray(distance, dtype=np.float64) / d_max)


def cell_density(cv: float, distance: float, window_cells: int = 33, smoothing: int = 5) -> float:
    """Smoothed density h' [same scale as the threshold] that one lone cell of CV ``cv``
    at ``distance`` [m] from the robot centre gives its own sector."""
    weight = smoothing / (2 * smoothing + 1) if smoothing > 1 else 1.0
    return weight * float(magnitude(cv, distance, window_reach(window_cells)))


def recurring_reading_threshold(
    readings: int = 2, distance: float = AVOIDANCE_DISTANCE, window_cells: int = 33, smoothing: int = 5
) -> float:
    """The default VFH threshold: the density of one cell that ``readings`` readings hit
    (CV = readings * I+) at ``distance`` [m], the paper's avoidance distance D = 1 m.

    The paper's SCV is there "to express our confidence that recurring range readings
    represent actual obstacles (as opposed to single readings, which may be caused by
    noise or crosstalk)". With two readings at 1 m the threshold is 9.1, and a single
    reading (CV 3) can never block a sector on its own: even at the nearest cell the
    sonar reaches (ring radius + r_min = 0.67 m) it makes 2.9.
    """
    return cell_density(readings * I_PLUS, distance, window_cells, smoothing)


#: A single reading at the nearest cell a sonar can reach: what a lone crosstalk echo can do at most.
SINGLE_READING_DENSITY = cell_density(I_PLUS, RING_RADIUS + R_MIN)


@dataclass(frozen=True, slots=True)
class VfhParams:
    """Parameters of the VFH planner.

    Attributes:
        window_cells: side of the active window [cells] (odd).
        sectors: number of polar sectors n (alpha = 2 pi / n).
        smoothing: smoothing half-width l [sectors].
        threshold: density below which a sector is free (on the smoothed scale); by
            default :func:`recurring_reading_threshold` (two readings in one cell at 1 m).
        s_max: valleys wider than this [sectors] are "wide".
        v_max: top speed [m/s].
        v_min: lowest speed when moving [m/s].
        h_m: smoothed density at which the speed reaches zero.
        omega_max: steering rate at which the speed reaches zero [rad/s].
        slow_radius: within this distance of the goal the speed ramps down [m].
    """

    window_cells: int = 33
    sectors: int = 72
    smoothing: int = 5
    threshold: float = recurring_reading_threshold()
    s_max: int = 18
    v_max: float = 0.78
    v_min: float = 0.0
    h_m: float = 300.0
    omega_max: float = 2.0
    slow_radius: float = 0.6

    def __post_init__(self) -> None:
        if self.window_cells < 3 or self.window_cells % 2 == 0:
            raise ValueError(f"window_cells must be an odd number >= 3, got {self.window_cells}")
        if self.sectors < 8:
            raise ValueError(f"sectors must be at least 8, got {self.sectors}")
        if not 0 <= self.smoothing < self.sectors // 2:
            raise ValueError(f"smoothing must lie in 0..{self.sectors // 2 - 1}, got {self.smoothing}")
        if not 1 <= self.s_max <= self.sectors:
            raise ValueError(f"s_max must lie in 1..{self.sectors}, got {self.s_max}")
        for name in ("threshold", "v_max", "v_min", "h_m", "omega_max", "slow_radius"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.h_m <= 0 or self.omega_max <= 0:
            raise ValueError("h_m and omega_max must be positive")

    @property
    def sector_width(self) -> float:
        """alpha [rad]."""
        return 2.0 * math.pi / self.sectors


def active_window(
    grid: HistogramGrid, pose: Pose, window_cells: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """CVs of the active window and each cell's offset from the robot centre.

    Returns (cv, dx, dy) as float arrays of shape (w, w) [cv, m, m].
    """
    s = grid.cell_size
    half = window_cells // 2
    cx, cy = math.floor(pose.x / s), math.floor(pose.y / s)
    cv = grid.region(cx - half, cy - half, cx + half + 1, cy + half + 1).astype(np.float64)
    offsets = (np.arange(-half, half + 1) + 0.5) * s
    dx = (cx * s - pose.x) + offsets[None, :]
    dy = (cy * s - pose.y) + offsets[:, None]
    return cv, np.broadcast_to(dx, cv.shape), np.broadcast_to(dy, cv.shape)


def polar_histogram(
    grid: HistogramGrid, pose: Pose, params: VfhParams, horizon: float = math.inf
) -> FloatArray:
    """The primary polar histogram h (before smoothing), one value per sector.

    Cells farther than ``horizon`` [m] are left out (see :meth:`VfhPlanner.plan`).
    """
    cv, dx, dy = active_window(grid, pose, params.window_cells)
    d = np.hypot(dx, dy)
    m = magnitude(cv, d, window_reach(params.window_cells, grid.cell_size))
    sector = np.floor(np.mod(np.arctan2(dy, dx), 2.0 * math.pi) / params.sector_width).astype(np.int64)
    sector = np.minimum(sector, params.sectors - 1)
    occupied = (cv > 0) & (d <= horizon)
    histogram = np.bincount(sector[occupied], weights=m[occupied], minlength=params.sectors)
    return histogram.astype(np.float64)


def smooth(h: FloatArray, l: int) -> FloatArray:  # noqa: E741 - the paper's name
    """``h'_k = sum_{|i| < l} (l - |i|) h_{k+i} / (2 l + 1)``, wrapping around."""
    if l <= 1:
        return h.astype(np.float64, copy=True)
    out = np.zeros_like(h, dtype=np.float64)
    for i in range(-(l - 1), l):
        out += (l - abs(i)) * np.roll(h, -i)
    return out / (2 * l + 1)


def sector_of(angle: float, params: VfhParams) -> int:
    """Sector index containing direction ``angle`` [rad]."""
    return int(math.floor((angle % (2.0 * math.pi)) / params.sector_width)) % params.sectors


def sector_center(k: float, params: VfhParams) -> float:
    """Direction [rad, wrapped] of the centre of (possibly fractional) sector k."""
    return float(wrap_angle((k + 0.5) * params.sector_width))


def sector_distance(a: int, b: int, n: int) -> int:
    """Sectors between a and b around the circle."""
    d = abs(a - b) % n
    return min(d, n - d)


def valleys(free: npt.NDArray[np.bool_]) -> list[tuple[int, int]]:
    """Circular runs of free sectors as (start, length); [(0, n)] if all are free.

    The runs are listed from the first blocked sector on, around the circle."""
    runs = _valley_runs(np.ascontiguousarray(free, dtype=np.bool_))
    return [(int(start), int(length)) for start, length in runs]


@njit(cache=True)
def _valley_runs(free):  # pragma: no cover - compiled
    """:func:`valleys` as an int64 array of (start, length) rows."""
    n = free.size
    runs = np.empty((max(n, 1), 2), dtype=np.int64)  # no sectors: the one empty run (0, 0)
    first_blocked = -1
    for k in range(n):
        if not free[k]:
            first_blocked = k
            break
    if first_blocked < 0:
        runs[0, 0], runs[0, 1] = 0, n
        return runs[:1]
    count = 0
    length = 0
    for k in range(1, n + 1):  # from just past the first blocked sector, around to it
        idx = (first_blocked + k) % n
        if free[idx]:
            if length == 0:
                runs[count, 0] = idx
            length += 1
        elif length > 0:
            runs[count, 1] = length
            count += 1
            length = 0
    return runs[:count]


def choose_direction(free: npt.NDArray[np.bool_], target: float, params: VfhParams) -> float | None:
    """Steering direction [rad] by the VFH valley rule, or None if no sector is free.

    ``target`` is the direction to the goal [rad]; when it lies deep enough inside a
    wide valley the robot steers exactly at it.
    """
    n = params.sectors
    target_sector = sector_of(target, params)
    runs = valleys(free)
    if not runs:
        return None
    if len(runs) == 1 and runs[0][1] == n:
        return target
    half = params.s_max / 2.0

    def border_distance(run: tuple[int, int]) -> tuple[int, int, int]:
        start, length = run
        end = (start + length - 1) % n
        inside = (target_sector - start) % n < length
        d_start = sector_distance(start, target_sector, n)
        d_end = sector_distance(end, target_sector, n)
        return (0 if inside else min(d_start, d_end)), d_start, d_end

    best = min(runs, key=lambda run: border_distance(run)[0])
    start, length = best
    end = start + length - 1  # may exceed n - 1: positions are unwrapped from start
    _, d_start, d_end = border_distance(best)
    inside = (target_sector - start) % n < length
    if length > params.s_max:
        if inside:
            position = start + (target_sector - start) % n
            # Keep s_max / 2 sectors from the valley's borders, else go straight at the target.
            clamped = min(max(position, start + half), end - half)
            return target if clamped == position else sector_center(clamped, params)
        near_start = d_start <= d_end
        return sector_center(start + half if near_start else end - half, params)
    return sector_center(start + (length - 1) / 2.0, params)


def commanded_speed(
    h_smoothed: FloatArray,
    heading: float,
    steer: float,
    dt: float,
    distance_to_goal: float,
    params: VfhParams,
) -> float:
    """Speed [m/s]: slowed by obstacle density ahead, by the steering rate and near the goal."""
    h_c = float(h_smoothed[sector_of(heading, params)])
    v = params.v_max * (1.0 - min(h_c, params.h_m) / params.h_m)
    omega = abs(float(wrap_angle(steer - heading))) / max(dt, 1e-6)
    v *= 1.0 - min(omega, params.omega_max) / params.omega_max
    if params.slow_radius > 0 and distance_to_goal < params.slow_radius:
        v *= distance_to_goal / params.slow_radius
    return float(max(v, params.v_min)) if v > 0 else 0.0


class VfhPlanner:
    """The 1991 VFH: stateless apart from its parameters; one :meth:`plan` per control cycle."""

    name = "vfh"
    uses_readings = False

    def __init__(self, params: VfhParams | None = None) -> None:
        self.params = params if params is not None else VfhParams()

    def reset(self) -> None:
        """Nothing to forget: VFH keeps no state between cycles."""

    def plan(self, request: PlanRequest) -> Command:
        """Plan one cycle: histogram of the active window, valley, speed law.

        Cells beyond ``request.horizon`` are ignored: obstacles beyond the final goal
        cannot block the way to it (without this a goal next to a wall is unreachable,
        the wall filling the goal's sector).
        """
        p = self.params
        pose, target = request.pose, request.target_direction
        distance = math.hypot(request.target[0] - pose.x, request.target[1] - pose.y)
        h = smooth(polar_histogram(request.grid, pose, p, request.horizon), p.smoothing)
        shown = SectorHistogram(h, p.threshold)
        steer = choose_direction(h < p.threshold, target, p)
        if steer is None:
            least = int(np.argmin(h))
            return Command(0.0, sector_center(least, p), blocked=True, histogram=shown)
        speed = commanded_speed(h, request.heading, steer, request.dt, distance, p)
        return Command(speed, steer, histogram=shown)


def create(limits: RobotLimits) -> VfhPlanner:
    """The registry's factory: the paper's parameters, with the robot's top speed."""
    return VfhPlanner(VfhParams(v_max=limits.v_max))
