"""Retention in the archive, on a real SQLite file and a real PostgreSQL database with a
simulated clock: a version equal to the current one is not written again, old versions are
pruned by the policy from the worker's steps (SQLite: their pages go back to the file
system), the current version and a version being read are never pruned (PostgreSQL: not
by another archive process either), a schema-1 SQLite database is migrated, a database
from a newer archive is refused."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from himm.export.raster import raster_of
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since, snapshot_of
from himm.retention.policy import DAY_NS, HOUR_NS, NS_PER_S, RetentionPolicy
from himm_services.archive.pruning import Pruner
from himm_services.archive.replicas import ArchiveCore, ReplicaRegistry
from himm_services.archive.schema import SCHEMA_VERSION
from himm_services.archive.storage import NewVersion, SQLiteRepository, StorageError
from himm_services.runtime.bus import Counters
from repository_support import scalar

START = 1_800_000_000 * NS_PER_S  # simulated wall clock, ns since the epoch
MINUTE = 60 * NS_PER_S


def grid_with(seed: int, n: int = 4000) -> HistogramGrid:
    rng = np.random.default_rng(seed)
    grid = HistogramGrid()
    grid.apply_delta(rng.integers(-200, 200, (n, 2)), rng.integers(0, 16, n))
    return grid


def version_of(grid: HistogramGrid, seq: int, map_id: str = "m1") -> NewVersion:
    return NewVersion(map_id, "r1", "map", seq, seq, raster_of(grid.dense()))


def write_history(repo, minutes: int, step_min: int = 10) -> HistogramGrid:
    """A version every ``step_min`` minutes for ``minutes`` of simulated time, each one
    obstacle different (a new tile each, as a moving robot's maps differ)."""
    grid = grid_with(1)
    rng = np.random.default_rng(2)
    for k, t in enumerate(range(0, minutes, step_min)):
        grid.apply_delta(rng.integers(-200, 200, (40, 2)), np.full(40, 15))
        assert repo.write_version(version_of(grid, k + 1), START + t * MINUTE) is not None
    return grid


@pytest.fixture
def repo(make_repo):
    return make_repo()


def test_a_version_equal_to_the_current_one_is_not_written(repo) -> None:
    grid = grid_with(3)
    first = repo.write_version(version_of(grid, 1), START)
    assert first is not None and first.version == 1
    assert repo.write_version(version_of(grid, 2), START + MINUTE) is None  # same cells, later seq
    assert [v.version for v in repo.versions("m1")] == [1]
    assert repo.get_map("m1").updated_ns == START
    grid.apply_delta([[300, 300]], [7])  # a cell no version had
    assert repo.write_version(version_of(grid, 3), START + 2 * MINUTE).version == 2


def test_a_parked_robot_gets_no_new_version_and_the_skips_are_counted(repo) -> None:
    """The mapper publishes a delta after every scan, empty when nothing changed: the
    replica's seq moves on, the cells do not."""
    counters, clock = Counters(), [START]
    core = ArchiveCore(ReplicaRegistry(), repo, counters, version_interval_s=60.0, wall_ns=lambda: clock[0])
    grid, point = grid_with(4), 0
    core.on_liveliness("himm/r1/alive/mapper", True, 0.0)
    [(robot, query)] = core.due_queries(0.0)
    core.on_snapshot(robot, query, snapshot_of(grid, "r1", "m1", 1, 1), 0.0)
    point, seq = grid.checkpoint(), 1
    for minute in range(1, 11):  # parked: an empty delta a second, a version due each minute
        for s in range(60):
            seq += 1
            delta, point = delta_since(grid, point, "r1", "m1", seq, 0)
            assert len(delta.values) == 0
            core.on_delta(delta, minute * 60.0 + s)
        clock[0] = START + minute * MINUTE
        core.due_versions(minute * 60.0 + 60)
    assert len(repo.versions("r1.m1")) == 1
    assert counters.get("versions_written") == 1 and counters.get("versions_unchanged") == 9
    grid.apply_delta([[5, 5]], [15])
    delta, point = delta_since(grid, point, "r1", "m1", seq + 1, 0)
    core.on_delta(delta, 2000.0)
    core.due_versions(2000.0)
    assert len(repo.versions("r1.m1")) == 2 and repo.versions("r1.m1")[-1].created_ns == clock[0]


def test_versions_are_pruned_by_the_policy_and_their_pages_reclaimed(repo) -> None:
    write_history(repo, minutes=3 * 24 * 60)  # three days, a version every 10 min: 432
    versions = repo.versions("m1")
    assert len(versions) == 432
    on_sqlite = isinstance(repo, SQLiteRepository)
    if on_sqlite:
        assert repo.reclaims_space
        repo._writer.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        size_before = repo.path.stat().st_size
    now = versions[-1].created_ns
    counters, policy = Counters(), RetentionPolicy(3600, 86400)
    pruner = Pruner(repo, policy, counters, interval_s=300.0, wall_ns=lambda: now)
    steps = 0
    while pruner.step(0.0):  # the worker's steps: one map and one batch at a time
        steps += 1
    assert steps == 2  # 400-odd versions to delete: two batches of at most PRUNE_BATCH
    kept = repo.versions("m1")
    keep = policy.keep([v.created_ns for v in versions], now)
    expected = [v.version for v, k in zip(versions, keep, strict=True) if k]
    assert [v.version for v in kept] == expected and kept[-1].version == 432
    assert len([v for v in kept if now - v.created_ns <= HOUR_NS]) == 7  # all of the last hour
    assert len(kept) < 40 and counters.get("versions_pruned") == 432 - len(kept)
    if on_sqlite:  # the pages went back: no free pages left in the file, and it shrank
        assert repo.page_counts()[1] == 0
        repo._writer.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
        assert repo.path.stat().st_size < size_before / 3
        assert repo.integrity_check() == "ok"
    # no blob is left that no tile uses, and every tile's blob is there
    assert scalar(repo, "SELECT count(*) FROM blobs WHERE hash NOT IN (SELECT blob_hash FROM tiles)") == 0
    assert scalar(repo, "SELECT count(*) FROM tiles WHERE blob_hash NOT IN (SELECT hash FROM blobs)") == 0
    for v in kept:  # every kept version loads whole (its tiles survived the blob cleanup)
        record, raster = repo.load_raster("m1", v.version)
        assert record.known_cells == raster.known_count()
    assert not pruner.step(100.0)  # the next pass is 300 s after this one
    assert not pruner.step(299.0)


def test_the_next_pass_prunes_what_has_aged_since(repo) -> None:
    write_history(repo, minutes=6 * 60)  # six hours
    clock = [repo.versions("m1")[-1].created_ns]
    pruner = Pruner(
        repo, RetentionPolicy(3600, 86400), Counters(), interval_s=300.0, wall_ns=lambda: clock[0]
    )
    pruner.run_pass(0.0)
    first = len(repo.versions("m1"))
    clock[0] += 2 * DAY_NS
    assert not pruner.step(10.0)  # not due yet
    while pruner.step(400.0):
        pass
    assert len(repo.versions("m1")) < first
    assert [v.version for v in repo.versions("m1")] == [36]  # one day's newest: the newest of all


def test_the_current_version_and_a_version_being_read_are_never_pruned(repo) -> None:
    write_history(repo, minutes=60)  # versions 1..6
    pruned: list[tuple[str, list[int]]] = []
    repo.watch_prunes(lambda m, vs: pruned.append((m, vs)))
    with repo.reading("m1", 2), repo.reading("m1", 2), repo.reading("m1", 3):
        assert repo.prune_versions("m1", [1, 2, 3, 6]) == [1]  # 6 is current; 2, 3 are being read
    assert repo.prune_versions("m1", [2, 3, 6, 99]) == [2, 3]
    assert [v.version for v in repo.versions("m1")] == [4, 5, 6]
    assert pruned == [("m1", [1]), ("m1", [2, 3])]
    assert repo.prune_versions("nope", [1]) == [] and repo.prune_versions("m1", []) == []
    repo.delete_map("m1")
    assert repo.prune_versions("m1", [4]) == []


def downgrade_to_schema_1(path: Path) -> None:
    """Make ``path`` what schema 1 wrote: a tile row per version, no ``content`` column,
    no auto_vacuum."""
    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute(
        "CREATE TABLE tiles_1 (map_id TEXT NOT NULL, version INTEGER NOT NULL, tx INTEGER NOT NULL, "
        "ty INTEGER NOT NULL, blob_hash BLOB NOT NULL, PRIMARY KEY (map_id, version, ty, tx)) WITHOUT ROWID"
    )
    conn.execute(
        "INSERT INTO tiles_1 SELECT t.map_id, v.version, t.tx, t.ty, t.blob_hash FROM tiles t "
        "JOIN versions v ON v.map_id = t.map_id AND v.version >= t.first_version "
        "AND (t.until_version IS NULL OR v.version < t.until_version)"
    )
    conn.execute("DROP TABLE tiles")
    conn.execute("ALTER TABLE tiles_1 RENAME TO tiles")
    conn.execute("CREATE INDEX tiles_by_blob ON tiles (blob_hash)")
    conn.execute("ALTER TABLE versions DROP COLUMN content")
    conn.execute("UPDATE meta SET value = '1' WHERE key = 'schema_version'")
    conn.execute("PRAGMA auto_vacuum=NONE")
    conn.execute("VACUUM")
    assert conn.execute("PRAGMA auto_vacuum").fetchone()[0] == 0
    conn.close()


def test_a_schema_1_database_is_migrated_and_nothing_stored_is_lost(tmp_path: Path) -> None:
    path = tmp_path / "archive.sqlite3"
    repo = SQLiteRepository(path)
    grid = write_history(repo, minutes=30)
    before = [(v.version, v.digest) for v in repo.versions("m1")]
    rasters = [repo.load_raster("m1", v)[1].state for v, _ in before]
    repo.close()
    downgrade_to_schema_1(path)
    repo = SQLiteRepository(path)
    try:
        conn = sqlite3.connect(path)
        assert conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0] == str(
            SCHEMA_VERSION
        )
        assert conn.execute("PRAGMA auto_vacuum").fetchone()[0] == 2  # INCREMENTAL, after the VACUUM
        assert conn.execute("SELECT count(*) FROM versions WHERE content IS NULL").fetchone()[0] == 0
        conn.close()
        assert [(v.version, v.digest) for v in repo.versions("m1")] == before
        for (v, _), state in zip(before, rasters, strict=True):
            assert np.array_equal(repo.load_raster("m1", v)[1].state, state)
        # the migrated content hash recognises the current cells at once
        assert repo.write_version(version_of(grid, 99), START + DAY_NS) is None
    finally:
        repo.close()


@pytest.fixture
def two_archives(postgres_url: str):
    """Two repositories on one PostgreSQL database: two archive processes (their own sessions)."""
    from himm_services.archive.postgres import PostgresRepository

    pair = (PostgresRepository(postgres_url), PostgresRepository(postgres_url))
    yield pair
    for repo in pair:
        repo.close()


def test_a_version_being_read_by_another_archive_process_is_not_pruned(two_archives) -> None:
    first, second = two_archives
    write_history(first, minutes=60)  # versions 1..6
    with first.reading("m1", 2):
        assert second.prune_versions("m1", [1, 2, 3]) == [1, 3]
        assert first.load_raster("m1", 2) is not None
    assert second.prune_versions("m1", [2]) == [2]
    assert [v.version for v in first.versions("m1")] == [4, 5, 6]


def test_a_database_from_a_newer_archive_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "archive.sqlite3"
    SQLiteRepository(path).close()
    with sqlite3.connect(path) as conn:
        conn.execute("UPDATE meta SET value = '99' WHERE key = 'schema_version'")
    with pytest.raises(StorageError, match="schema 99"):
        SQLiteRepository(path)


def test_prunes_and_deletes_are_heard_by_the_other_archive_processes(two_archives) -> None:
    """An archive's API forgets what another process pruned or deleted (its caches listen)."""
    from archive_support import wait_for

    first, second = two_archives
    heard: list[tuple[str, list[int]]] = []
    first.watch_prunes(lambda m, vs: heard.append((m, vs)))
    write_history(first, minutes=60)  # versions 1..6
    assert second.prune_versions("m1", [1, 2]) == [1, 2]
    assert wait_for(lambda: heard == [("m1", [1, 2])], 30), heard
    assert first.prune_versions("m1", [3]) == [3]  # its own prune: once, from itself
    assert second.delete_map("m1")
    assert wait_for(lambda: len(heard) == 3, 30), heard
    assert heard == [("m1", [1, 2]), ("m1", [3]), ("m1", [1, 2, 3, 4, 5, 6])]
