"""The archive's repositories, SQLite and PostgreSQL (a real server the tests start): versions
are whole, immutable, deduplicated; deletes leave tombstones. The contract tests run on both
backends (``make_repo``); the SQLite file's own properties and PostgreSQL's own (its
migrations, its URL's password) have tests of their own."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from himm.export.raster import raster_of
from himm.mapping.grid import CellBounds, HistogramGrid
from himm_services.archive.storage import (
    MapConflict,
    MapDeleted,
    NewVersion,
    NotIncremental,
    SQLiteRepository,
    StorageError,
    VersionTiles,
)
from repository_support import scalar, sql


def grid_with(seed: int, n: int = 3000) -> HistogramGrid:
    rng = np.random.default_rng(seed)
    grid = HistogramGrid()
    cells = rng.integers(-150, 150, (n, 2))
    grid.apply_delta(cells, rng.integers(0, 16, n))
    return grid


def new(grid: HistogramGrid, map_id: str = "m1", robot: str = "r1", seq: int = 1) -> NewVersion:
    return NewVersion(map_id, robot, "map", seq, seq * 10, raster_of(grid.dense()))


@pytest.fixture
def repo(make_repo):
    return make_repo()


@pytest.fixture
def sqlite_repo(tmp_path: Path) -> SQLiteRepository:
    r = SQLiteRepository(tmp_path / "a" / "archive.sqlite3")
    yield r
    r.close()


def test_versions_round_trip_and_stay_immutable(repo) -> None:
    first = grid_with(1)
    v1 = repo.write_version(new(first, seq=5))
    second = grid_with(1)
    second.apply_delta([[0, 0], [400, -300]], [15, 7])
    v2 = repo.write_version(new(second, seq=9))
    assert (v1.version, v2.version) == (1, 2)
    rec1, r1 = repo.load_raster("m1", 1)
    rec2, r2 = repo.load_raster("m1", 2)
    assert rec1 == v1 and rec2 == v2 and rec1.seq == 5
    assert np.array_equal(r1.state, raster_of(first.dense()).state) and r1.box == first.bounds()
    assert np.array_equal(r2.state, raster_of(second.dense()).state)
    m = repo.get_map("m1")
    assert m is not None and m.current_version == 2 and m.bounds == second.bounds() and m.robot_id == "r1"
    assert [v.version for v in repo.versions("m1")] == [1, 2]
    assert repo.load_raster("m1", 3) is None and repo.get_map("nope") is None


def test_unchanged_tiles_are_stored_once(repo) -> None:
    grid = grid_with(2)
    for seq in range(1, 5):
        grid.apply_delta([[3, 3]], [seq])  # one tile changes in each version
        repo.write_version(new(grid, seq=seq))
    per_version = repo.get_version("m1", 1).tiles
    # a tile row holds a run of versions: each later version adds one row (and one blob)
    assert scalar(repo, "SELECT count(*) FROM tiles") == per_version + 3
    assert scalar(repo, "SELECT count(*) FROM blobs") == per_version + 3
    assert [v.tiles for v in repo.versions("m1")] == [per_version] * 4


def changed_tiles(grid: HistogramGrid, point: int) -> list[tuple[int, int, np.ndarray]]:
    out = []
    for tx, ty in grid.changed_tiles_since(point).tolist():
        states = grid.tile_states(tx, ty)
        assert states is not None
        out.append((tx, ty, states))
    return out


def test_a_version_of_the_changed_tiles_stores_one_row_per_changed_tile(repo) -> None:
    grid = grid_with(3)
    point = grid.checkpoint()
    full = VersionTiles(grid.cell_size, list(grid.tiles()), grid.bounds())
    v1 = repo.write_version(NewVersion("m1", "r1", "map", 1, 10, tiles=full))
    rows, blobs = scalar(repo, "SELECT count(*) FROM tiles"), scalar(repo, "SELECT count(*) FROM blobs")
    assert v1 is not None and v1.tiles == rows
    for seq, (cell, value) in enumerate([((3, 3), 15), ((3, 4), 2), ((1000, -700), 9)], start=2):
        grid.apply_delta([cell], [value])
        changes = VersionTiles(grid.cell_size, changed_tiles(grid, point), base=seq - 1)
        point = grid.checkpoint()
        record = repo.write_version(NewVersion("m1", "r1", "map", seq, seq * 10, tiles=changes))
        assert record is not None and record.version == seq
        rows, blobs = rows + 1, blobs + 1
        assert scalar(repo, "SELECT count(*) FROM tiles") == rows
        assert scalar(repo, "SELECT count(*) FROM blobs") == blobs
        # what it reads back, and its figures, are those of the whole map written at once
        got, raster = repo.load_raster("m1", seq)
        expected = raster_of(grid.dense())
        assert np.array_equal(raster.state, expected.state) and raster.box == expected.box
        assert got.bounds == grid.bounds() == repo.get_map("m1").bounds
        assert got.known_cells == expected.known_count() and got.occupied_cells == expected.occupied_count()
        assert got.tiles == len(list(grid.tiles()))
    # the same changes again: nothing to write; changes on an old version: not as changes
    again = VersionTiles(grid.cell_size, changes.tiles, base=4)
    assert repo.write_version(NewVersion("m1", "r1", "map", 9, 90, tiles=again)) is None
    stale = VersionTiles(grid.cell_size, changes.tiles, base=2)
    with pytest.raises(NotIncremental):
        repo.write_version(NewVersion("m1", "r1", "map", 9, 90, tiles=stale))
    # older versions read back as they were; a region reads only the tiles it covers
    _, first = repo.load_raster("m1", 1)
    assert first.state[3 - first.iy0, 3 - first.ix0] != 16
    box = CellBounds(0, 0, 10, 10)
    _, region = repo.load_raster("m1", 4, box)
    assert region.box == box and np.array_equal(region.state, raster_of(grid.dense()).crop(box).state)
    assert repo.prune_versions("m1", [1, 2]) == [1, 2]
    assert np.array_equal(repo.load_raster("m1", 4)[1].state, raster_of(grid.dense()).state)
    assert scalar(repo, "SELECT count(*) FROM blobs WHERE hash NOT IN (SELECT blob_hash FROM tiles)") == 0


def test_the_database_is_wal_with_full_sync(sqlite_repo: SQLiteRepository) -> None:
    repo = sqlite_repo
    with sqlite3.connect(repo.path) as conn:
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert repo._writer.execute("PRAGMA synchronous").fetchone()[0] == 2  # FULL
    assert repo.integrity_check() == "ok" and repo.check_writable()


def test_a_damaged_version_is_never_served(repo) -> None:
    import zlib

    repo.write_version(new(grid_with(3)))
    h = scalar(repo, "SELECT hash FROM blobs LIMIT 1")
    sql(repo, "UPDATE blobs SET data = ? WHERE hash = ?", zlib.compress(bytes(4096)), h)
    with pytest.raises(StorageError, match="digest|damaged"):
        repo.load_raster("m1", 1)


def test_a_version_read_after_another_decodes_only_its_changed_tiles(make_repo) -> None:
    repo = make_repo()
    grid = grid_with(8)
    repo.write_version(new(grid, seq=1))
    grid.apply_delta([[3, 3]], [15])  # one tile changes
    repo.write_version(new(grid, seq=2))
    tiles = repo.versions("m1")[0].tiles
    repo.load_raster("m1", 1)
    assert (repo.tile_cache.hits, repo.tile_cache.misses) == (0, tiles)
    _, second = repo.load_raster("m1", 2)
    assert (repo.tile_cache.hits, repo.tile_cache.misses) == (tiles - 1, tiles + 1)
    assert np.array_equal(second.state, raster_of(grid.dense()).state)


def test_without_a_tile_cache_every_load_decodes_and_checks_every_tile(make_repo) -> None:
    repo = make_repo(tile_cache_mb=0)
    grid = grid_with(9)
    repo.write_version(new(grid))
    for _ in range(2):
        _, raster = repo.load_raster("m1", 1)
        assert np.array_equal(raster.state, raster_of(grid.dense()).state)
    assert len(repo.tile_cache) == 0 and repo.tile_cache.hits == 0
    lose_a_blob = "DELETE FROM blobs WHERE hash = (SELECT hash FROM blobs LIMIT 1)"
    if make_repo.backend == "postgres":  # a foreign key: the database refuses to lose a used tile
        import psycopg

        with pytest.raises(psycopg.errors.ForeignKeyViolation):
            sql(repo, lose_a_blob)
        sql(repo, "ALTER TABLE tiles DROP CONSTRAINT tiles_blob_hash_fkey")  # to see the load's check
    sql(repo, lose_a_blob)
    with pytest.raises(StorageError, match="missing"):
        repo.load_raster("m1", 1)


def test_deleting_leaves_a_tombstone(repo) -> None:
    repo.write_version(new(grid_with(4)))
    repo.write_version(new(grid_with(5), map_id="m2"))
    assert repo.delete_map("m1") and not repo.delete_map("m1") and not repo.delete_map("zz")
    assert repo.get_map("m1") is None and repo.versions("m1") == [] and repo.is_deleted("m1")
    with pytest.raises(MapDeleted):
        repo.write_version(new(grid_with(4)))
    assert repo.load_raster("m2", 1) is not None  # shared blobs survive
    assert scalar(repo, "SELECT count(*) FROM blobs WHERE hash NOT IN (SELECT blob_hash FROM tiles)") == 0


def test_a_map_id_belongs_to_one_robot(repo) -> None:
    repo.write_version(new(grid_with(6)))
    with pytest.raises(MapConflict):
        repo.write_version(new(grid_with(6), robot="r2"))


def test_uint64_sequence_numbers_survive(repo) -> None:
    repo.write_version(NewVersion("m1", "r1", "map", 2**64 - 1, -(2**63), raster_of(grid_with(7).dense())))
    assert repo.versions("m1")[0].seq == 2**64 - 1 and repo.versions("m1")[0].stamp_ns == -(2**63)


def test_maps_filter_and_page(repo) -> None:
    for i in range(5):
        repo.write_version(
            new(grid_with(i, 50), map_id=f"m{i}", robot="a" if i % 2 else "b"), now_ns=1000 * (i + 1)
        )
    page, total = repo.maps(limit=2, offset=0)
    assert total == 5 and [m.map_id for m in page] == ["m4", "m3"]
    only_a, total_a = repo.maps(robot_id="a")
    assert total_a == 2 and {m.map_id for m in only_a} == {"m1", "m3"}
    _, in_range = repo.maps(since_ns=2000, until_ns=3000)
    assert in_range == 2
    assert {r.robot_id for r in repo.robots()} == {"a", "b"}


def test_reopening_keeps_everything(make_repo) -> None:
    first = make_repo()
    first.write_version(new(grid_with(8)))
    first.close()
    again = make_repo()
    assert again.get_map("m1") is not None and again.load_raster("m1", 1) is not None


def test_an_unusable_path_is_a_storage_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(StorageError):
        SQLiteRepository(blocker / "archive.sqlite3")


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 4 MiB tmpfs (root only; elsewhere skipped with the reason)."""
    import os
    import subprocess

    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=4m", "tmpfs", str(mount)], capture_output=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.decode().strip()}")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def test_a_full_disk_is_reported_writes_resume_when_space_returns_and_nothing_is_lost(
    small_disk: Path,
) -> None:
    repo = SQLiteRepository(small_disk / "archive.sqlite3", tile_cache_mb=0)
    try:
        first = grid_with(1, n=500)
        repo.write_version(new(first, seq=1))
        assert repo.writable_reason() is None
        filler = small_disk / "filler"
        with filler.open("wb", buffering=0) as out:  # fill the disk to the last byte
            for chunk in (64 * 1024, 4096, 512, 1):
                try:
                    while True:
                        out.write(bytes(chunk))
                except OSError:
                    pass
        reason = repo.writable_reason()
        assert reason is not None and ("space" in reason or "full" in reason), reason
        with pytest.raises(StorageError):
            for seq in range(2, 40):  # versions that do not fit
                repo.write_version(new(grid_with(seq, n=3000), seq=seq))
        assert not repo.check_writable()
        # reads hold: the version archived before is whole
        rec, raster = repo.load_raster("m1", 1)
        assert rec.seq == 1 and np.array_equal(raster.state, raster_of(first.dense()).state)
        filler.unlink()  # space returns
        assert repo.writable_reason() is None
        later = repo.write_version(new(grid_with(99, n=500), seq=99))
        assert later.version >= 2 and repo.integrity_check() == "ok"
        assert [v.seq for v in repo.versions("m1")][0] == 1
    finally:
        repo.close()
