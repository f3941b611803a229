"""Maps as pictures and as ROS map_server files: the pure part (numpy only).

A :class:`MapRaster` is a box of a histogram grid as one ``uint8`` array of *states*:
``0`` for a cell no reading has reached (unknown), ``CV + 1`` for a known cell. Row
``r``, column ``c`` is cell ``(ix0 + c, iy0 + r)``: row 0 is the *lowest* y, as in
:meth:`himm.mapping.grid.HistogramGrid.region`. One array holds both the CVs and the
known-mask, which is what the archive stores (in 64 x 64 tiles, see
:func:`split_tiles`) and what every picture is made from by a lookup table.

Classification (the permanent map): a known cell with ``CV >= threshold`` is
*occupied*, a known cell below it is *free*, a cell never observed is *unknown*.

Pictures put the **top image row at the largest y** (north up), so every function
that returns pixels flips the rows:

* :func:`permanent_indices` + :data:`PERMANENT_PALETTE`: palette indices, occupied
  black, free white, unknown :data:`UNKNOWN_RGB` (a pale blue);
* :func:`cv_pixels` + :data:`CV_PALETTE`: palette indices, one grey shade per CV
  (0 white ... 15 black) and the same pale blue for unknown cells: unknown has one
  colour in every picture style, and it is no grey, so it never reads as a CV;
* :func:`permanent_pixels`: the permanent map in grey levels only (occupied 0, free
  255, unknown 128), for tools that want one channel;
* :func:`trinary_pixels`: the ROS map_server *trinary* PGM values: occupied 0,
  free 254, unknown 205 (what ``map_saver`` writes).

:func:`ros_map_metadata` gives the matching YAML fields: ``resolution`` (cell size,
m/pixel), ``origin`` (the map-frame pose ``[x, y, yaw]`` of the *lower-left* pixel's
lower-left corner), ``negate: 0`` and the thresholds. nav2_map_server loads a trinary
map with ``occ = 1 - pixel / 255``: ``occ > occupied_thresh`` is occupied,
``occ < free_thresh`` free, anything else unknown. With the unknown pixel 205,
``occ = 0.196``, so the free threshold must not exceed 0.196 or unknown cells load as
free: the YAML says ``free_thresh: 0.196`` (what ROS 1 ``map_saver`` and nav2's since
2025 write for trinary maps; the older nav2 default 0.25 turns unknown into free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from himm.mapping.certainty import CV_MAX, PERMANENT_CV
from himm.mapping.grid import CellBounds, DenseMap

StateArray = npt.NDArray[np.uint8]

#: Side of a storage tile, in cells (the grid's own tile size).
TILE = 64

#: Trinary PGM pixel values, as map_saver writes them.
PGM_OCCUPIED = 0
PGM_FREE = 254
PGM_UNKNOWN = 205

#: nav_msgs/OccupancyGrid values.
OCCUPANCY_OCCUPIED = 100
OCCUPANCY_FREE = 0
OCCUPANCY_UNKNOWN = -1

#: Thresholds written into the YAML (see the module docstring for 0.196).
ROS_OCCUPIED_THRESH = 0.65
ROS_FREE_THRESH = 0.196

#: Permanent-map picture shades.
IMAGE_OCCUPIED = 0
IMAGE_FREE = 255
IMAGE_UNKNOWN = 128

#: Colour of unknown cells in every picture style (no grey: CVs are greys).
UNKNOWN_RGB = (170, 190, 225)
#: The same, by its older name (the CV-shade picture's palette index 0).
CV_UNKNOWN_RGB = UNKNOWN_RGB


def _cv_palette(cv_max: int = CV_MAX) -> npt.NDArray[np.uint8]:
    palette = np.zeros((256, 3), dtype=np.uint8)
    palette[0] = UNKNOWN_RGB
    states = np.arange(1, 256)
    cv = np.minimum(states - 1, cv_max)
    palette[1:] = np.round(255.0 - cv * 255.0 / cv_max).astype(np.uint8)[:, None]
    return palette


#: RGB palette of :func:`cv_pixels`: index = state (0 unknown, CV + 1 for a known cell);
#: CVs above 15 are drawn black like 15.
CV_PALETTE: npt.NDArray[np.uint8] = _cv_palette()


@dataclass(frozen=True)
class MapRaster:
    """A box of a grid as states: ``state[r, c]`` is 0 (unknown) or CV + 1 of cell
    ``(ix0 + c, iy0 + r)``; row 0 is the lowest y."""

    state: StateArray
    ix0: int
    iy0: int
    cell_size: float

    @property
    def height(self) -> int:
        return int(self.state.shape[0])

    @property
    def width(self) -> int:
        return int(self.state.shape[1])

    @property
    def box(self) -> CellBounds:
        return CellBounds(self.ix0, self.iy0, self.ix0 + self.width, self.iy0 + self.height)

    @property
    def known(self) -> npt.NDArray[np.bool_]:
        return self.state > 0

    @property
    def cv(self) -> npt.NDArray[np.uint8]:
        """CVs (0 for unknown cells)."""
        return np.where(self.state > 0, self.state - 1, 0).astype(np.uint8)

    @property
    def nbytes(self) -> int:
        return int(self.state.nbytes)

    def known_count(self) -> int:
        return int(np.count_nonzero(self.state))

    def occupied_count(self, threshold: int = PERMANENT_CV) -> int:
        """Cells with CV >= threshold."""
        return int(np.count_nonzero(self.state >= threshold + 1))

    def crop(self, box: CellBounds) -> MapRaster:
        """The cells of ``box`` (cells outside this raster are unknown)."""
        if box.ix1 < box.ix0 or box.iy1 < box.iy0:
            raise ValueError(f"inverted box {tuple(box)}")
        out = np.zeros((box.height, box.width), dtype=np.uint8)
        x_lo, x_hi = max(box.ix0, self.ix0), min(box.ix1, self.ix0 + self.width)
        y_lo, y_hi = max(box.iy0, self.iy0), min(box.iy1, self.iy0 + self.height)
        if x_lo < x_hi and y_lo < y_hi:
            out[y_lo - box.iy0 : y_hi - box.iy0, x_lo - box.ix0 : x_hi - box.ix0] = self.state[
                y_lo - self.iy0 : y_hi - self.iy0, x_lo - self.ix0 : x_hi - self.ix0
            ]
        return MapRaster(out, box.ix0, box.iy0, self.cell_size)

    def bounds_m(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the box in metres (half-open, like the cells)."""
        s = self.cell_size
        return (self.ix0 * s, self.iy0 * s, (self.ix0 + self.width) * s, (self.iy0 + self.height) * s)


def states_of(cv: npt.ArrayLike, known: npt.ArrayLike) -> StateArray:
    """The state array of CVs and a known-mask (CVs must be <= 254)."""
    cv_a = np.asarray(cv)
    known_a = np.asarray(known, dtype=bool)
    if cv_a.shape != known_a.shape:
        raise ValueError(f"cv {cv_a.shape} and known {known_a.shape} differ in shape")
    if cv_a.size and int(cv_a.max()) > 254:
        raise ValueError("CVs must be <= 254 to be stored as states")
    return np.where(known_a, cv_a.astype(np.uint16) + 1, 0).astype(np.uint8)


def raster_of(dense: DenseMap) -> MapRaster:
    """A :class:`MapRaster` of a grid's :meth:`~himm.mapping.grid.HistogramGrid.dense` box."""
    return MapRaster(states_of(dense.cv, dense.known), dense.ix0, dense.iy0, dense.cell_size)


def tile_box(box: CellBounds) -> CellBounds:
    """The smallest box aligned to :data:`TILE` that holds ``box``."""
    return CellBounds(
        (box.ix0 // TILE) * TILE,
        (box.iy0 // TILE) * TILE,
        -((-box.ix1) // TILE) * TILE,
        -((-box.iy1) // TILE) * TILE,
    )


def split_tiles(raster: MapRaster) -> list[tuple[int, int, StateArray]]:
    """The raster as ``(tx, ty, state[64, 64])`` tiles of the absolute tile grid
    (tile (tx, ty) holds cells ``tx*64 .. tx*64+63``); tiles with no known cell are left out."""
    if raster.width == 0 or raster.height == 0:
        return []
    aligned = raster.crop(tile_box(raster.box))
    ny, nx = aligned.height // TILE, aligned.width // TILE
    blocks = aligned.state.reshape(ny, TILE, nx, TILE).swapaxes(1, 2)
    present = blocks.reshape(ny, nx, -1).any(axis=2)
    tx0, ty0 = aligned.ix0 // TILE, aligned.iy0 // TILE
    return [
        (tx0 + int(jx), ty0 + int(jy), np.ascontiguousarray(blocks[jy, jx]))
        for jy, jx in zip(*np.nonzero(present), strict=True)
    ]


def assemble_tiles(tiles: list[tuple[int, int, StateArray]], box: CellBounds, cell_size: float) -> MapRaster:
    """Inverse of :func:`split_tiles`: the raster of ``box`` from its tiles."""
    for tx, ty, tile in tiles:
        if tile.shape != (TILE, TILE):
            raise ValueError(f"tile ({tx}, {ty}) has shape {tile.shape}, expected ({TILE}, {TILE})")
    states = np.array([tile for _, _, tile in tiles], dtype=np.uint8).reshape(-1, TILE, TILE)
    positions = np.array([(tx, ty) for tx, ty, _ in tiles], dtype=np.int64).reshape(-1, 2)
    return assemble_stacked(positions, states, box, cell_size)


def assemble_stacked(
    positions: npt.NDArray[np.int64], states: StateArray, box: CellBounds, cell_size: float
) -> MapRaster:
    """:func:`assemble_tiles` of tiles given as one array: tile k is at ``positions[k]`` =
    (tx, ty) with states ``states[k]`` (uint8[k, 64, 64]); one placement for all of them,
    not one per tile (an archived version has hundreds)."""
    if states.shape[1:] != (TILE, TILE) or positions.shape != (states.shape[0], 2):
        raise ValueError(f"{positions.shape} positions for tiles of shape {states.shape}")
    aligned = tile_box(box)
    ny, nx = aligned.height // TILE, aligned.width // TILE
    jx = positions[:, 0] - aligned.ix0 // TILE
    jy = positions[:, 1] - aligned.iy0 // TILE
    outside = np.flatnonzero((jx < 0) | (jx >= nx) | (jy < 0) | (jy >= ny))
    if outside.size:
        tx, ty = (int(v) for v in positions[outside[0]])
        raise ValueError(f"tile ({tx}, {ty}) lies outside the box {tuple(box)}")
    out = np.zeros((aligned.height, aligned.width), dtype=np.uint8)
    out.reshape(ny, TILE, nx, TILE).swapaxes(1, 2)[jy, jx] = states  # a view: writes into out
    return MapRaster(out, aligned.ix0, aligned.iy0, cell_size).crop(box)


# ---------------------------------------------------------------------- classification


def _threshold_state(threshold: int) -> int:
    if isinstance(threshold, bool) or not isinstance(threshold, int | np.integer) or threshold < 1:
        raise ValueError(f"threshold must be a whole number >= 1, got {threshold!r}")
    return min(int(threshold) + 1, 256)


def _lut(threshold: int, occupied: int, free: int, unknown: int) -> npt.NDArray[np.uint8]:
    t = _threshold_state(threshold)
    lut = np.full(256, free, dtype=np.uint8)
    lut[0] = unknown
    lut[t:] = occupied
    return lut


def occupancy(raster: MapRaster, threshold: int = PERMANENT_CV) -> npt.NDArray[np.int8]:
    """nav_msgs/OccupancyGrid values (100 occupied, 0 free, -1 unknown), row 0 = lowest y."""
    lut = np.full(256, OCCUPANCY_FREE, dtype=np.int8)
    lut[0] = OCCUPANCY_UNKNOWN
    lut[_threshold_state(threshold) :] = OCCUPANCY_OCCUPIED
    return np.take(lut, raster.state)


def permanent_pixels(raster: MapRaster, threshold: int = PERMANENT_CV) -> npt.NDArray[np.uint8]:
    """Greyscale picture of the permanent map, top row = largest y: occupied 0, free 255, unknown 128."""
    lut = _lut(threshold, IMAGE_OCCUPIED, IMAGE_FREE, IMAGE_UNKNOWN)
    return np.take(lut, raster.state[::-1])


#: Palette of :func:`permanent_indices`: index 0 occupied (black), 1 free (white), 2
#: unknown (:data:`UNKNOWN_RGB`).
PERMANENT_PALETTE: npt.NDArray[np.uint8] = np.array(
    [[IMAGE_OCCUPIED] * 3, [IMAGE_FREE] * 3, list(UNKNOWN_RGB)], dtype=np.uint8
)


def permanent_indices(raster: MapRaster, threshold: int = PERMANENT_CV) -> npt.NDArray[np.uint8]:
    """The permanent map as indices into :data:`PERMANENT_PALETTE` (a 2-bit picture
    encodes several times faster than a greyscale one), top row = largest y."""
    t = _threshold_state(threshold)
    flipped = raster.state[::-1]
    out = (flipped < t).view(np.uint8).copy()  # 1 free, 0 occupied
    out[flipped == 0] = 2  # unknown
    return out


def trinary_pixels(raster: MapRaster, threshold: int = PERMANENT_CV) -> npt.NDArray[np.uint8]:
    """ROS trinary PGM values, top row = largest y: occupied 0, free 254, unknown 205."""
    lut = _lut(threshold, PGM_OCCUPIED, PGM_FREE, PGM_UNKNOWN)
    return np.take(lut, raster.state[::-1])


def cv_pixels(raster: MapRaster) -> npt.NDArray[np.uint8]:
    """Palette indices of the CV-shade picture (:data:`CV_PALETTE`), top row = largest y."""
    return np.ascontiguousarray(raster.state[::-1])


# ---------------------------------------------------------------------- ROS map_server


@dataclass(frozen=True)
class RosMapMetadata:
    """The fields of a map_server YAML file, in the order map_saver writes them."""

    image: str
    mode: str
    resolution: float
    origin: tuple[float, float, float]
    negate: int
    occupied_thresh: float
    free_thresh: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "image": self.image,
            "mode": self.mode,
            "resolution": self.resolution,
            "origin": list(self.origin),
            "negate": self.negate,
            "occupied_thresh": self.occupied_thresh,
            "free_thresh": self.free_thresh,
        }


def ros_map_metadata(raster: MapRaster, image: str) -> RosMapMetadata:
    """YAML metadata of :func:`trinary_pixels` of ``raster``, saved as file ``image``."""
    s = raster.cell_size
    return RosMapMetadata(
        image=image,
        mode="trinary",
        resolution=float(s),
        origin=(float(raster.ix0 * s), float(raster.iy0 * s), 0.0),
        negate=0,
        occupied_thresh=ROS_OCCUPIED_THRESH,
        free_thresh=ROS_FREE_THRESH,
    )


# ---------------------------------------------------------------------- regions


def region_cells(x0: float, y0: float, x1: float, y1: float, cell_size: float) -> CellBounds:
    """The cells meeting the half-open map-frame box ``[x0, x1) x [y0, y1)`` [m].

    Raises ValueError for a non-finite coordinate or an empty or inverted box.
    """
    for name, value in (("x0", x0), ("y0", y0), ("x1", x1), ("y1", y1)):
        if not math.isfinite(value):
            raise ValueError(f"{name} must be finite, got {value!r}")
    if not (x1 > x0 and y1 > y0):
        raise ValueError(f"the box must have x1 > x0 and y1 > y0, got ({x0}, {y0}, {x1}, {y1})")
    s = float(cell_size)
    return CellBounds(
        math.floor(x0 / s),
        math.floor(y0 / s),
        max(math.ceil(x1 / s), math.floor(x0 / s) + 1),
        max(math.ceil(y1 / s), math.floor(y0 / s) + 1),
    )
