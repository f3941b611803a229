"""The pure map-export core: classification, picture row order, ROS metadata, tiles, regions."""

from __future__ import annotations

import numpy as np
import pytest

from himm.export.raster import (
    CV_PALETTE,
    PGM_FREE,
    PGM_OCCUPIED,
    PGM_UNKNOWN,
    ROS_FREE_THRESH,
    ROS_OCCUPIED_THRESH,
    MapRaster,
    assemble_stacked,
    assemble_tiles,
    cv_pixels,
    occupancy,
    permanent_pixels,
    raster_of,
    region_cells,
    ros_map_metadata,
    split_tiles,
    states_of,
    tile_box,
    trinary_pixels,
)
from himm.mapping.grid import CellBounds, HistogramGrid


def small_grid() -> HistogramGrid:
    """Cells (x, y) -> CV: (-2, -1) 15, (0, -1) 11, (1, 0) 12, (-2, 1) 0; the rest unknown."""
    grid = HistogramGrid()
    grid.apply_delta([[-2, -1], [0, -1], [1, 0], [-2, 1]], [15, 11, 12, 0])
    return grid


def test_raster_of_a_grid_holds_its_cvs_and_known_cells() -> None:
    grid = small_grid()
    raster = raster_of(grid.dense())
    assert raster.box == CellBounds(-2, -1, 2, 2) and raster.cell_size == grid.cell_size
    assert np.array_equal(raster.cv, grid.region(-2, -1, 2, 2))
    assert np.array_equal(raster.known, grid.known_region(-2, -1, 2, 2))
    assert raster.known_count() == 4 and raster.occupied_count(12) == 2


def test_pictures_put_the_largest_y_on_top_and_classify_by_threshold() -> None:
    raster = raster_of(small_grid().dense())
    # rows top to bottom are y = 1, 0, -1; columns x = -2..1
    assert permanent_pixels(raster).tolist() == [
        [255, 128, 128, 128],
        [128, 128, 128, 0],
        [0, 128, 255, 128],
    ]
    assert trinary_pixels(raster).tolist() == [
        [PGM_FREE, PGM_UNKNOWN, PGM_UNKNOWN, PGM_UNKNOWN],
        [PGM_UNKNOWN, PGM_UNKNOWN, PGM_UNKNOWN, PGM_OCCUPIED],
        [PGM_OCCUPIED, PGM_UNKNOWN, PGM_FREE, PGM_UNKNOWN],
    ]
    # a lower threshold makes the CV-11 cell occupied too
    assert permanent_pixels(raster, threshold=11)[2].tolist() == [0, 128, 0, 128]
    # OccupancyGrid values keep row 0 = lowest y
    assert occupancy(raster).tolist() == [[100, -1, 0, -1], [-1, -1, -1, 100], [0, -1, -1, -1]]


def test_cv_shades_use_the_palette_by_state() -> None:
    raster = raster_of(small_grid().dense())
    pixels = cv_pixels(raster)
    assert pixels[2, 0] == 16 and pixels[0, 0] == 1 and pixels[0, 1] == 0
    assert CV_PALETTE[1].tolist() == [255, 255, 255]  # CV 0: white
    assert CV_PALETTE[16].tolist() == [0, 0, 0]  # CV 15: black
    assert len({tuple(c) for c in CV_PALETTE[:17]}) == 17  # unknown differs from every shade


def test_ros_metadata_origin_is_the_lower_left_corner() -> None:
    raster = raster_of(small_grid().dense())
    meta = ros_map_metadata(raster, "m_v1.pgm").as_dict()
    assert list(meta) == ["image", "mode", "resolution", "origin", "negate", "occupied_thresh", "free_thresh"]
    assert meta["resolution"] == pytest.approx(0.1)
    assert meta["origin"] == pytest.approx([-0.2, -0.1, 0.0])
    assert meta["negate"] == 0 and meta["mode"] == "trinary"


def test_trinary_values_load_back_as_what_they_mean_in_map_server() -> None:
    # nav2_map_server (trinary, negate 0): occ = 1 - p / 255; occ > occupied -> 100,
    # occ < free -> 0, else -1.
    def load(pixel: int) -> int:
        occ = 1.0 - pixel / 255.0
        if occ > ROS_OCCUPIED_THRESH:
            return 100
        if occ < ROS_FREE_THRESH:
            return 0
        return -1

    assert (load(PGM_OCCUPIED), load(PGM_FREE), load(PGM_UNKNOWN)) == (100, 0, -1)


def test_tiles_round_trip_across_negative_coordinates() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        ix0, iy0 = (int(v) for v in rng.integers(-300, 300, 2))
        w, h = (int(v) for v in rng.integers(1, 200, 2))
        state = rng.integers(0, 17, (h, w)).astype(np.uint8)
        state[rng.random((h, w)) < 0.5] = 0
        raster = MapRaster(state, ix0, iy0, 0.1)
        tiles = split_tiles(raster)
        assert all(t.shape == (64, 64) and t.any() for _, _, t in tiles)
        assert all((tx * 64, ty * 64) >= (-(10**9), -(10**9)) for tx, ty, _ in tiles)
        back = assemble_tiles(tiles, raster.box, 0.1)
        assert back.box == raster.box and np.array_equal(back.state, state)


def test_assembly_places_stacked_tiles_as_one_by_one_and_refuses_strays() -> None:
    rng = np.random.default_rng(5)
    state = rng.integers(1, 17, (150, 140)).astype(np.uint8)
    raster = MapRaster(state, -70, 30, 0.1)
    tiles = split_tiles(raster)
    positions = np.array([(tx, ty) for tx, ty, _ in tiles], dtype=np.int64)
    stack = np.stack([tile for _, _, tile in tiles])
    back = assemble_stacked(positions[::-1].copy(), stack[::-1].copy(), raster.box, 0.1)  # any order
    assert back.box == raster.box and np.array_equal(back.state, state)
    with pytest.raises(ValueError, match=r"tile \(5, 0\) lies outside the box"):
        assemble_tiles([*tiles, (5, 0, tiles[0][2])], raster.box, 0.1)
    with pytest.raises(ValueError, match="has shape"):
        assemble_tiles([(tiles[0][0], tiles[0][1], np.zeros((64, 63), np.uint8))], raster.box, 0.1)
    with pytest.raises(ValueError, match="positions for tiles"):
        assemble_stacked(positions[:1], stack, raster.box, 0.1)


def test_tile_box_aligns_outwards() -> None:
    assert tile_box(CellBounds(-1, 0, 1, 64)) == CellBounds(-64, 0, 64, 64)
    assert tile_box(CellBounds(64, -65, 65, -64)) == CellBounds(64, -128, 128, -64)


def test_crop_fills_outside_cells_as_unknown() -> None:
    raster = raster_of(small_grid().dense())
    part = raster.crop(CellBounds(1, 0, 3, 1))
    assert part.state.tolist() == [[13, 0]]


def test_states_of_rejects_mismatched_or_too_large_values() -> None:
    with pytest.raises(ValueError):
        states_of(np.zeros((2, 2)), np.zeros((2, 3), dtype=bool))
    with pytest.raises(ValueError):
        states_of(np.full((1, 1), 255), np.ones((1, 1), dtype=bool))


def test_region_cells_covers_the_half_open_box() -> None:
    assert region_cells(0.0, 0.0, 1.0, 0.5, 0.1) == CellBounds(0, 0, 10, 5)
    assert region_cells(-0.15, -0.05, 0.05, 0.05, 0.1) == CellBounds(-2, -1, 1, 1)
    for bad in [(float("nan"), 0, 1, 1), (0, 0, float("inf"), 1), (1, 0, 0, 1), (0, 0, 1, 0)]:
        with pytest.raises(ValueError):
            region_cells(*bad, 0.1)


def test_permanent_indices_match_the_greyscale_picture_and_unknown_has_one_colour() -> None:
    from himm.export.raster import PERMANENT_PALETTE, UNKNOWN_RGB, permanent_indices

    raster = raster_of(small_grid().dense())
    colours = PERMANENT_PALETTE[permanent_indices(raster)]
    grey = permanent_pixels(raster)
    known = grey != 128
    assert np.array_equal(colours[..., 0][known], grey[known])
    assert (colours[~known] == UNKNOWN_RGB).all() and (~known).any()
    # the same colour for unknown in both styles, and it is no grey (CVs are greys)
    assert tuple(PERMANENT_PALETTE[2]) == tuple(CV_PALETTE[0]) == UNKNOWN_RGB
    assert len(set(UNKNOWN_RGB)) > 1
