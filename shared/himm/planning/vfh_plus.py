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
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from himm.mapping.certainty import CELL_SIZE, I_PLUS
from himm.mapping.grid import HistogramGrid
from himm.planning.protocol import Command, PlanRequest, RobotLimits, SectorHistogram
from himm.planning.vfh import (
    AVOIDANCE_DISTANCE,
    VfhParams,
    commanded_speed,
    sector_center,
    sector_distance,
    sector_of,
    valleys,
)
from himm.planning.vfh_plus_window import WindowGeometry, window_pass
from himm.sensing.poses import Pose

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


def window_geometry(params: VfhPlusParams, horizon: float = math.inf, speed: float = 0.0) -> WindowGeometry:
    """What VFH+'s window pass needs of ``params``: the enlargement, the sector centres,
    the horizon [m] and the turning radius at ``speed`` [m/s] (``v / omega_max``)."""
    p = params.base
    return WindowGeometry(
        window_cells=p.window_cells,
        centers=_sector_centers(p.sectors, p.sector_width),
        r_rs=params.robot_radius + params.safety_distance,
        horizon=horizon,
        turn_radius=speed / p.omega_max,
    )


def enlarged_histogram(
    grid: HistogramGrid, pose: Pose, params: VfhPlusParams, horizon: float = math.inf
) -> FloatArray:
    """Primary polar histogram H^p at ``pose`` with cells enlarged by robot radius + safety
    distance; cells farther than ``horizon`` [m] are left out."""
    return window_pass(grid, pose, pose.yaw, window_geometry(params, horizon))[0]


def turning_mask(
    grid: HistogramGrid, pose: Pose, heading: float, speed: float, params: VfhPlusParams
) -> npt.NDArray[np.bool_]:
    """Sectors reachable given the turning limits at ``speed`` [m/s] heading ``heading``
    [rad] (True = reachable)."""
    return window_pass(grid, pose, heading, window_geometry(params, speed=speed))[1]


@lru_cache(maxsize=16)
def _sector_centers(sectors: int, width: float) -> FloatArray:
    """Direction of each sector's centre [rad], ``(k + 0.5) alpha`` (read-only, shared)."""
    centers = np.arange(sectors, dtype=np.float64) + 0.5
    centers *= width
    centers.flags.writeable = False
    return centers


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
        geometry = window_geometry(params, request.horizon, request.speed)
        primary, reachable = window_pass(request.grid, pose, heading, geometry)
        self._binary = np.where(
            primary > params.tau_high, True, np.where(primary < params.tau_low, False, self._binary)
        )
        masked = self._binary | ~reachable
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
