"""The compiled dilation of the global planner's obstacles is the offset-by-offset one."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.planning.global_planner import _dilate


def by_offsets(coarse: np.ndarray, radius: float) -> np.ndarray:
    """Every obstacle cell shifted by every offset within ``radius``, as occupancy() did it."""
    h, w = coarse.shape
    r = math.ceil(radius)
    blocked = np.zeros_like(coarse)
    ys, xs = np.nonzero(coarse)
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            if dx * dx + dy * dy <= radius * radius:
                yy, xx = ys + dy, xs + dx
                keep = (yy >= 0) & (yy < h) & (xx >= 0) & (xx < w)
                blocked[yy[keep], xx[keep]] = True
    return blocked


@settings(max_examples=200, deadline=None)
@given(
    h=st.integers(1, 40),
    w=st.integers(1, 40),
    density=st.floats(0.0, 0.3),
    radius=st.sampled_from([0.0, 0.5, 1.0, 1.5, 2.0, 2.25, 2.5, 3.0, 4.7]),
    seed=st.integers(0, 2**32 - 1),
)
def test_the_dilation_blocks_the_same_cells(h: int, w: int, density: float, radius: float, seed: int) -> None:
    coarse = np.random.default_rng(seed).random((h, w)) < density
    assert np.array_equal(_dilate(coarse, radius), by_offsets(coarse, radius))
