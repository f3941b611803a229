"""The speed limit ``himm bench mapper`` holds the HIMM kernel against: a minimal numba loop.

:func:`dense_walk` applies readings by the same rule as
:func:`himm.mapping.kernels.apply_readings` (the same floats, the same integer line from
the sensor's cell to the measured cell, I- on the cells before it, I+ with the GRO on it;
states 0 = unknown, else 1 + CV) to one dense array that holds the whole workload, with
nothing else: no tiles or directory to look up, no change stamps, no checks of the
readings beyond the range (the benchmark's readings are all finite and in reach), a
store on every cell whether it changed or not, and the walk on a flat index (one add a
step, indexed unsigned so that no negative-index wraparound is computed, as the kernel
does). What the kernel does on top of this loop is what a grid needs: unbounded sparse
storage, change tracking for deltas, rejecting bad readings.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from numba import njit

from himm.mapping.certainty import HimmParams


@njit(cache=True)
def _walk(
    xs, ys, thetas, ranges, flat, width, ix_off, iy_off, cell, r_min, r_max, i_plus, i_minus, cv_max, gro
):
    keep = i_minus + 1
    for i in range(xs.shape[0]):
        at = np.uint64(i)  # unsigned: no wraparound of negative indices to compute
        d = ranges[at]
        if not d >= r_min:  # NaN or short
            continue
        x = xs[at]
        y = ys[at]
        theta = thetas[at]
        echo = d < r_max
        length = d if echo else r_max
        ix0 = math.floor(x / cell)
        iy0 = math.floor(y / cell)
        ix1 = math.floor((x + length * math.cos(theta)) / cell)
        iy1 = math.floor((y + length * math.sin(theta)) / cell)
        adx = abs(ix1 - ix0)
        ady = abs(iy1 - iy0)
        sx = 1 if ix0 < ix1 else -1
        sy = width if iy0 < iy1 else -width
        if adx >= ady:
            n_major, n_minor, major, minor = adx, ady, sx, sy
        else:
            n_major, n_minor, major, minor = ady, adx, sy, sx
        err = n_major >> 1
        k = (iy0 - iy_off) * width + (ix0 - ix_off)
        for _ in range(n_major):
            at = np.uint64(k)
            state = flat[at]
            flat[at] = state - i_minus if state > keep else 1
            k += major
            err -= n_minor
            if err < 0:
                k += minor
                err += n_major
        if echo:
            at = np.uint64(k)
            state = flat[at]
            new_cv = (state - 1 if state > 0 else 0) + i_plus
            if gro:
                total = 0
                for off in (-width - 1, -width, -width + 1, -1, 1, width - 1, width, width + 1):
                    neighbour = flat[np.uint64(k + off)]
                    if neighbour > 0:
                        total += neighbour - 1
                new_cv += total >> 1
            flat[at] = (cv_max if new_cv > cv_max else new_cv) + 1


class DenseWalk:
    """A dense state array over the cells of a workload, and :func:`_walk` to fill it."""

    def __init__(self, x: npt.NDArray[np.float64], y: npt.NDArray[np.float64], params: HimmParams) -> None:
        """Room for readings from sensor origins ``x``, ``y`` [m]: their box grown by r_max and a cell."""
        s = params.cell_size
        margin = math.ceil(params.r_max / s) + 2
        self.ix0 = math.floor(float(x.min()) / s) - margin
        self.iy0 = math.floor(float(y.min()) / s) - margin
        self.width = math.floor(float(x.max()) / s) + margin - self.ix0 + 1
        self.height = math.floor(float(y.max()) / s) + margin - self.iy0 + 1
        self.params = params
        self.states = np.zeros((self.height, self.width), dtype=np.uint8)

    def apply(
        self,
        x: npt.NDArray[np.float64],
        y: npt.NDArray[np.float64],
        theta: npt.NDArray[np.float64],
        r: npt.NDArray[np.float64],
    ) -> None:
        """Apply readings (origin [m], axis direction [rad], range [m]) in order."""
        p = self.params
        _walk(
            x,
            y,
            theta,
            r,
            self.states.reshape(-1),
            self.width,
            self.ix0,
            self.iy0,
            p.cell_size,
            p.r_min,
            p.r_max,
            p.i_plus,
            p.i_minus,
            p.cv_max,
            p.gro,
        )
