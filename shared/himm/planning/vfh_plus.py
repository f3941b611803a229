"""VFH+ (Ulrich & Borenstein, ICRA 1998): the refinements on top of :mod:`himm.planning.vfh`.

1. *Enlarged cells*: every occupied cell is grown by ``r_rs = robot_radius +
   safety_distance``; a cell at distance d blocks all sectors within
   ``gamma = asin(r_rs / d)`` of its direction, so the robot's width is explicit.
   Magnitude ``m = c^2 (a - b d^2)`` with ``a - b d_max^2 = 1`` (d_max: half the
   window's side), so even the farthest cell in the window counts.
2. *Binary histogram with hysteresis*: a sector becomes blocked above
   ``tau_high`` and free below ``tau_low``; between them it keeps its last state,
   which stops the steering from flickering. By default (:func:`plus_thresholds`) the
   same evidence as the 1991 VFH's threshold blocks: one cell with two readings
   (CV 6) at the paper's avoidance distance, 1 m; and a blocked sector frees again
   once what is left there is worth no more than a single reading (CV 3) at 1 m.
3. *Masked histogram*: with the current speed v and the steering-rate limit, the
   robot's trajectory bends with radius ``r = v / omega_max``; obstacles within
   ``r + r_rs`` of the right or left turning-circle centre close off every
   direction beyond them on that side.
4. *Cost function* over candidate directions (valley centres of narrow valleys;
   ``s_max / 2`` in from each border of wide ones, and the target if it lies
   between): ``g = mu1 D(c, target) + mu2 D(c, heading) + mu3 D(c, previous)``,
   D the angular difference in sectors; the default weights are 5 / 2 / 2.

Angles are radians in the map frame; distances metres; speeds m/s.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from numba import njit

from himm.mapping.certainty import CELL_SIZE, I_PLUS
from himm.mapping.grid import HistogramGrid
from himm.planning.protocol import Command, PlanRequest, RobotLimits, SectorHistogram
from himm.planning.vfh import (
    AVOIDANCE_DISTANCE,
    VfhParams,
    active_window,
    commanded_speed,
    sector_center,
    sector_distance,
    sector_of,
    valleys,
)
from himm.sensing.poses import Pose, wrap_angle

FloatArray = npt.NDArray[np.float64]


def plus_magnitudes(
    cv: npt.ArrayLike, distance: npt.ArrayLike, window_cells: int, cell_size: float
) -> FloatArray:
    """Magnitudes ``c^2 (a - b d^2)`` (``a - b d_max^2 = 1``) of cells of CV ``cv`` at
    ``distance`` [m] from the robot centre; d_max is half the window's side."""
    d_max = (window_cells - 1) / 2.0 * cell_size
    c = np.asarray(cv, dtype=np.float64)
    return c * c * np.maximum(0.0, 2.0 - (np.asarray(distance, dtype=np.float64) / d_max) ** 2)


def plus_magnitude(cv: float, distance: float, window_cells: int = 33, cell_size: float = CELL_SIZE) -> float:
    """The magnitude of one cell (see :func:`plus_magnitudes`)."""
    return float(plus_magnitudes(cv, distance, window_cells, cell_size))


def plus_thresholds(distance: float = AVOIDANCE_DISTANCE, window_cells: int = 33) -> tuple[float, float]:
    """(tau_low, tau_high): the magnitude of one cell holding one reading (CV 3) and two
    readings (CV 6) at ``distance`` [m]; 14.5 and 58.0 with the defaults."""
    return plus_magnitude(I_PLUS, distance, window_cells), plus_magnitude(2 * I_PLUS, distance, window_cells)


_TAU_LOW, _TAU_HIGH = plus_thresholds()


@dataclass(frozen=True, slots=True)
class VfhPlusParams:
    """Parameters of VFH+ (on top of :class:`himm.planning.vfh.VfhParams`).

    Attributes:
        base: window, sectors, s_max, speed law and goal handling shared with VFH.
        robot_radius: body radius [m].
        safety_distance: extra clearance added to the robot radius [m].
        tau_low, tau_high: hysteresis thresholds of the binary histogram (by default
            :func:`plus_thresholds`: one and two readings in one cell at 1 m).
        mu_target, mu_heading, mu_previous: cost weights (mu_target > the other two
            makes the robot goal-seeking).
    """

    base: VfhParams = VfhParams(s_max=16, h_m=1000.0)
    robot_radius: float = 0.40
    safety_distance: float = 0.15
    tau_low: float = _TAU_LOW
    tau_high: float = _TAU_HIGH
    mu_target: float = 5.0
    mu_heading: float = 2.0
    mu_previous: float = 2.0

    def __post_init__(self) -> None:
        for name in (
            "robot_radius",
            "safety_distance",
            "tau_low",
            "tau_high",
            "mu_target",
            "mu_heading",
            "mu_previous",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value}")
        if self.tau_low > self.tau_high:
            raise ValueError(f"tau_low ({self.tau_low}) must not exceed tau_high ({self.tau_high})")


Window = tuple[FloatArray, FloatArray, FloatArray]


def enlarged_histogram(
    grid: HistogramGrid,
    pose: Pose,
    params: VfhPlusParams,
    horizon: float = math.inf,
    window: Window | None = None,
) -> FloatArray:
    """Primary polar histogram H^p with cells enlarged by robot radius + safety distance.

    Cells farther than ``horizon`` [m] are left out. ``window``: the active window at
    ``pose`` (:func:`~himm.planning.vfh.active_window`) if the caller has it already.
    """
    p = params.base
    cv, dx, dy = window if window is not None else active_window(grid, pose, p.window_cells)
    occupied = (cv > 0) & (np.hypot(dx, dy) <= horizon)
    if not occupied.any():
        return np.zeros(p.sectors)
    c = cv[occupied]
    x, y = dx[occupied], dy[occupied]
    d = np.hypot(x, y)
    magnitude = plus_magnitudes(c, d, p.window_cells, grid.cell_size)
    beta = np.mod(np.arctan2(y, x), 2.0 * math.pi)
    r_rs = params.robot_radius + params.safety_distance
    gamma = np.arcsin(np.minimum(1.0, r_rs / np.maximum(d, 1e-9)))
    # Sector k (centre (k + 0.5) alpha) is hit when it lies within gamma of beta.
    centers = (np.arange(p.sectors) + 0.5) * p.sector_width
    return _enlarged_sum(centers, beta, gamma, magnitude)


@njit(cache=True)
def _enlarged_sum(centers, beta, gamma, magnitude):  # pragma: no cover - compiled
    """``h[k] = sum of magnitude[i] over the cells i with |wrap(centers[k] - beta[i])| <= gamma[i]``.

    The same arithmetic as the array form ``(hit * magnitude[:, None]).sum(axis=0)`` with
    ``wrap(a) = (a + pi) % 2 pi - pi`` (for beta in [0, 2 pi], as ``np.mod`` gives it):
    cells added in order, so the sums are the same to the last bit (a cell that misses
    adds 0.0, which changes nothing), without the cells x sectors arrays in between.
    """
    out = np.zeros(centers.size)
    two_pi = 2.0 * math.pi
    for i in range(beta.size):
        b, g, m = beta[i], gamma[i], magnitude[i]
        for k in range(centers.size):
            # x % 2 pi for x in (-pi, 3 pi) (centres and beta lie in [0, 2 pi]) without
            # fmod: below 0 the remainder is x + 2 pi (the same addition % does), from
            # 2 pi on x - 2 pi, exact (Sterbenz), as fmod is; else x itself.
            x = centers[k] - b + math.pi
            if x >= two_pi:
                x -= two_pi
            elif x < 0.0:
                x += two_pi
            if abs(x - math.pi) <= g:
                out[k] += m
    return out


def turning_mask(
    grid: HistogramGrid,
    pose: Pose,
    heading: float,
    speed: float,
    params: VfhPlusParams,
    window: Window | None = None,
) -> npt.NDArray[np.bool_]:
    """Sectors reachable given the turning limits (True = reachable); ``window`` as in
    :func:`enlarged_histogram`."""
    p = params.base
    n = p.sectors
    radius = speed / p.omega_max
    reachable = np.ones(n, dtype=bool)
    if radius <= 1e-3:
        return reachable  # a synchro-drive at rest turns on the spot
    cv, dx, dy = window if window is not None else active_window(grid, pose, p.window_cells)
    occupied = cv > 0
    x, y = dx[occupied], dy[occupied]
    if x.size == 0:
        return reachable
    r_rs = params.robot_radius + params.safety_distance
    # Turning-circle centres, right (-90 deg) and left (+90 deg) of the heading.
    right = (radius * math.cos(heading - math.pi / 2), radius * math.sin(heading - math.pi / 2))
    left = (radius * math.cos(heading + math.pi / 2), radius * math.sin(heading + math.pi / 2))
    rel = wrap_angle(np.arctan2(y, x) - heading)  # cell direction relative to the heading
    limit_right, limit_left = -math.pi, math.pi
    blocks_right = np.hypot(x - right[0], y - right[1]) < radius + r_rs
    blocks_left = np.hypot(x - left[0], y - left[1]) < radius + r_rs
    if np.any(blocks_right & (rel < 0)):
        limit_right = float(rel[blocks_right & (rel < 0)].max())
    if np.any(blocks_left & (rel > 0)):
        limit_left = float(rel[blocks_left & (rel > 0)].min())
    sector_rel = wrap_angle((np.arange(n) + 0.5) * p.sector_width - heading)
    reachable &= (sector_rel >= limit_right) & (sector_rel <= limit_left)
    return reachable


class VfhPlusPlanner:
    """VFH+; keeps the binary histogram and previous direction between cycles."""

    name = "vfh+"
    uses_readings = False

    def __init__(self, params: VfhPlusParams | None = None) -> None:
        self.params = params if params is not None else VfhPlusParams()
        self._binary = np.zeros(self.params.base.sectors, dtype=bool)  # True = blocked
        self._previous: float | None = None

    def reset(self) -> None:
        """Forget the hysteresis state and the previous direction."""
        self._binary[:] = False
        self._previous = None

    def plan(self, request: PlanRequest) -> Command:
        """Plan one cycle (see :meth:`himm.planning.vfh.VfhPlanner.plan`); the measured
        speed sets the turning-limit mask."""
        params = self.params
        p = params.base
        pose, heading = request.pose, request.heading
        target = request.target_direction
        distance = math.hypot(request.target[0] - pose.x, request.target[1] - pose.y)
        window = active_window(request.grid, pose, p.window_cells)  # once for both
        primary = enlarged_histogram(request.grid, pose, params, request.horizon, window)
        self._binary = np.where(
            primary > params.tau_high, True, np.where(primary < params.tau_low, False, self._binary)
        )
        masked = self._binary | ~turning_mask(request.grid, pose, heading, request.speed, params, window)
        shown = SectorHistogram(masked.astype(np.float64), 0.5)
        runs = valleys(~masked)
        if not runs:
            least = int(np.argmin(primary))
            return Command(0.0, sector_center(least, p), blocked=True, histogram=shown)
        best = min(self._candidates(runs, sector_of(target, p)), key=self._cost(target, heading))
        steer = target if best == sector_of(target, p) else sector_center(best, p)
        self._previous = steer
        speed = commanded_speed(primary, heading, steer, request.dt, distance, p)
        return Command(speed, steer, histogram=shown)

    def _candidates(self, runs: list[tuple[int, int]], k_t: int) -> list[float]:
        """Candidate sectors: narrow valleys' centres; s_max / 2 in from each border of a
        wide one, and the target's sector if it lies that far inside."""
        p = self.params.base
        n = p.sectors
        candidates: list[float] = []
        for start, length in runs:
            if length == n:
                candidates.append(k_t)
                continue
            end = start + length - 1
            if length <= p.s_max:
                candidates.append(start + (length - 1) / 2.0)
                continue
            candidates += [start + p.s_max / 2.0, end - p.s_max / 2.0]
            offset = (k_t - start) % n
            if offset < length and p.s_max / 2.0 <= offset <= length - 1 - p.s_max / 2.0:
                candidates.append(start + offset)
        return candidates

    def _cost(self, target: float, heading: float) -> Callable[[float], float]:
        """g = mu1 D(c, target) + mu2 D(c, heading) + mu3 D(c, previous), D in sectors."""
        params, p = self.params, self.params.base
        n = p.sectors
        k_t, k_h = sector_of(target, p), sector_of(heading, p)
        k_prev = sector_of(self._previous, p) if self._previous is not None else k_h

        def cost(c: float) -> float:
            k = int(round(c)) % n
            return (
                params.mu_target * sector_distance(k, k_t, n)
                + params.mu_heading * sector_distance(k, k_h, n)
                + params.mu_previous * sector_distance(k, k_prev, n)
            )

        return cost


def create(limits: RobotLimits) -> VfhPlusPlanner:
    """The registry's factory: the default parameters, with the robot's top speed and radius."""
    plus = VfhPlusParams()
    return VfhPlusPlanner(
        replace(plus, base=replace(plus.base, v_max=limits.v_max), robot_radius=limits.radius)
    )
