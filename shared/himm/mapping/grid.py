"""The HIMM histogram grid (Borenstein & Koren, sections 3.1 and 3.2).

A sparse, unbounded grid of square cells in the map frame (REP-103: x forward/east,
y left/north, metres; angles in radians counter-clockwise from +x). Cell (ix, iy)
covers ``[ix * s, (ix + 1) * s) x [iy * s, (iy + 1) * s)`` with ``s = cell_size``, so
``ix = floor(x / s)``; negative coordinates work like positive ones.

Each cell holds a certainty value CV in 0..15 and is either *unknown* (no reading
has reached it) or *known*. Memory grows with the area explored: 64 x 64-cell tiles
are created on first touch. The update rule runs in compiled code
(:mod:`himm.mapping.kernels`); :mod:`himm.mapping.reference` holds a plain-Python reference
of the same rule.

Change tracking: :meth:`HistogramGrid.checkpoint` returns a point in the grid's
history; :meth:`HistogramGrid.changes_since` returns every cell changed after it, as
(cells, values). A replica that applies those deltas in order with
:meth:`HistogramGrid.apply_delta` holds an identical grid (CVs and known cells). A
journal of the tiles changed in each epoch makes both :meth:`~HistogramGrid.changes_since`
and :meth:`~HistogramGrid.changed_tiles_since` (what the archive writes a version from)
cost the change, not the map.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from himm.mapping import kernels
from himm.mapping.certainty import MAX_COORDINATE, PERMANENT_CV, HimmParams

FloatArray = npt.NDArray[np.float64]
CellArray = npt.NDArray[np.int32]  # shape (n, 2): columns ix, iy
TileArray = npt.NDArray[np.int64]  # shape (n, 2): columns tx, ty
ValueArray = npt.NDArray[np.uint8]

#: Largest span of the tile directory per axis, in tiles (64 cells each): 8192 tiles
#: = 52 km at 10 cm cells. Readings that would stretch a map beyond it are rejected.
MAX_DIRECTORY_SPAN = 8192


#: ``tuple.__new__``: a NamedTuple without its Python-level ``__new__`` (per scan).
_new_tuple = tuple.__new__
#: The per-scan kernel and its "done" status, without the module attribute lookups.
_apply_readings = kernels.apply_readings
_DONE = kernels.DONE


class ApplyResult(NamedTuple):
    """Outcome of one :meth:`HistogramGrid.apply` call."""

    applied: int
    rejected: int


class CellBounds(NamedTuple):
    """Half-open cell box ``ix0 <= ix < ix1``, ``iy0 <= iy < iy1``."""

    ix0: int
    iy0: int
    ix1: int
    iy1: int

    @property
    def width(self) -> int:
        return self.ix1 - self.ix0

    @property
    def height(self) -> int:
        return self.iy1 - self.iy0


@dataclass(frozen=True)
class DenseMap:
    """A box of the grid as arrays, row-major from the lower-left cell (ix0, iy0).

    ``cv[r, c]`` is the CV of cell ``(ix0 + c, iy0 + r)``; ``known`` marks observed cells.
    """

    cv: ValueArray
    known: npt.NDArray[np.bool_]
    ix0: int
    iy0: int
    cell_size: float


def reading_arrays(
    x: npt.ArrayLike, y: npt.ArrayLike, theta: npt.ArrayLike, r: npt.ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Readings as the compiled updates take them: contiguous, aligned float64 arrays of one length.

    Args:
        x, y: sensor origin of each reading in the map frame [m].
        theta: direction of the acoustic axis [rad, CCW from +x].
        r: measured range [m].

    Raises:
        ValueError: the four are not 1-D arrays of one length.
    """
    xs = np.require(x, np.float64, ("C", "A"))
    ys = np.require(y, np.float64, ("C", "A"))
    ts = np.require(theta, np.float64, ("C", "A"))
    rs = np.require(r, np.float64, ("C", "A"))
    if xs.ndim != 1 or not (xs.shape == ys.shape == ts.shape == rs.shape):
        raise ValueError(
            f"x, y, theta and r must be 1-D arrays of one length, got shapes "
            f"{xs.shape}, {ys.shape}, {ts.shape}, {rs.shape}"
        )
    return xs, ys, ts, rs


def world_to_cell(x: float, y: float, cell_size: float) -> tuple[int, int]:
    """Index (ix, iy) of the cell containing map-frame point (x, y) [m]."""
    return int(np.floor(x / cell_size)), int(np.floor(y / cell_size))


def cell_center(ix: int, iy: int, cell_size: float) -> tuple[float, float]:
    """Map-frame centre (x, y) [m] of cell (ix, iy)."""
    return (ix + 0.5) * cell_size, (iy + 0.5) * cell_size


class HistogramGrid:
    """Sparse histogram grid updated by the HIMM rule; see the module docstring."""

    def __init__(self, params: HimmParams | None = None, *, initial_tiles: int = 16) -> None:
        self.params = params if params is not None else HimmParams()
        p = self.params
        rule = np.zeros(kernels.N_PARAMS, dtype=np.float64)
        rule[kernels.P_CELL] = p.cell_size
        rule[kernels.P_R_MIN] = p.r_min
        rule[kernels.P_R_MAX] = p.r_max
        rule[kernels.P_MAX_COORD] = MAX_COORDINATE
        rule[kernels.P_I_PLUS] = p.i_plus
        rule[kernels.P_I_MINUS] = p.i_minus
        rule[kernels.P_CV_MAX] = p.cv_max
        rule[kernels.P_GRO] = int(p.gro)
        capacity = max(1, initial_tiles)
        # The cells and their stamps in one store, and the rest (the rule's parameters
        # included) in one index: the per-scan kernel call unpacks two arrays, not five.
        self._store = kernels.store_of(capacity)
        self._cells, self._stamps = kernels.split_store(self._store)
        self._epoch = 1
        self._index = kernels.index_of(
            rule,
            self._epoch,
            0,
            (-4, -4),
            np.full((8, 8), -1, dtype=np.int64),
            np.zeros((capacity, kernels.TABLE_WORDS), dtype=np.int64),
        )
        self.readings_applied = 0
        self.readings_rejected = 0
        self._bounds_cache: tuple[int, CellBounds | None] | None = None  # (checkpoint, box then)

    # ------------------------------------------------------------------ properties
    @property
    def cell_size(self) -> float:
        """Side of a cell [m]."""
        return self.params.cell_size

    @property
    def tile_count(self) -> int:
        """Number of 64 x 64-cell tiles allocated so far."""
        return int(self._index[kernels.I_TILES])

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the grid's arrays."""
        return int(self._store.nbytes + self._index.nbytes)

    # ------------------------------------------------------------------ readings
    def apply(
        self,
        x: npt.ArrayLike,
        y: npt.ArrayLike,
        theta: npt.ArrayLike,
        r: npt.ArrayLike,
    ) -> ApplyResult:
        """Apply sonar readings in the order given.

        Args:
            x, y: sensor origin of each reading in the map frame [m].
            theta: direction of the acoustic axis [rad, CCW from +x].
            r: measured range [m]; ``>= r_max`` or ``+inf`` means no echo.

        Readings with a non-finite or out-of-range origin, a NaN, negative or
        below-``r_min`` range are rejected (counted, grid untouched).
        """
        # One kernel call for a scan in the common case: float64 arrays go in as they
        # are (the kernel takes no other type), anything else is converted first. This
        # runs once per scan, so the common case is kept to the call and two sums.
        try:
            status, start, applied, rejected = _apply_readings(x, y, theta, r, 0, self._index, self._store)
        except TypeError:
            x, y, theta, r = reading_arrays(x, y, theta, r)
            status, start, applied, rejected = _apply_readings(x, y, theta, r, 0, self._index, self._store)
        if status != _DONE:
            applied, rejected = self._resume(x, y, theta, r, status, start, applied, rejected)
        self.readings_applied += applied
        self.readings_rejected += rejected
        return _new_tuple(ApplyResult, (applied, rejected))

    def _resume(
        self,
        xs: npt.ArrayLike,
        ys: npt.ArrayLike,
        ts: npt.ArrayLike,
        rs: npt.ArrayLike,
        status: int,
        start: int,
        applied: int,
        rejected: int,
    ) -> tuple[int, int]:
        """Go on with an :meth:`apply` the kernel stopped at reading ``start`` with
        ``status``: grow the storage and resume, until done; the call's (applied, rejected)."""
        if status == kernels.BAD_SHAPES:
            reading_arrays(xs, ys, ts, rs)  # raises the ValueError that names the shapes
        while status != kernels.DONE:  # the storage must grow first
            if not self._make_room(status):
                rejected += 1  # the map would outgrow MAX_DIRECTORY_SPAN
                start += 1
            status, start, n_ok, n_bad = _apply_readings(xs, ys, ts, rs, start, self._index, self._store)
            applied += n_ok
            rejected += n_bad
        return applied, rejected

    # ------------------------------------------------------------------ single cells
    def increment(self, ix: int, iy: int) -> int:
        """Increment one cell by I+ (with the GRO if on); returns its new CV."""
        slot = self._tile_for_cell(ix, iy)
        self._journal_room()
        return int(kernels.increment_cell(self._index, self._cells, self._stamps, slot, ix, iy))

    def decrement(self, ix: int, iy: int) -> int:
        """Decrement one cell by I- (floor 0); returns its new CV."""
        slot = self._tile_for_cell(ix, iy)
        self._journal_room()
        return int(kernels.decrement_cell(self._index, self._cells, self._stamps, slot, ix, iy))

    def cv(self, ix: int, iy: int) -> int:
        """Certainty value of cell (ix, iy); 0 for an unknown cell."""
        state = self._state(ix, iy)
        return state - 1 if state > 0 else 0

    def is_known(self, ix: int, iy: int) -> bool:
        """Whether any reading has reached cell (ix, iy)."""
        return self._state(ix, iy) > 0

    # ------------------------------------------------------------------ areas
    def region(self, ix0: int, iy0: int, ix1: int, iy1: int) -> ValueArray:
        """CVs of the half-open box ``[ix0, ix1) x [iy0, iy1)`` as uint8[iy1 - iy0, ix1 - ix0].

        Row r, column c is cell (ix0 + c, iy0 + r): row 0 is the lowest y.
        """
        states = self._region_states(ix0, iy0, ix1, iy1)
        return np.where(states > 0, states - 1, 0).astype(np.uint8)

    def states(self, ix0: int, iy0: int, ix1: int, iy1: int) -> ValueArray:
        """States of the box (0 unknown, CV + 1 known), laid out like :meth:`region`; reads
        only the tiles the box meets."""
        return self._region_states(ix0, iy0, ix1, iy1)

    def known_region(self, ix0: int, iy0: int, ix1: int, iy1: int) -> npt.NDArray[np.bool_]:
        """Known-cell mask of the box, laid out like :meth:`region`."""
        return self._region_states(ix0, iy0, ix1, iy1) > 0

    def bounds(self) -> CellBounds | None:
        """Smallest half-open box holding every known cell, or None if none is known.

        Known cells never become unknown, so the box only grows: after the first call it
        is the last box grown by the tiles changed since (a checkpoint of its own), and
        costs the change, not the map."""
        cached = self._bounds_cache
        if cached is None:
            box = self._bounds_of(np.arange(self.tile_count))
        else:
            point, box = cached
            grown = self._bounds_of(kernels.changed_slots(point, self._index))
            box = grown if box is None else box if grown is None else _union(box, grown)
        self._bounds_cache = (self.checkpoint(), box)
        return box

    def _bounds_of(self, slots: npt.NDArray[np.int64]) -> CellBounds | None:
        """The box of the known cells of these tiles, or None if they have none."""
        if slots.size == 0:
            return None
        occupied = self._cells[slots] > 0
        has_any = occupied.reshape(slots.size, -1).any(axis=1)
        if not has_any.any():
            return None
        occupied = occupied[has_any]
        rows = np.any(occupied, axis=2)  # (k, TILE) over ly
        cols = np.any(occupied, axis=1)  # (k, TILE) over lx
        base = self._table()[slots[has_any], : kernels.T_Y + 1] << kernels.TILE_SHIFT
        ly_lo = rows.argmax(axis=1)
        ly_hi = kernels.TILE - 1 - rows[:, ::-1].argmax(axis=1)
        lx_lo = cols.argmax(axis=1)
        lx_hi = kernels.TILE - 1 - cols[:, ::-1].argmax(axis=1)
        return CellBounds(
            int((base[:, 0] + lx_lo).min()),
            int((base[:, 1] + ly_lo).min()),
            int((base[:, 0] + lx_hi).max()) + 1,
            int((base[:, 1] + ly_hi).max()) + 1,
        )

    def dense(self, box: CellBounds | None = None) -> DenseMap:
        """The grid (or a box of it) as dense arrays; an empty map if nothing is known."""
        box = box if box is not None else self.bounds()
        if box is None:
            box = CellBounds(0, 0, 0, 0)
        states = self._region_states(*box)
        return DenseMap(
            cv=np.where(states > 0, states - 1, 0).astype(np.uint8),
            known=states > 0,
            ix0=box.ix0,
            iy0=box.iy0,
            cell_size=self.cell_size,
        )

    def known_cells(self, min_cv: int = 0) -> tuple[CellArray, ValueArray]:
        """Every known cell with CV >= min_cv, as (cells int32[n, 2], values uint8[n])."""
        return kernels.collect_known(self._index, self._cells, min_cv)

    def permanent_cells(self, threshold: int = PERMANENT_CV) -> tuple[CellArray, ValueArray]:
        """The permanent map: cells with CV >= threshold (default 12)."""
        return self.known_cells(min_cv=max(1, threshold))

    def cluster(self, ix: int, iy: int) -> set[tuple[int, int]]:
        """The 8-connected cluster of cells with CV > 0 that contains cell (ix, iy), as
        (ix, iy) indices; empty if that cell's CV is 0."""
        if self.cv(ix, iy) == 0:
            return set()
        members = {(ix, iy)}
        stack = [(ix, iy)]
        while stack:
            cx, cy = stack.pop()
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    nxt = (cx + dx, cy + dy)
                    if nxt not in members and self.cv(*nxt) > 0:
                        members.add(nxt)
                        stack.append(nxt)
        return members

    def ocs(self, ix: int, iy: int) -> int:
        """Obstacle cluster strength: sum of CV^2 over the 8-connected cluster of
        cells with CV > 0 that contains (ix, iy) (:meth:`cluster`); 0 if that cell's CV is 0."""
        return sum(self.cv(cx, cy) ** 2 for cx, cy in self.cluster(ix, iy))

    # ------------------------------------------------------------------ change tracking
    def checkpoint(self) -> int:
        """A point in the grid's history; later changes are newer than it."""
        point = self._epoch
        if point >= np.iinfo(np.uint32).max - 1:
            raise OverflowError("change epoch exhausted; start a new grid from a snapshot")
        self._epoch += 1
        self._index[kernels.I_EPOCH] = self._epoch
        return point

    def changes_since(self, point: int) -> tuple[CellArray, ValueArray]:
        """Cells changed (CV, or first observed) after ``point``, with their current CVs.

        Costs the tiles changed since ``point``, whatever the map's size (the tile journal)."""
        self._check_point(point)
        return kernels.collect_changes(point, self._index, self._cells, self._stamps)

    def changed_tiles_since(self, point: int) -> TileArray:
        """Tiles (tx, ty) with a cell changed after ``point``, as int64[n, 2] (a tile covers
        cells ``tx * 64 .. tx * 64 + 63`` and likewise in y); costs the change, not the map."""
        self._check_point(point)
        slots = kernels.changed_slots(point, self._index)
        return self._table()[slots, : kernels.T_Y + 1].copy()

    def tile_states(self, tx: int, ty: int) -> ValueArray | None:
        """A copy of tile (tx, ty)'s states (uint8[64, 64], row = ly, column = lx; 0 unknown,
        CV + 1 known), or None if the grid never created it."""
        slot = self._slot(tx, ty)
        return self._cells[slot].copy() if slot >= 0 else None

    def tiles(self) -> Iterator[tuple[int, int, ValueArray]]:
        """Every tile holding a known cell as (tx, ty, states copy), in slot order."""
        n = self.tile_count
        table = self._table()
        for slot in np.nonzero(self._cells[:n].reshape(n, -1).any(axis=1))[0]:
            yield int(table[slot, kernels.T_X]), int(table[slot, kernels.T_Y]), self._cells[slot].copy()

    def _check_point(self, point: int) -> None:
        if not 0 <= point < self._epoch:
            raise ValueError(f"unknown checkpoint {point}; the newest is {self._epoch - 1}")

    def apply_delta(self, cells: npt.ArrayLike, values: npt.ArrayLike) -> None:
        """Set the given cells to the given CVs and mark them known (a replica's update)."""
        xy = np.ascontiguousarray(cells, dtype=np.int64).reshape(-1, 2)
        cv = np.ascontiguousarray(values, dtype=np.int64).reshape(-1)
        if xy.shape[0] != cv.shape[0]:
            raise ValueError(f"{xy.shape[0]} cells but {cv.shape[0]} values")
        if cv.size and (cv.min() < 0 or cv.max() > self.params.cv_max):
            raise ValueError(f"values must lie in 0..{self.params.cv_max}")
        start = 0
        while True:
            status, start = kernels.set_cells(xy, cv, start, self._index, self._cells, self._stamps)
            if status == kernels.DONE:
                return
            if not self._make_room(status):
                raise ValueError(f"cell {tuple(xy[start])} lies beyond the map's largest extent")

    @classmethod
    def from_cells(
        cls, cells: npt.ArrayLike, values: npt.ArrayLike, params: HimmParams | None = None
    ) -> HistogramGrid:
        """A grid whose known cells are exactly the given ones (e.g. from a snapshot)."""
        grid = cls(params)
        grid.apply_delta(cells, values)
        return grid

    def same_as(self, other: HistogramGrid) -> bool:
        """Whether both grids know the same cells with the same CVs."""
        a_xy, a_cv = self.known_cells()
        b_xy, b_cv = other.known_cells()
        if a_xy.shape != b_xy.shape:
            return False
        a_order = np.lexsort((a_xy[:, 0], a_xy[:, 1]))
        b_order = np.lexsort((b_xy[:, 0], b_xy[:, 1]))
        return bool(
            np.array_equal(a_xy[a_order], b_xy[b_order]) and np.array_equal(a_cv[a_order], b_cv[b_order])
        )

    # ------------------------------------------------------------------ whole tiles
    def known_tiles(self) -> tuple[CellArray, ValueArray]:
        """Every tile holding a known cell, as (tiles int32[k, 2] of (tx, ty), states
        uint8[k, 64, 64]) in allocation order; a state is 0 (unknown) or 1 + CV, and
        ``states[j, ly, lx]`` is cell (64 tx + lx, 64 ty + ly). A copy (a snapshot's body)."""
        n = self.tile_count
        used = np.flatnonzero(self._cells[:n].reshape(n, kernels.TILE_CELLS).any(axis=1))
        tiles = self._table()[used, : kernels.T_Y + 1].astype(np.int32)
        return tiles, self._cells[used]

    def put_tiles(self, tiles: npt.ArrayLike, states: npt.ArrayLike) -> None:
        """Overwrite whole tiles (as :meth:`known_tiles` gives them): a replica's install of
        a snapshot. Cells whose state changes are stamped as changed, like apply_delta.

        Raises:
            ValueError: shapes disagree, a state exceeds 1 + cv_max, or the tiles would
                stretch the map beyond MAX_DIRECTORY_SPAN.
        """
        txy = np.ascontiguousarray(tiles, dtype=np.int64).reshape(-1, 2)
        blocks = np.asarray(states, dtype=np.uint8).reshape(-1, kernels.TILE, kernels.TILE)
        k = txy.shape[0]
        if blocks.shape[0] != k:
            raise ValueError(f"{k} tiles but {blocks.shape[0]} state blocks")
        if k == 0:
            return
        if int(blocks.max()) > self.params.cv_max + 1:
            raise ValueError(f"states must lie in 0..{self.params.cv_max + 1}")
        lo, hi = txy.min(axis=0), txy.max(axis=0)
        self._index[kernels.I_BOX : kernels.I_BOX + 4] = (lo[0], lo[1], hi[0], hi[1])
        if not self._make_room(kernels.NEED_DIRECTORY):  # one growth for the whole box
            raise ValueError("the tiles lie beyond the map's largest extent")
        if self._cells.shape[0] < self.tile_count + k:
            self._grow_pool(self.tile_count + k)
        capacity = self._cells.shape[0]
        slots = np.array([kernels.ensure_tile(self._index, capacity, tx, ty) for tx, ty in txy.tolist()])
        epoch = self._epoch
        changed = self._cells[slots] != blocks
        self._stamps[slots] = np.where(changed, np.uint32(epoch), self._stamps[slots])
        self._cells[slots] = blocks
        touched = slots[changed.reshape(k, -1).any(axis=1)].astype(np.int64)
        # Journaled like any other change, so changes_since, changed_tiles_since and
        # bounds see the installed tiles.
        self._journal_room()
        kernels.mark_tiles(self._index, touched, epoch)

    # ------------------------------------------------------------------ storage
    def _state(self, ix: int, iy: int) -> int:
        slot = self._slot(ix >> kernels.TILE_SHIFT, iy >> kernels.TILE_SHIFT)
        if slot < 0:
            return 0
        return int(self._cells[slot, iy & kernels.TILE_MASK, ix & kernels.TILE_MASK])

    def _slot(self, tx: int, ty: int) -> int:
        index = self._index
        jx = tx - int(index[kernels.I_OX])
        jy = ty - int(index[kernels.I_OY])
        w, h = int(index[kernels.I_WIDTH]), int(index[kernels.I_HEIGHT])
        if 0 <= jx < w and 0 <= jy < h:
            return int(index[kernels.HEADER + jy * w + jx])
        return -1

    def _directory(self) -> npt.NDArray[np.int64]:
        """The tile directory, a view of the index: ``[jy, jx]`` -> slot or -1."""
        index = self._index
        w, h = int(index[kernels.I_WIDTH]), int(index[kernels.I_HEIGHT])
        return index[kernels.HEADER : kernels.HEADER + w * h].reshape(h, w)

    def _table(self) -> npt.NDArray[np.int64]:
        """The tile table, a view of the index: ``[slot]`` -> (tx, ty, newest stamp)."""
        index = self._index
        return index[int(index[kernels.I_TABLE]) : int(index[kernels.I_JOURNAL])].reshape(
            -1, kernels.TABLE_WORDS
        )

    def _journal(self) -> npt.NDArray[np.int64]:
        """The journal's entries in use, a view of the index: ``[k]`` -> (slot, epoch)."""
        index = self._index
        start = int(index[kernels.I_JOURNAL])
        return index[start : start + kernels.JOURNAL_WORDS * int(index[kernels.I_JLEN])].reshape(
            -1, kernels.JOURNAL_WORDS
        )

    def _journal_room(self) -> None:
        """Make room in the journal for an entry per tile of the pool (what one kernel call
        may add): drop superseded entries, and if that is not enough, a bigger journal."""
        capacity = self._cells.shape[0]
        if kernels.journal_has_room(self._index, capacity):
            return
        kernels.compact_journal(self._index)
        if not kernels.journal_has_room(self._index, capacity):
            self._rebuild_index(self._directory(), self._table())

    def _tile_for_cell(self, ix: int, iy: int) -> int:
        tx, ty = ix >> kernels.TILE_SHIFT, iy >> kernels.TILE_SHIFT
        while True:
            slot = int(kernels.ensure_tile(self._index, self._cells.shape[0], tx, ty))
            if slot >= 0:
                return slot
            status = kernels.NEED_DIRECTORY if slot == -1 else kernels.NEED_TILES
            self._index[kernels.I_BOX : kernels.I_BOX + 4] = (tx, ty, tx, ty)
            if not self._make_room(status):
                raise ValueError(f"cell ({ix}, {iy}) lies beyond the map's largest extent")

    def _region_states(self, ix0: int, iy0: int, ix1: int, iy1: int) -> ValueArray:
        if ix1 < ix0 or iy1 < iy0:
            raise ValueError(f"empty or inverted box ({ix0}, {iy0}, {ix1}, {iy1})")
        out = np.zeros((iy1 - iy0, ix1 - ix0), dtype=np.uint8)
        if out.size == 0:
            return out
        shift = kernels.TILE_SHIFT
        for ty in range(iy0 >> shift, ((iy1 - 1) >> shift) + 1):
            for tx in range(ix0 >> shift, ((ix1 - 1) >> shift) + 1):
                slot = self._slot(tx, ty)
                if slot < 0:
                    continue
                bx, by = tx << shift, ty << shift
                x_lo, x_hi = max(ix0, bx), min(ix1, bx + kernels.TILE)
                y_lo, y_hi = max(iy0, by), min(iy1, by + kernels.TILE)
                out[y_lo - iy0 : y_hi - iy0, x_lo - ix0 : x_hi - ix0] = self._cells[
                    slot, y_lo - by : y_hi - by, x_lo - bx : x_hi - bx
                ]
        return out

    def _rebuild_index(self, directory: npt.NDArray[np.int64], table: npt.NDArray[np.int64]) -> None:
        """A new index with this directory and table, the origin kept unless the caller
        moved it, and the journal's entries (with fresh room)."""
        ox, oy = int(self._index[kernels.I_OX]), int(self._index[kernels.I_OY])
        self._index = kernels.index_of(
            kernels.params_of(self._index),
            self._epoch,
            self.tile_count,
            (ox, oy),
            directory,
            table,
            self._journal().copy(),
        )

    def _make_room(self, status: int) -> bool:
        """Grow the directory or the tile pool for the tiles in the index's box
        (``I_BOX``), or make room in the journal; False if the map would grow too large."""
        if status == kernels.NEED_JOURNAL:
            self._journal_room()
            return True
        if status == kernels.NEED_TILES:
            self._grow_pool()
            return True
        index = self._index
        tx0, ty0, tx1, ty1 = (int(v) for v in index[kernels.I_BOX : kernels.I_BOX + 4])
        ox, oy = int(index[kernels.I_OX]), int(index[kernels.I_OY])
        directory = self._directory()
        h, w = directory.shape
        lo_x, lo_y = min(ox, tx0), min(oy, ty0)
        hi_x, hi_y = max(ox + w - 1, tx1), max(oy + h - 1, ty1)
        if hi_x - lo_x + 1 > MAX_DIRECTORY_SPAN or hi_y - lo_y + 1 > MAX_DIRECTORY_SPAN:
            return False
        # Grow with a margin so a robot driving on does not re-allocate every tile.
        lo_x, hi_x = _with_margin(lo_x, hi_x, ox, ox + w - 1, max(4, w // 2))
        lo_y, hi_y = _with_margin(lo_y, hi_y, oy, oy + h - 1, max(4, h // 2))
        grown = np.full((hi_y - lo_y + 1, hi_x - lo_x + 1), -1, dtype=np.int64)
        grown[oy - lo_y : oy - lo_y + h, ox - lo_x : ox - lo_x + w] = directory
        self._index = kernels.index_of(
            kernels.params_of(index),
            self._epoch,
            self.tile_count,
            (lo_x, lo_y),
            grown,
            self._table(),
            self._journal().copy(),
        )
        return True

    def _grow_pool(self, at_least: int = 0) -> None:
        capacity = max(self._cells.shape[0] * 2, at_least)
        n = self.tile_count
        store = kernels.store_of(capacity)
        cells, stamps = kernels.split_store(store)
        cells[:n] = self._cells[:n]
        stamps[:n] = self._stamps[:n]
        self._store, self._cells, self._stamps = store, cells, stamps
        table = np.zeros((capacity, kernels.TABLE_WORDS), dtype=np.int64)
        table[:n] = self._table()[:n]
        self._rebuild_index(self._directory().copy(), table)


def _union(a: CellBounds, b: CellBounds) -> CellBounds:
    return CellBounds(min(a.ix0, b.ix0), min(a.iy0, b.iy0), max(a.ix1, b.ix1), max(a.iy1, b.iy1))


def _with_margin(lo: int, hi: int, old_lo: int, old_hi: int, margin: int) -> tuple[int, int]:
    """Extend the needed span [lo, hi] by ``margin`` on the sides it grew, within the cap."""
    grown_lo = lo - margin if lo < old_lo else lo
    grown_hi = hi + margin if hi > old_hi else hi
    if grown_hi - grown_lo + 1 > MAX_DIRECTORY_SPAN:
        return lo, hi
    return grown_lo, grown_hi
