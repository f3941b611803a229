"""The compiled histogram grid against the paper and against the plain-Python reference."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.mapping.certainty import HimmParams, ParameterError
from himm.mapping.grid import CellBounds, HistogramGrid, cell_center, world_to_cell
from himm.mapping.kernels import TILE
from himm.mapping.reference import ReferenceGrid, axis_cells


def reference_cells(ref: ReferenceGrid) -> dict[tuple[int, int], int]:
    return dict(ref.cells)


def grid_cells(grid: HistogramGrid) -> dict[tuple[int, int], int]:
    xy, cv = grid.known_cells()
    return {(int(a), int(b)): int(c) for (a, b), c in zip(xy, cv, strict=True)}


# ---------------------------------------------------------------- the paper's rule


def test_table_one_growth_rate_operator() -> None:
    """Table I of the paper: eight readings over six cells give OCS 999 with the GRO."""
    grid = HistogramGrid()
    a, b, c, d, e, f = (10, 10), (11, 10), (10, 11), (11, 11), (12, 11), (12, 12)
    expected = [3, 6, 6, 12, 12, 15, 15, 15]
    for cell, want in zip([a, a, b, b, c, d, e, f], expected, strict=True):
        assert grid.increment(*cell) == want
    assert [grid.cv(*cell) for cell in (a, b, c, d, e, f)] == [6, 12, 12, 15, 15, 15]
    assert grid.ocs(*a) == 6**2 + 12**2 + 12**2 + 15**2 + 15**2 + 15**2 == 999


def test_without_gro_the_same_readings_give_ocs_108() -> None:
    grid = HistogramGrid(HimmParams(gro=False))
    for cell in [(10, 10), (10, 10), (11, 10), (11, 10), (10, 11), (11, 11), (12, 11), (12, 12)]:
        grid.increment(*cell)
    assert grid.ocs(10, 10) == 108


def test_stationary_sensor_saturates_one_cell() -> None:
    """Five readings on one cell: CV = 15 and SCV = 225, as in section 3.2."""
    grid = HistogramGrid()
    for _ in range(5):
        grid.apply([0.05], [0.05], [0.0], [1.0])
    assert grid.cv(10, 0) == 15
    assert grid.ocs(10, 0) == 225


def test_reading_decrements_the_axis_and_increments_the_measured_cell() -> None:
    grid = HistogramGrid()
    for ix in range(10):
        grid.apply_delta([[ix, 0]], [5])
    grid.apply([0.05], [0.05], [0.0], [1.03])  # measured cell (10, 0)
    assert [grid.cv(ix, 0) for ix in range(10)] == [4] * 10
    assert grid.cv(10, 0) == 3 + 4 // 2  # the GRO adds half of neighbour (9, 0)
    assert grid.cv(11, 0) == 0 and not grid.is_known(11, 0)


def test_no_echo_clears_out_to_r_max_and_increments_nothing() -> None:
    grid = HistogramGrid()
    grid.apply_delta([[ix, 0] for ix in range(25)], [2] * 25)
    for r in (math.inf, 2.0, 7.5):
        grid.apply([0.05], [0.05], [0.0], [r])
    # cells 0..19 lie before the R_max cell (20, 0): three decrements each.
    assert [grid.cv(ix, 0) for ix in range(20)] == [0] * 20
    assert [grid.cv(ix, 0) for ix in range(20, 25)] == [2] * 5


@pytest.mark.parametrize(
    "x, y, theta, r",
    [
        (0.0, 0.0, 0.0, 0.26),  # below R_min
        (0.0, 0.0, 0.0, -1.0),
        (0.0, 0.0, 0.0, math.nan),
        (math.nan, 0.0, 0.0, 1.0),
        (0.0, math.inf, 0.0, 1.0),
        (0.0, 0.0, math.nan, 1.0),
        (2e6, 0.0, 0.0, 1.0),  # beyond MAX_COORDINATE
    ],
)
def test_bad_readings_are_rejected_and_counted(x: float, y: float, theta: float, r: float) -> None:
    grid = HistogramGrid()
    result = grid.apply([x, 0.05], [y, 0.05], [theta, 0.0], [r, 1.0])
    assert result == (1, 1)
    assert grid.readings_rejected == 1 and grid.readings_applied == 1
    assert grid.cv(10, 0) == 3  # the good reading after the bad one still applies


def test_clamping_at_zero_and_cv_max() -> None:
    grid = HistogramGrid(HimmParams(gro=False))
    for _ in range(10):
        grid.increment(3, 3)
        grid.decrement(5, 5)
    assert grid.cv(3, 3) == 15 and grid.cv(5, 5) == 0
    assert grid.is_known(5, 5)


def test_negative_coordinates_use_floor() -> None:
    assert world_to_cell(-0.01, -0.1, 0.1) == (-1, -1)
    assert world_to_cell(0.0, 0.099, 0.1) == (0, 0)
    assert cell_center(-1, 2, 0.1) == pytest.approx((-0.05, 0.25))
    grid = HistogramGrid()
    grid.apply([-3.05], [-7.05], [math.pi], [1.0])  # measured cell floor(-4.05 / 0.1) = -41
    assert grid.cv(-41, -71) == 3
    assert grid.cv(-31, -71) == 0 and grid.is_known(-31, -71)


def test_region_layout_rows_are_y_columns_are_x() -> None:
    grid = HistogramGrid()
    grid.apply_delta([[-1, -1], [2, 0], [0, 1]], [7, 9, 11])
    region = grid.region(-1, -1, 3, 2)
    assert region.shape == (3, 4)
    assert region[0, 0] == 7 and region[1, 3] == 9 and region[2, 1] == 11
    assert region.sum() == 27
    assert grid.known_region(-1, -1, 3, 2).sum() == 3
    with pytest.raises(ValueError):
        grid.region(3, 0, 2, 1)


def test_bounds_and_dense_cover_exactly_the_known_cells() -> None:
    grid = HistogramGrid()
    assert grid.bounds() is None
    grid.apply_delta([[-70, 5], [130, -200]], [1, 0])
    assert grid.bounds() == CellBounds(-70, -200, 131, 6)
    dense = grid.dense()
    assert dense.cv.shape == (206, 201) and dense.known.sum() == 2
    assert dense.cv[5 - (-200), 0] == 1


def test_memory_grows_with_the_area_explored() -> None:
    grid = HistogramGrid()
    grid.apply([0.05], [0.05], [0.0], [1.0])
    assert grid.tile_count == 1
    # A robot far away: tiles appear there, nothing in between.
    grid.apply([1000.05], [-500.05], [0.0], [1.0])
    assert grid.tile_count == 2
    assert grid.cv(math.floor(1001.05 / 0.1), math.floor(-500.05 / 0.1)) == 3


def test_permanent_map_threshold() -> None:
    grid = HistogramGrid()
    grid.apply_delta([[0, 0], [1, 0], [2, 0]], [11, 12, 15])
    cells, values = grid.permanent_cells()
    assert sorted(map(tuple, cells.tolist())) == [(1, 0), (2, 0)]
    assert sorted(values.tolist()) == [12, 15]
    assert len(grid.permanent_cells(threshold=15)[0]) == 1


def test_ocs_follows_eight_connectivity_only_over_nonzero_cells() -> None:
    grid = HistogramGrid()
    grid.apply_delta([[0, 0], [1, 1], [3, 1], [5, 5]], [2, 3, 4, 5])
    assert grid.ocs(0, 0) == 4 + 9  # (1,1) is a diagonal neighbour; (3,1) is not
    assert grid.ocs(3, 1) == 16
    assert grid.ocs(9, 9) == 0


def test_parameters_are_validated_naming_the_field() -> None:
    with pytest.raises(ParameterError, match="cell_size"):
        HimmParams(cell_size=0.0)
    with pytest.raises(ParameterError, match="r_max"):
        HimmParams(r_max=0.1)
    with pytest.raises(ParameterError, match="cv_max"):
        HimmParams(cv_max=300)
    assert HimmParams().replace(gro=False).gro is False


def test_apply_rejects_mismatched_arrays() -> None:
    with pytest.raises(ValueError, match="one length"):
        HistogramGrid().apply([0.0, 1.0], [0.0], [0.0], [1.0])
    one, two = np.zeros(1), np.zeros(2)  # float64 arrays go to the kernel as they are
    with pytest.raises(ValueError, match="one length"):
        HistogramGrid().apply(two, one, one, one)
    with pytest.raises(ValueError, match="one length"):
        HistogramGrid().apply(one, one, one, two)


def test_apply_takes_any_array_like_alike() -> None:
    """Lists, read-only arrays (as the wire decodes them), strided, unaligned or integer
    arrays: the same grid as contiguous float64 arrays."""
    rng = np.random.default_rng(3)
    x, y = rng.uniform(-5, 5, 40), rng.uniform(-5, 5, 40)
    theta, r = rng.uniform(-math.pi, math.pi, 40), rng.uniform(0.3, 2.5, 40)
    want = HistogramGrid()
    want.apply(x, y, theta, r)
    readonly = [np.frombuffer(a.tobytes()) for a in (x, y, theta, r)]
    strided = [np.repeat(a, 2)[::2] for a in (x, y, theta, r)]
    unaligned = [np.frombuffer(b"\0" + a.tobytes(), offset=1) for a in (x, y, theta, r)]
    assert not readonly[0].flags.writeable and not unaligned[0].flags.aligned
    for readings in (readonly, strided, unaligned, [a.tolist() for a in (x, y, theta, r)]):
        grid = HistogramGrid()
        assert grid.apply(*readings) == (40, 0)
        assert grid.same_as(want)
    ints = HistogramGrid()
    ints.apply(np.array([0, 1]), np.array([0, 1]), np.array([0, 0]), np.array([1, 1]))
    floats = HistogramGrid()
    floats.apply([0.0, 1.0], [0.0, 1.0], [0.0, 0.0], [1.0, 1.0])
    assert ints.same_as(floats)


# ---------------------------------------------------------------- change tracking


def test_changes_since_lists_changed_and_newly_known_cells() -> None:
    grid = HistogramGrid()
    grid.apply([0.05], [0.05], [0.0], [1.0])
    point = grid.checkpoint()
    cells, values = grid.changes_since(point)
    assert len(cells) == 0
    grid.apply([0.05], [0.05], [0.0], [1.0])  # axis cells stay 0 (unchanged), (10, 0): 3 -> 6
    cells, values = grid.changes_since(point)
    assert cells.tolist() == [[10, 0]] and values.tolist() == [6]
    grid.apply([0.05], [0.05], [math.pi / 2], [0.5])  # new cells become known
    cells, _ = grid.changes_since(point)
    assert len(cells) == 1 + 4 + 1  # (0, 0) was known already; (0, 1)..(0, 4) and (0, 5) are new
    with pytest.raises(ValueError):
        grid.changes_since(10_000)


def test_replica_from_deltas_is_identical() -> None:
    rng = np.random.default_rng(3)
    master, replica = HistogramGrid(), HistogramGrid()
    point = master.checkpoint()
    for _ in range(50):
        n = 24
        master.apply(
            rng.uniform(-8, 8, n), rng.uniform(-8, 8, n), rng.uniform(-4, 4, n), rng.uniform(0.2, 2.3, n)
        )
        cells, values = master.changes_since(point)
        point = master.checkpoint()
        replica.apply_delta(cells, values)
        assert replica.same_as(master)
    snapshot = HistogramGrid.from_cells(*master.known_cells())
    assert snapshot.same_as(master)


# ---------------------------------------------------------------- compiled == reference

coords = st.floats(min_value=-14.0, max_value=14.0, allow_nan=False)
# Ranges cover rejected (< R_min, negative, NaN), echoes, the R_max edge and no-echo.
ranges = st.one_of(
    st.floats(min_value=-0.5, max_value=2.6, allow_nan=False),
    st.sampled_from([math.nan, math.inf, 2.0, 0.27, 0.2699999]),
)
angles = st.one_of(
    st.floats(min_value=-7.0, max_value=7.0, allow_nan=False),
    st.sampled_from([0.0, math.pi / 2, math.pi, -math.pi / 4, math.nan]),
)
origins = st.one_of(coords, st.sampled_from([6.4, -6.4, 0.0, -0.05, 12.8, math.inf, math.nan]))
readings = st.lists(st.tuples(origins, origins, angles, ranges), min_size=1, max_size=120)


@settings(max_examples=150, deadline=None)
@given(readings, st.booleans(), st.sampled_from([0.1, 0.05, 0.37]))
def test_compiled_grid_equals_reference(batch: list, gro: bool, cell_size: float) -> None:
    params = HimmParams(gro=gro, cell_size=cell_size)
    grid, ref = HistogramGrid(params, initial_tiles=1), ReferenceGrid(params)
    x, y, theta, r = (np.array(col, dtype=np.float64) for col in zip(*batch, strict=True))
    # Split the batch at an arbitrary point: a call boundary must not matter.
    cut = len(batch) // 3
    got = tuple(
        map(
            sum,
            zip(
                grid.apply(x[:cut], y[:cut], theta[:cut], r[:cut]),
                grid.apply(x[cut:], y[cut:], theta[cut:], r[cut:]),
                strict=True,
            ),
        )
    )
    assert got == ref.apply(x, y, theta, r)
    assert grid_cells(grid) == reference_cells(ref)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(-200, 200), st.integers(-200, 200), st.booleans()), max_size=80))
def test_single_cell_operations_equal_reference(ops: list) -> None:
    grid, ref = HistogramGrid(initial_tiles=1), ReferenceGrid()
    for ix, iy, up in ops:
        if up:
            assert grid.increment(ix, iy) == ref.increment(ix, iy)
        else:
            assert grid.decrement(ix, iy) == ref.decrement(ix, iy)
    assert grid_cells(grid) == reference_cells(ref)


@settings(max_examples=100, deadline=None)
@given(st.integers(-100, 100), st.integers(-100, 100), st.integers(-40, 40), st.integers(-40, 40))
def test_axis_cells_are_a_connected_line_of_max_extent(x0: int, y0: int, dx: int, dy: int) -> None:
    cells = axis_cells(x0, y0, x0 + dx, y0 + dy)
    assert len(cells) == max(abs(dx), abs(dy))
    path = [*cells, (x0 + dx, y0 + dy)]
    assert path[0] == (x0, y0)
    for (ax, ay), (bx, by) in zip(path, path[1:], strict=False):
        assert max(abs(ax - bx), abs(ay - by)) == 1


def test_tile_borders_are_crossed_like_anywhere_else() -> None:
    edge = TILE * 0.1
    grid, ref = HistogramGrid(), ReferenceGrid()
    x = np.array([edge - 0.05, edge + 0.05, -edge + 0.05, -0.05])
    y = np.array([edge - 0.05, -0.05, edge - 0.05, -edge + 0.05])
    theta = np.array([math.pi / 4, 3 * math.pi / 4, -math.pi / 4, math.pi])
    for _ in range(4):
        grid.apply(x, y, theta, np.full(4, 1.2))
        ref.apply(x, y, theta, np.full(4, 1.2))
    assert grid_cells(grid) == reference_cells(ref)
    assert grid.tile_count >= 4


def brute_force_changes(grid: HistogramGrid, point: int) -> dict[tuple[int, int], int]:
    """Every cell whose stamp is newer than ``point``, found by reading every tile."""
    out: dict[tuple[int, int], int] = {}
    table = grid._table()
    for slot in range(grid.tile_count):
        tx, ty = int(table[slot, 0]), int(table[slot, 1])
        for ly, lx in zip(*np.nonzero(grid._stamps[slot] > point), strict=True):
            state = int(grid._cells[slot, ly, lx])
            out[(tx * TILE + int(lx), ty * TILE + int(ly))] = state - 1 if state > 0 else 0
    return out


# A batch of readings, or a delta of cells (the replica's path), between checkpoints.
steps = st.lists(
    st.one_of(
        st.lists(st.tuples(coords, coords, angles, ranges), min_size=1, max_size=30),
        st.lists(
            st.tuples(st.integers(-300, 300), st.integers(-300, 300), st.integers(0, 15)),
            min_size=1,
            max_size=30,
        ),
    ),
    min_size=1,
    max_size=12,
)


@settings(max_examples=120, deadline=None)
@given(steps, st.data())
def test_changes_since_any_checkpoint_equals_a_scan_of_every_tile(
    step_list: list, data: st.DataObject
) -> None:
    # initial_tiles=1: the pool and the directory grow, and the journal is compacted and
    # rebuilt, while checkpoints are held.
    grid = HistogramGrid(initial_tiles=1)
    points = [grid.checkpoint()]
    for step in step_list:
        if len(step[0]) == 4:
            x, y, t, r = (np.array(c, dtype=np.float64) for c in zip(*step, strict=True))
            grid.apply(x, y, t, r)
        else:
            grid.apply_delta([(ix, iy) for ix, iy, _ in step], [v for _, _, v in step])
        points.append(grid.checkpoint())
        if data.draw(st.booleans()):  # the box, grown from the last one asked for, is exact
            cells, _ = grid.known_cells()
            expected_box = (
                CellBounds(*(int(v) for v in cells.min(axis=0)), *(int(v) + 1 for v in cells.max(axis=0)))
                if len(cells)
                else None
            )
            assert grid.bounds() == expected_box
    for point in data.draw(st.lists(st.sampled_from(points), min_size=1, max_size=4)):
        cells, values = grid.changes_since(point)
        got = {(int(ix), int(iy)): int(v) for (ix, iy), v in zip(cells, values, strict=True)}
        assert len(got) == len(cells)  # no cell twice
        expected = brute_force_changes(grid, point)
        assert got == expected
        tiles = {(int(tx), int(ty)) for tx, ty in grid.changed_tiles_since(point)}
        assert tiles == {(ix >> 6, iy >> 6) for ix, iy in expected}


def test_changed_tiles_since_costs_the_journal_not_the_map() -> None:
    grid = HistogramGrid()
    grid.apply_delta([(tx * TILE, 0) for tx in range(200)], [1] * 200)
    point = grid.checkpoint()
    grid.apply_delta([(5 * TILE + 3, 7)], [9])
    assert grid.changed_tiles_since(point).tolist() == [[5, 0]]
    assert grid._journal().shape[0] <= 201
    for _ in range(2000):  # many epochs touching one tile: the journal stays bounded
        grid.increment(5 * TILE, 1)
        grid.checkpoint()
    assert grid._journal().shape[0] <= 3 * 200 + 200
    assert grid.changed_tiles_since(point).tolist() == [[5, 0]]
    states = grid.tile_states(5, 0)
    assert states is not None and states[7, 3] == 10
    assert {(tx, ty) for tx, ty, _ in grid.tiles()} == {(tx, 0) for tx in range(200)}
