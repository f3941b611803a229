"""Compiled (numba) kernels of the HIMM histogram grid.

Storage layout, shared with :mod:`himm.mapping.grid`. The grid lives in two arrays, so
that the per-scan call unpacks few arguments (numba spends ~0.1-0.25 us per array
argument on a call, a fixed cost paid once per 24-reading scan):

* the map is a set of square tiles of ``TILE`` x ``TILE`` cells, created on first touch;
* the *store* (uint8, :func:`store_of`) holds the tiles' cells, then their stamps
  (:func:`split_store` gives both as ``[slot, ly, lx]`` views, :func:`flat_store` flat):

  * ``cells[slot, ly, lx]`` is the cell state: 0 = never observed, else ``1 + CV``; so
    "first observed" is a change like any other and travels in deltas;
  * ``stamps[slot, ly, lx]`` (uint32) is the change epoch of the cell's last change;

* the *index* (int64, :func:`index_of`) holds everything else: a header (``I_*`` below:
  the change epoch, tiles in use, the directory's origin and size, where the tile table
  starts, the box a reading needs, and the rule's parameters as float64 words, ``P_*``
  below, :func:`params_of`), then the tile directory (``index[HEADER + jy * width + jx]``
  is the slot of tile ``(origin_x + jx, origin_y + jy)``, or -1), then the tile table
  (three words per slot: tx, ty, and the newest stamp in the tile), then the tile journal
  (two words per entry: slot, epoch): a slot is appended the first time its tile changes
  in an epoch, so the tiles changed after a checkpoint are the journal's tail
  (:func:`changed_slots`) and finding them costs the change, not the map.

The batch kernel stops *before* a reading that needs a tile it cannot create (pool
full, or outside the directory) and reports what it needs; the caller grows the
storage and resumes from that reading, so readings are applied strictly in order.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit, types
from numba.core.typing.templates import Signature

TILE_SHIFT = 6
TILE = 1 << TILE_SHIFT
TILE_MASK = TILE - 1
TILE_CELLS = TILE * TILE

DONE = 0
NEED_DIRECTORY = 1
NEED_TILES = 2
#: The four reading arrays differ in length (nothing applied).
BAD_SHAPES = 3
#: The tile journal may not have room for this call (nothing applied): compact or grow it.
NEED_JOURNAL = 4

# The rule's parameters: float64 words of the index's header (integers are exact in float64).
P_CELL = 0
P_R_MIN = 1
P_R_MAX = 2
P_MAX_COORD = 3
P_I_PLUS = 4
P_I_MINUS = 5
P_CV_MAX = 6
P_GRO = 7
N_PARAMS = 8

# The index's header words.
I_EPOCH = 0  #: change epoch written into the stamps of changed cells
I_TILES = 1  #: tiles in use
I_OX = 2  #: directory origin: tile x of column 0
I_OY = 3  #: tile y of row 0
I_WIDTH = 4  #: directory columns
I_HEIGHT = 5  #: directory rows
I_TABLE = 6  #: where the tile table starts
I_BOX = 7  #: 4 words: tx_lo, ty_lo, tx_hi, ty_hi a reading needs (after NEED_*)
I_JOURNAL = 11  #: where the tile journal starts
I_JLEN = 12  #: journal entries in use
I_JCAP = 13  #: journal entries it has room for
I_PARAMS = 16  #: ``N_PARAMS`` words: the rule's parameters, float64 bit patterns
HEADER = I_PARAMS + N_PARAMS
#: Words per tile-table entry: tx, ty, newest stamp.
T_X = 0
T_Y = 1
T_STAMP = 2
TABLE_WORDS = 3
#: Words per journal entry: slot, epoch.
J_SLOT = 0
J_EPOCH = 1
JOURNAL_WORDS = 2


def index_of(
    params: np.ndarray,
    epoch: int,
    n_tiles: int,
    origin: tuple[int, int],
    directory: np.ndarray,
    table: np.ndarray,
    journal: np.ndarray | None = None,
) -> np.ndarray:
    """A fresh index: the header (with the rule's ``params``, float64[N_PARAMS]),
    ``directory`` (int64[h, w]), ``table`` (int64[capacity, 3]) and the journal's entries
    (int64[n, 2], oldest first), with room for :func:`journal_room` entries."""
    h, w = directory.shape
    entries = journal if journal is not None else np.zeros((0, JOURNAL_WORDS), dtype=np.int64)
    cap = journal_room(table.shape[0]) + entries.shape[0]
    start = HEADER + h * w + table.size
    index = np.zeros(start + cap * JOURNAL_WORDS, dtype=np.int64)
    index[I_EPOCH] = epoch
    index[I_TILES] = n_tiles
    index[I_OX], index[I_OY] = origin
    index[I_WIDTH], index[I_HEIGHT] = w, h
    index[I_TABLE] = HEADER + h * w
    params_of(index)[:] = params
    index[HEADER : HEADER + h * w] = directory.ravel()
    index[HEADER + h * w : start] = table.ravel()
    index[I_JOURNAL] = start
    index[I_JLEN] = entries.shape[0]
    index[I_JCAP] = cap
    index[start : start + entries.size] = entries.ravel()
    return index


def params_of(index: np.ndarray) -> np.ndarray:
    """The rule's parameters (float64[N_PARAMS], ``P_*``): a view of the index's header."""
    return index[I_PARAMS:HEADER].view(np.float64)


#: Bytes a tile takes in the store: its cells (uint8) and their stamps (uint32).
TILE_BYTES = TILE_CELLS * (1 + 4)


def store_of(capacity: int) -> np.ndarray:
    """A zeroed store (uint8) for ``capacity`` tiles: :func:`split_store` views it."""
    return np.zeros(capacity * TILE_BYTES, dtype=np.uint8)


def flat_store(store: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The store's ``(cells uint8[n], stamps uint32[n])`` as flat views, ``n = capacity *
    TILE_CELLS``: cell (slot, ly, lx) is at ``slot << 12 | ly << 6 | lx``. Every cell
    comes first, then every stamp (4-byte aligned, as the cells fill whole tiles)."""
    n = (store.shape[0] // TILE_BYTES) * TILE_CELLS
    return store[:n], store[n : 5 * n].view(np.uint32)


def split_store(store: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The store's ``(cells uint8[capacity, TILE, TILE], stamps uint32[capacity, TILE,
    TILE])``: :func:`flat_store`'s views, shaped ``[slot, ly, lx]``."""
    capacity = store.shape[0] // TILE_BYTES
    cells, stamps = flat_store(store)
    return cells.reshape(capacity, TILE, TILE), stamps.reshape(capacity, TILE, TILE)


# The same views in compiled code (one definition for both sides). The per-scan kernel
# takes the flat ones: a reshape is a call into numba's helpers, ~0.1 us each.
_params_of = njit(cache=True, inline="always")(params_of)
_flat_store = njit(cache=True, inline="always")(flat_store)


def journal_room(capacity: int) -> int:
    """Free journal entries an index for a pool of ``capacity`` tiles gets: an epoch adds
    at most one entry per tile, and twice that more keeps compaction rare (amortised O(1))."""
    return 2 * capacity + 64


def journal_has_room(index: np.ndarray, capacity: int) -> bool:
    """Whether a kernel call can append an entry for every one of ``capacity`` tiles."""
    return bool(index[I_JCAP] - index[I_JLEN] >= capacity)


@njit(cache=True, inline="always")
def _slot(index, tx, ty):
    jx = tx - index[I_OX]
    jy = ty - index[I_OY]
    if jx < 0 or jy < 0 or jx >= index[I_WIDTH] or jy >= index[I_HEIGHT]:
        return -1
    return index[HEADER + jy * index[I_WIDTH] + jx]


@njit(cache=True, inline="always")
def _cv_at(index, flat, ix, iy):
    slot = _slot(index, ix >> TILE_SHIFT, iy >> TILE_SHIFT)
    if slot < 0:
        return 0
    state = flat[(slot << (2 * TILE_SHIFT)) + ((iy & TILE_MASK) << TILE_SHIFT) + (ix & TILE_MASK)]
    return state - 1 if state > 0 else 0


@njit(cache=True)
def ensure_tile(index, capacity, tx, ty):
    """Slot of tile (tx, ty), creating it if needed (``capacity``: slots in the pools).

    Returns -1 if (tx, ty) lies outside the directory and -2 if the pool is full.
    """
    jx = tx - index[I_OX]
    jy = ty - index[I_OY]
    if jx < 0 or jy < 0 or jx >= index[I_WIDTH] or jy >= index[I_HEIGHT]:
        return -1
    at = HEADER + jy * index[I_WIDTH] + jx
    slot = index[at]
    if slot >= 0:
        return slot
    if index[I_TILES] >= capacity:
        return -2
    slot = index[I_TILES]
    index[I_TILES] += 1
    index[at] = slot
    entry = index[I_TABLE] + TABLE_WORDS * slot
    index[entry + T_X] = tx
    index[entry + T_Y] = ty
    return slot


@njit(cache=True, inline="always")
def _mark_tile(index, slot, epoch):
    """Stamp tile ``slot`` changed in ``epoch``; journal it the first time in that epoch
    (the caller made room: see :func:`journal_has_room`)."""
    at = index[I_TABLE] + TABLE_WORDS * slot + T_STAMP
    if index[at] != epoch:
        index[at] = epoch
        j = index[I_JOURNAL] + JOURNAL_WORDS * index[I_JLEN]
        index[j + J_SLOT] = slot
        index[j + J_EPOCH] = epoch
        index[I_JLEN] += 1


@njit(cache=True)
def mark_tiles(index, slots, epoch):
    """:func:`_mark_tile` for each of ``slots`` (the caller made room in the journal)."""
    for k in range(slots.shape[0]):
        _mark_tile(index, slots[k], epoch)


@njit(cache=True, inline="always")
def _set_state(index, cells, stamps, slot, ly, lx, state):
    if cells[slot, ly, lx] != state:
        epoch = index[I_EPOCH]
        cells[slot, ly, lx] = state
        stamps[slot, ly, lx] = epoch
        _mark_tile(index, slot, epoch)


@njit(cache=True, inline="always")
def _incremented(cv, neighbour_sum, i_plus, cv_max, gro):
    """The HIMM increment: ``min(CV_max, CV + I+ [+ floor(neighbour_sum / 2) with GRO])``."""
    new_cv = cv + i_plus
    if gro:
        new_cv += neighbour_sum >> 1
    return cv_max if new_cv > cv_max else new_cv


@njit(cache=True)
def _neighbour_sum_across(index, flat, ix, iy):
    # Deliberately not inlined: it is rare (tile borders) and inlining its eight
    # lookups into the batch loop makes the whole loop several times slower.
    total = 0
    for dy in range(-1, 2):
        for dx in range(-1, 2):
            if dx != 0 or dy != 0:
                total += _cv_at(index, flat, ix + dx, iy + dy)
    return total


@njit(cache=True, inline="always")
def _neighbour_sum_flat(flat, k):
    """Sum of the CVs of the 8 neighbours of flat cell ``k``, inside its tile."""
    total = 0
    for off in (-TILE - 1, -TILE, -TILE + 1, -1, 1, TILE - 1, TILE, TILE + 1):
        state = flat[np.uint64(k + off)]
        if state > 0:
            total += state - 1
    return total


@njit(cache=True)
def _neighbour_sum(index, flat, slot, ix, iy):
    """Sum of the CVs of the 8 neighbours of cell (ix, iy), which lies in tile ``slot``
    (``flat``: the cells, flat as :func:`flat_store` gives them)."""
    lx = ix & TILE_MASK
    ly = iy & TILE_MASK
    if 0 < lx < TILE_MASK and 0 < ly < TILE_MASK:
        return _neighbour_sum_flat(flat, (slot << (2 * TILE_SHIFT)) + (ly << TILE_SHIFT) + lx)
    return _neighbour_sum_across(index, flat, ix, iy)


@njit(cache=True)
def increment_cell(index, cells, stamps, slot, ix, iy):
    """Increment cell (ix, iy), already in tile ``slot``, by the HIMM rule; returns the new CV."""
    params = _params_of(index)
    ly = iy & TILE_MASK
    lx = ix & TILE_MASK
    state = cells[slot, ly, lx]
    cv = state - 1 if state > 0 else 0
    gro = params[P_GRO] != 0
    neighbours = _neighbour_sum(index, cells.reshape(-1), slot, ix, iy) if gro else 0
    new_cv = _incremented(cv, neighbours, np.int64(params[P_I_PLUS]), np.int64(params[P_CV_MAX]), gro)
    _set_state(index, cells, stamps, slot, ly, lx, new_cv + 1)
    return new_cv


@njit(cache=True)
def decrement_cell(index, cells, stamps, slot, ix, iy):
    """Decrement cell (ix, iy), already in tile ``slot``, by I- (floor 0); returns the new CV."""
    params = _params_of(index)
    ly = iy & TILE_MASK
    lx = ix & TILE_MASK
    state = cells[slot, ly, lx]
    cv = state - 1 if state > 0 else 0
    i_minus = np.int64(params[P_I_MINUS])
    new_cv = cv - i_minus if cv > i_minus else 0
    _set_state(index, cells, stamps, slot, ly, lx, new_cv + 1)
    return new_cv


def _apply_signature(readonly: bool) -> Signature:
    reading = types.Array(types.float64, 1, "C", readonly=readonly)
    return types.UniTuple(types.int64, 4)(
        reading,
        reading,
        reading,
        reading,
        types.int64,
        types.Array(types.int64, 1, "C"),
        types.Array(types.uint8, 1, "C"),
    )


# Compiled for these types only (writable readings, or read-only ones as the wire decodes
# them): any other argument is a TypeError at once, never a compilation in the middle of
# a run, so the caller can pass arrays as they come and convert only what does not fit.
# Without numba's runtime (``_nrt=False``): the kernel allocates nothing, every array is
# the caller's, so the reference counting the runtime adds (a meminfo made and freed for
# each array argument, atomic increments on every view) is pure cost, ~0.35 us of a call
# made once per scan. An allocation added here fails to compile rather than leak.
_WITHOUT_RUNTIME: dict[str, Any] = {"_nrt": False}  # numba's flag; not in its type stubs


@njit([_apply_signature(False), _apply_signature(True)], cache=True, **_WITHOUT_RUNTIME)
def apply_readings(xs, ys, thetas, ranges, start, index, store):
    """Apply readings ``start..n-1`` in order to the grid of ``index`` and ``store``.

    A reading is a sensor origin (xs, ys) [m, map frame], an acoustic-axis direction
    thetas [rad, CCW from +x] and a range [m]. Returns ``(status, next_index, applied,
    rejected)``: on ``NEED_DIRECTORY`` / ``NEED_TILES`` the reading ``next_index`` was not
    applied and needs the tiles in the inclusive box ``index[I_BOX : I_BOX + 4]`` =
    ``tx_lo, ty_lo, tx_hi, ty_hi``.
    """
    params = _params_of(index)
    flat, flat_stamps = _flat_store(store)
    cell = params[P_CELL]
    r_min = params[P_R_MIN]
    r_max = params[P_R_MAX]
    max_coord = params[P_MAX_COORD]
    i_plus = np.int64(params[P_I_PLUS])
    i_minus = np.int64(params[P_I_MINUS])
    cv_max = np.int64(params[P_CV_MAX])
    gro = params[P_GRO] != 0
    # A state above ``keep`` drops by I- on the axis, any other becomes 1 (CV 0, known).
    keep = i_minus + 1
    epoch = index[I_EPOCH]
    capacity = flat.shape[0] >> (2 * TILE_SHIFT)
    n = xs.shape[0]
    if ys.shape[0] != n or thetas.shape[0] != n or ranges.shape[0] != n:
        return BAD_SHAPES, start, 0, 0
    if index[I_JCAP] - index[I_JLEN] < capacity:
        return NEED_JOURNAL, start, 0, 0
    applied = 0
    rejected = 0
    ok_tx_lo, ok_tx_hi, ok_ty_lo, ok_ty_hi = 1, 0, 1, 0  # no tile checked yet
    for i in range(start, n):
        at = np.uint64(i)
        x = xs[at]
        y = ys[at]
        theta = thetas[at]
        d = ranges[at]
        # One comparison each: a NaN fails every comparison, an infinity the bound.
        if not (abs(x) <= max_coord and abs(y) <= max_coord and math.isfinite(theta)):
            rejected += 1
            continue
        if not d >= r_min:  # NaN, negative or short
            rejected += 1
            continue
        echo = d < r_max
        length = d if echo else r_max
        ix0 = math.floor(x / cell)
        iy0 = math.floor(y / cell)
        ix1 = math.floor((x + length * math.cos(theta)) / cell)
        iy1 = math.floor((y + length * math.sin(theta)) / cell)

        # Every tile this reading writes must exist before any cell changes (known when
        # they lie in the box of tiles the last check found, as most readings' do).
        tx_lo = min(ix0, ix1) >> TILE_SHIFT
        tx_hi = max(ix0, ix1) >> TILE_SHIFT
        ty_lo = min(iy0, iy1) >> TILE_SHIFT
        ty_hi = max(iy0, iy1) >> TILE_SHIFT
        if not (ok_tx_lo <= tx_lo and tx_hi <= ok_tx_hi and ok_ty_lo <= ty_lo and ty_hi <= ok_ty_hi):
            for ty in range(ty_lo, ty_hi + 1):
                for tx in range(tx_lo, tx_hi + 1):
                    if _slot(index, tx, ty) >= 0:
                        continue
                    got = ensure_tile(index, capacity, tx, ty)
                    if got < 0:
                        index[I_BOX] = tx_lo
                        index[I_BOX + 1] = ty_lo
                        index[I_BOX + 2] = tx_hi
                        index[I_BOX + 3] = ty_hi
                        return (NEED_DIRECTORY if got == -1 else NEED_TILES), i, applied, rejected
            ok_tx_lo, ok_tx_hi, ok_ty_lo, ok_ty_hi = tx_lo, tx_hi, ty_lo, ty_hi

        # Step 1: decrement C0 .. Cc (exclusive) along the axis: the integer line of
        # himm.mapping.reference.axis_cells, stepping the major axis one cell at a time.
        # The walk steps a flat index k into the pools and keeps the tile-local
        # coordinates along the major and minor axes (0..TILE-1 inside the tile); it looks
        # a tile up again only when one of them leaves that range.
        adx = abs(ix1 - ix0)
        ady = abs(iy1 - iy0)
        sx = 1 if ix0 < ix1 else -1
        sy = 1 if iy0 < iy1 else -1
        x_major = adx >= ady
        tx = ix0 >> TILE_SHIFT
        ty = iy0 >> TILE_SHIFT
        lx = ix0 & TILE_MASK
        ly = iy0 & TILE_MASK
        if x_major:
            n_major, n_minor = adx, ady
            s_major, s_minor, k_major, k_minor = sx, sy, sx, sy << TILE_SHIFT
            l_major, l_minor = lx, ly
        else:
            n_major, n_minor = ady, adx
            s_major, s_minor, k_major, k_minor = sy, sx, sy << TILE_SHIFT, sx
            l_major, l_minor = ly, lx
        err = n_major >> 1
        slot = _slot(index, tx, ty)
        k = (slot << (2 * TILE_SHIFT)) + (ly << TILE_SHIFT) + lx
        if tx_lo == tx_hi and ty_lo == ty_hi:
            # The whole reading in one tile (most readings: 20 cells in a 64-cell tile):
            # the walk of the minimal dense loop, on the tile's flat index.
            changed = False
            for _ in range(n_major):
                at = np.uint64(k)
                state = flat[at]
                new_state = state - i_minus if state > keep else 1
                if state != new_state:
                    flat[at] = new_state
                    flat_stamps[at] = epoch
                    changed = True
                k += k_major
                err -= n_minor
                if err < 0:
                    err += n_major
                    k += k_minor
            if changed:  # one tile: journal it once, not on every cell
                _mark_tile(index, slot, epoch)
            lx = ix1 & TILE_MASK
            ly = iy1 & TILE_MASK
        else:
            for _ in range(n_major):
                state = flat[k]
                new_state = state - i_minus if state > keep else 1
                if state != new_state:
                    flat[k] = new_state
                    flat_stamps[k] = epoch
                    _mark_tile(index, slot, epoch)
                k += k_major
                l_major += s_major
                err -= n_minor
                if err < 0:
                    err += n_major
                    k += k_minor
                    l_minor += s_minor
                if (l_major | l_minor) >> TILE_SHIFT != 0:  # left the tile (also below 0)
                    lx, ly = (l_major, l_minor) if x_major else (l_minor, l_major)
                    tx += lx >> TILE_SHIFT
                    ty += ly >> TILE_SHIFT
                    lx &= TILE_MASK
                    ly &= TILE_MASK
                    l_major, l_minor = (lx, ly) if x_major else (ly, lx)
                    slot = _slot(index, tx, ty)
                    k = (slot << (2 * TILE_SHIFT)) + (ly << TILE_SHIFT) + lx
            lx, ly = (l_major, l_minor) if x_major else (l_minor, l_major)

        # Step 2: increment Cc (only when there was an echo): the walk ended on it.
        if echo:
            at = np.uint64(k)
            state = flat[at]
            neighbours = 0
            if gro:
                if 0 < lx < TILE_MASK and 0 < ly < TILE_MASK:
                    neighbours = _neighbour_sum_flat(flat, k)
                else:
                    neighbours = _neighbour_sum_across(index, flat, ix1, iy1)
            new_state = _incremented(state - 1 if state > 0 else 0, neighbours, i_plus, cv_max, gro) + 1
            if state != new_state:
                flat[at] = new_state
                flat_stamps[at] = epoch
                _mark_tile(index, slot, epoch)
        applied += 1
    return DONE, n, applied, rejected


@njit(cache=True)
def set_cells(cell_xy, values, start, index, cells, stamps):
    """Set cells ``cell_xy[k] = (ix, iy)`` to CV ``values[k]`` for k >= start (a delta).

    Returns ``(status, next_index)``; on ``NEED_*`` the cell's tile is in ``index[I_BOX:]``.
    """
    n = cell_xy.shape[0]
    capacity = cells.shape[0]
    if index[I_JCAP] - index[I_JLEN] < capacity:
        return NEED_JOURNAL, start
    for k in range(start, n):
        ix = cell_xy[k, 0]
        iy = cell_xy[k, 1]
        tx = ix >> TILE_SHIFT
        ty = iy >> TILE_SHIFT
        slot = ensure_tile(index, capacity, tx, ty)
        if slot < 0:
            index[I_BOX] = tx
            index[I_BOX + 1] = ty
            index[I_BOX + 2] = tx
            index[I_BOX + 3] = ty
            return (NEED_DIRECTORY if slot == -1 else NEED_TILES), k
        _set_state(index, cells, stamps, slot, iy & TILE_MASK, ix & TILE_MASK, values[k] + 1)
    return DONE, n


@njit(cache=True)
def changed_slots(since, index):
    """Slots of the tiles changed after epoch ``since``, ascending: the journal's entries
    newer than ``since`` that are their tile's newest (binary search, then the tail)."""
    start = index[I_JOURNAL]
    table = index[I_TABLE]
    lo = 0
    hi = index[I_JLEN]
    while lo < hi:  # first entry with an epoch after `since` (epochs never decrease)
        mid = (lo + hi) >> 1
        if index[start + JOURNAL_WORDS * mid + J_EPOCH] > since:
            hi = mid
        else:
            lo = mid + 1
    out = np.empty(index[I_JLEN] - lo, dtype=np.int64)
    n = 0
    for k in range(lo, index[I_JLEN]):
        slot = index[start + JOURNAL_WORDS * k + J_SLOT]
        if index[table + TABLE_WORDS * slot + T_STAMP] == index[start + JOURNAL_WORDS * k + J_EPOCH]:
            out[n] = slot
            n += 1
    return np.sort(out[:n])


@njit(cache=True)
def compact_journal(index):
    """Drop the journal entries a newer one of the same tile supersedes (in place, order
    kept); the entries left (at most one per tile)."""
    start = index[I_JOURNAL]
    table = index[I_TABLE]
    n = 0
    for k in range(index[I_JLEN]):
        at = start + JOURNAL_WORDS * k
        slot = index[at + J_SLOT]
        epoch = index[at + J_EPOCH]
        if index[table + TABLE_WORDS * slot + T_STAMP] == epoch:
            to = start + JOURNAL_WORDS * n
            index[to + J_SLOT] = slot
            index[to + J_EPOCH] = epoch
            n += 1
    index[I_JLEN] = n
    return n


@njit(cache=True)
def collect_changes(since, index, cells, stamps):
    """Cells whose stamp is newer than ``since``: ``(cell_xy int32[n, 2], cv uint8[n])``.

    Only the tiles the journal names are read: the cost follows the change, not the map."""
    slots = changed_slots(since, index)
    table = index[I_TABLE]
    total = 0
    for slot in slots:
        for ly in range(TILE):
            for lx in range(TILE):
                if stamps[slot, ly, lx] > since:
                    total += 1
    out_xy = np.empty((total, 2), dtype=np.int32)
    out_cv = np.empty(total, dtype=np.uint8)
    k = 0
    for slot in slots:
        entry = table + TABLE_WORDS * slot
        bx = index[entry + T_X] << TILE_SHIFT
        by = index[entry + T_Y] << TILE_SHIFT
        for ly in range(TILE):
            for lx in range(TILE):
                if stamps[slot, ly, lx] > since:
                    state = cells[slot, ly, lx]
                    out_xy[k, 0] = bx + lx
                    out_xy[k, 1] = by + ly
                    out_cv[k] = state - 1 if state > 0 else 0
                    k += 1
    return out_xy, out_cv


@njit(cache=True)
def collect_known(index, cells, min_cv):
    """Observed cells with CV >= min_cv: ``(cell_xy int32[n, 2], cv uint8[n])``."""
    n_tiles = index[I_TILES]
    table = index[I_TABLE]
    total = 0
    for slot in range(n_tiles):
        for ly in range(TILE):
            for lx in range(TILE):
                state = cells[slot, ly, lx]
                if state > 0 and state - 1 >= min_cv:
                    total += 1
    out_xy = np.empty((total, 2), dtype=np.int32)
    out_cv = np.empty(total, dtype=np.uint8)
    k = 0
    for slot in range(n_tiles):
        entry = table + TABLE_WORDS * slot
        bx = index[entry + T_X] << TILE_SHIFT
        by = index[entry + T_Y] << TILE_SHIFT
        for ly in range(TILE):
            for lx in range(TILE):
                state = cells[slot, ly, lx]
                if state > 0 and state - 1 >= min_cv:
                    out_xy[k, 0] = bx + lx
                    out_xy[k, 1] = by + ly
                    out_cv[k] = state - 1
                    k += 1
    return out_xy, out_cv
