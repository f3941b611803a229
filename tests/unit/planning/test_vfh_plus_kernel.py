"""The compiled sector sum of VFH+'s enlarged histogram is the array form to the last bit."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.planning.vfh_plus import _enlarged_sum
from himm.sensing.poses import wrap_angle

TWO_PI = 2.0 * math.pi
#: np.mod's range ends and the centres' neighbours, where a different wrap would show
EDGES = [0.0, TWO_PI, float(np.nextafter(TWO_PI, 0.0)), 5e-324, math.pi, float(np.nextafter(math.pi, 4.0))]


def array_form(centers: np.ndarray, beta: np.ndarray, gamma: np.ndarray, magnitude: np.ndarray) -> np.ndarray:
    """The 1998 formulation as :func:`enlarged_histogram` computed it before the kernel."""
    hit = np.abs(wrap_angle(centers[None, :] - beta[:, None])) <= gamma[:, None]
    return (hit * magnitude[:, None]).sum(axis=0)


@settings(max_examples=300, deadline=None)
@given(
    sectors=st.sampled_from([8, 36, 72, 90, 180]),
    seed=st.integers(0, 2**32 - 1),
    cells=st.integers(0, 300),
    on_centres=st.booleans(),
)
def test_the_kernel_adds_the_same_magnitudes_to_the_same_sectors(
    sectors: int, seed: int, cells: int, on_centres: bool
) -> None:
    rng = np.random.default_rng(seed)
    width = TWO_PI / sectors
    if on_centres:  # cells exactly on sector centres and borders
        beta = np.mod((rng.integers(0, sectors, cells) + rng.choice([0.0, 0.5, 1.0], cells)) * width, TWO_PI)
    else:
        beta = np.mod(np.arctan2(rng.normal(size=cells), rng.normal(size=cells)), TWO_PI)
    beta[: cells // 4] = rng.choice(EDGES, cells // 4)
    d = rng.uniform(0.05, 2.5, cells)
    gamma = np.arcsin(np.minimum(1.0, 0.55 / d))
    magnitude = rng.integers(1, 16, cells).astype(np.float64) ** 2 * np.maximum(0.0, 2.0 - (d / 1.6) ** 2)
    centers = (np.arange(sectors) + 0.5) * width
    expected = array_form(centers, beta, gamma, magnitude)
    got = _enlarged_sum(centers, beta, gamma, magnitude)
    assert got.dtype == expected.dtype and np.array_equal(got, expected)
