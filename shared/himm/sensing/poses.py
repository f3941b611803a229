"""Planar poses and their interpolation in time.

Poses are REP-103 map-frame poses: x, y [m], yaw [rad, CCW from +x]. Times are
seconds on one clock (simulated or wall). Used for in-motion sampling: each sonar
reading is projected from the pose at its own firing instant, interpolated from
the odometry history around it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from numba import njit

FloatArray = npt.NDArray[np.float64]


class Pose(NamedTuple):
    """A planar pose: x, y [m] and yaw [rad, CCW from +x]."""

    x: float
    y: float
    yaw: float


def wrap_angle(angle: npt.ArrayLike) -> FloatArray:
    """Angle(s) wrapped to [-pi, pi) [rad]."""
    a = np.asarray(angle, dtype=np.float64)
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def interpolate_poses(
    t: npt.ArrayLike,
    times: npt.ArrayLike,
    xs: npt.ArrayLike,
    ys: npt.ArrayLike,
    yaws: npt.ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Poses at instants ``t`` [s], linearly interpolated from a sampled trajectory.

    ``times`` must be non-decreasing. Yaw is interpolated along the shorter arc
    between samples (the samples are unwrapped first), so a turn through +-pi
    interpolates correctly. Instants outside ``[times[0], times[-1]]`` get the
    nearest end pose. Returns (x, y, yaw) arrays, yaw wrapped to [-pi, pi).
    """
    tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
    ts = np.asarray(times, dtype=np.float64)
    if ts.ndim != 1 or ts.size == 0:
        raise ValueError("need at least one pose sample")
    if ts.size > 1 and np.any(np.diff(ts) < 0):
        raise ValueError("pose sample times must be non-decreasing")
    samples = np.column_stack(
        [ts] + [np.broadcast_to(np.asarray(v, dtype=np.float64), ts.shape) for v in (xs, ys, yaws)]
    )
    return poses_at(tt, samples, 0.0)


@njit(cache=True)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def _arc(d):
    """The turn ``d`` [rad] the short way round; a half turn keeps its sign (as np.unwrap)."""
    w = _wrap(d)
    return math.pi if w == -math.pi and d > 0.0 else w


@njit(cache=True)
def poses_at(t, samples, max_extrapolation_s):
    """Poses (x, y, yaw) at instants ``t`` [s] from rows (t, x, y, yaw) of ``samples`` in
    time order (not checked): linear between the two samples around each instant, yaw along
    the shorter arc between them; before the first sample its pose, after the last the
    last pose, or for up to ``max_extrapolation_s`` [s] beyond it the pose moved on at the
    velocity between the last two samples (when they are apart in time)."""
    n = samples.shape[0]
    out_x = np.empty(t.shape[0])
    out_y = np.empty(t.shape[0])
    out_yaw = np.empty(t.shape[0])
    t_last = samples[n - 1, 0]
    span = t_last - samples[n - 2, 0] if n >= 2 else 0.0
    for i in range(t.shape[0]):
        ti = t[i]
        if ti <= samples[0, 0]:
            j, f = 0, 0.0
        elif ti >= t_last:
            j, f = n - 1, 0.0
        else:
            lo, hi = 0, n - 1  # samples[lo, 0] < ti < samples[hi, 0]
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if samples[mid, 0] <= ti:
                    lo = mid
                else:
                    hi = mid
            j, f = lo, (ti - samples[lo, 0]) / (samples[hi, 0] - samples[lo, 0])
        x, y, yaw = samples[j, 1], samples[j, 2], samples[j, 3]
        if f > 0.0:
            x += f * (samples[j + 1, 1] - x)
            y += f * (samples[j + 1, 2] - y)
            yaw += f * _arc(samples[j + 1, 3] - yaw)
        ahead = min(ti - t_last, max_extrapolation_s)
        if ahead > 0.0 and span > 0.0:
            p = samples[n - 2]
            x += (x - p[1]) / span * ahead
            y += (y - p[2]) / span * ahead
            yaw += _wrap(yaw - p[3]) / span * ahead
        out_x[i] = x
        out_y[i] = y
        out_yaw[i] = _wrap(yaw)
    return out_x, out_y, out_yaw


class PoseHistory:
    """A bounded, time-ordered buffer of poses that answers "where was the robot at t?".

    Args:
        max_samples: how many of the newest samples to keep.

    Samples live in preallocated arrays (compacted when full), so a query costs no
    conversion: the sonar gateway asks 24 times per scan per robot.
    """

    def __init__(self, max_samples: int = 256) -> None:
        if max_samples < 1:
            raise ValueError("max_samples must be at least 1")
        self._max = max_samples
        self._data = np.empty((2 * max_samples, 4), dtype=np.float64)  # t, x, y, yaw
        self._lo = 0
        self._hi = 0

    def __len__(self) -> int:
        return self._hi - self._lo

    def append(self, t: float, pose: Pose) -> None:
        """Add the pose at time t [s]; t must not be older than the newest sample."""
        if self._hi > self._lo and t < self._data[self._hi - 1, 0]:
            raise ValueError(f"pose at t={t} is older than the newest sample t={self._data[self._hi - 1, 0]}")
        if self._hi == len(self._data):
            keep = self._data[self._hi - self._max + 1 : self._hi].copy()
            self._data[: len(keep)] = keep
            self._lo, self._hi = 0, len(keep)
        self._data[self._hi] = (t, pose.x, pose.y, pose.yaw)
        self._hi += 1
        if self._hi - self._lo > self._max:
            self._lo = self._hi - self._max

    @property
    def span(self) -> tuple[float, float] | None:
        """(oldest, newest) sample times [s], or None when empty."""
        if self._hi == self._lo:
            return None
        return float(self._data[self._lo, 0]), float(self._data[self._hi - 1, 0])

    def at(self, t: float) -> Pose:
        """Pose at time t [s] (interpolated; clamped to the oldest/newest sample)."""
        x, y, yaw = self.at_many(np.array([t]))
        return Pose(float(x[0]), float(y[0]), float(yaw[0]))

    def at_many(
        self, t: npt.ArrayLike, max_extrapolation_s: float = 0.0
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Poses at many instants [s] as (x, y, yaw) arrays.

        Instants after the newest sample are extrapolated at the velocity between the
        two newest samples, for at most ``max_extrapolation_s`` [s] (then held): a pose
        source sampled at 25 Hz is up to 40 ms behind the newest sonar firing, and
        holding the last pose that long misplaces a 2 m reading by ~8 cm when the
        robot turns at 120 deg/s. 0 (the default) holds the newest pose.
        """
        if self._hi == self._lo:
            raise LookupError("no pose samples yet")
        data = self._data[self._lo : self._hi]
        tt = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=np.float64)))
        return poses_at(tt, data, float(max_extrapolation_s))


def mounted_poses(
    x: npt.ArrayLike, y: npt.ArrayLike, yaw: npt.ArrayLike, mounts: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Map-frame poses (x, y [m], axis [rad]) of sensors mounted at ``mounts`` (rows of body-
    frame x, y [m] and yaw [rad]: x forward, y left) on a robot at ``x, y, yaw`` (one pose,
    or one per sensor, e.g. interpolated at each firing instant)."""
    m = np.asarray(mounts, dtype=np.float64).reshape(-1, 3)
    rx, ry, ryaw = (np.asarray(v, dtype=np.float64) for v in (x, y, yaw))
    c, s = np.cos(ryaw), np.sin(ryaw)
    ox = rx + c * m[:, 0] - s * m[:, 1]
    oy = ry + s * m[:, 0] + c * m[:, 1]
    return ox, oy, wrap_angle(ryaw + m[:, 2])
