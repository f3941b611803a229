"""The PostgreSQL archive's own properties, on a real server the tests start: versioned
migrations, a URL whose password is never shown, backends chosen by URL scheme, health
that follows the server, and several archive processes writing one map, one killed -9."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from himm_services.archive.backends import open_repository, redact_url
from himm_services.archive.pg_schema import MIGRATIONS, SCHEMA_VERSION, Migration
from himm_services.archive.postgres import PostgresRepository
from himm_services.archive.settings import ArchiveSettings
from himm_services.archive.storage import SQLiteRepository, StorageError
from himm_services.runtime.settings import SettingsError, load_settings
from pg_support import PASSWORD
from repository_support import scalar, sql

TESTS = Path(__file__).resolve().parents[2]


def test_a_new_database_is_migrated_once(postgres_url: str) -> None:
    repo = PostgresRepository(postgres_url)
    repo.close()
    again = PostgresRepository(postgres_url)
    try:
        rows = sql(again, "SELECT version, description FROM schema_version ORDER BY version")
        assert [r[0] for r in rows] == [
            m.version for m in MIGRATIONS
        ] and again.schema_version == SCHEMA_VERSION
    finally:
        again.close()


def test_later_migrations_apply_in_order_and_a_failing_one_changes_nothing(postgres_url: str) -> None:
    PostgresRepository(postgres_url).close()
    good = Migration(SCHEMA_VERSION + 1, "a note per map", ("ALTER TABLE maps ADD COLUMN note text",))
    bad = Migration(
        SCHEMA_VERSION + 2,
        "half done",
        ("CREATE TABLE extra (x integer)", "ALTER TABLE nowhere ADD COLUMN y integer"),
    )
    with pytest.raises(StorageError, match="nowhere"):
        PostgresRepository(postgres_url, migrations=(*MIGRATIONS, good, bad))
    # the whole run was one transaction: not even the good step stayed
    repo = PostgresRepository(postgres_url, migrations=(*MIGRATIONS, good))
    try:
        assert scalar(repo, "SELECT max(version) FROM schema_version") == SCHEMA_VERSION + 1
        assert scalar(repo, "SELECT count(*) FROM information_schema.columns WHERE column_name = 'note'") == 1
        assert scalar(repo, "SELECT to_regclass('extra') IS NULL") is True
    finally:
        repo.close()
    # an archive of the schema before it refuses the newer database
    with pytest.raises(
        StorageError, match=f"schema {SCHEMA_VERSION + 1}, this archive needs {SCHEMA_VERSION}"
    ):
        PostgresRepository(postgres_url)


def test_archives_starting_together_migrate_once(postgres_url: str) -> None:
    opened: list[PostgresRepository] = []
    errors: list[BaseException] = []

    def open_one() -> None:
        try:
            opened.append(PostgresRepository(postgres_url, pool_size=1))
        except BaseException as exc:
            errors.append(exc)

    threads = [threading.Thread(target=open_one) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    try:
        assert not errors and len(opened) == 4
        assert scalar(opened[0], "SELECT count(*) FROM schema_version") == len(MIGRATIONS)
    finally:
        for repo in opened:
            repo.close()


def test_the_password_is_never_shown(postgres_url: str, postgres_server) -> None:
    assert PASSWORD in postgres_url and PASSWORD not in redact_url(postgres_url)
    assert redact_url(postgres_url).startswith("postgresql://himm:***@127.0.0.1:")
    repo = PostgresRepository(postgres_url)
    try:
        assert PASSWORD not in repr(repo) and PASSWORD not in repo.shown
    finally:
        repo.close()
    wrong = postgres_server.url(postgres_url.rsplit("/", 1)[1], password="wrong-" + PASSWORD)
    with pytest.raises(StorageError) as refused:
        PostgresRepository(wrong, connect_timeout_s=10)
    assert "password authentication failed" in str(refused.value) and PASSWORD not in str(refused.value)
    # nor by a bad setting's message
    with pytest.raises(SettingsError) as bad:
        load_settings(ArchiveSettings, database_url=f"not a url {PASSWORD}")
    assert "HIMM_DATABASE_URL" in str(bad.value) and PASSWORD not in str(bad.value)


def test_the_url_scheme_chooses_the_backend(postgres_url: str, tmp_path: Path) -> None:
    repo = open_repository(ArchiveSettings(data_dir=tmp_path, database_url=postgres_url))
    try:
        assert isinstance(repo, PostgresRepository)
    finally:
        repo.close()
    default = open_repository(ArchiveSettings(data_dir=tmp_path))
    assert isinstance(default, SQLiteRepository) and default.path == tmp_path / "archive.sqlite3"
    default.close()
    file = open_repository(ArchiveSettings(database_url=f"sqlite:///{tmp_path}/other.sqlite3"))
    assert isinstance(file, SQLiteRepository) and file.path == tmp_path / "other.sqlite3"
    file.close()
    with pytest.raises(StorageError, match=r"no archive backend for mysql://"):
        open_repository(ArchiveSettings(database_url="mysql://u:p@h/db"))


def _drop_sessions(server, url: str) -> None:
    """Terminate the repository's server sessions (as a server restart or a network cut would)."""
    with server.superuser() as conn:
        conn.execute(
            "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
            "WHERE datname = %s AND pid <> pg_backend_pid()",
            (url.rsplit("/", 1)[1],),
        )


def test_health_follows_the_server_and_the_pool_recovers(postgres_url: str, postgres_server) -> None:
    repo = PostgresRepository(postgres_url, pool_size=2)
    dbname = postgres_url.rsplit("/", 1)[1]
    try:
        assert repo.writable_reason() is None
        with postgres_server.superuser() as conn:
            conn.execute(f"ALTER DATABASE {dbname} SET default_transaction_read_only = on")
        _drop_sessions(postgres_server, postgres_url)
        reason = repo.writable_reason()
        assert reason is not None and "read-only" in reason, reason
        assert repo.get_map("m1") is None  # reads still work
        with postgres_server.superuser() as conn:
            conn.execute(f"ALTER DATABASE {dbname} RESET default_transaction_read_only")
        _drop_sessions(postgres_server, postgres_url)
        assert repo.writable_reason() is None and repo.check_writable()
    finally:
        repo.close()


def test_several_archive_processes_write_one_map_exactly_once_each_version_and_survive_a_kill(
    postgres_url: str,
) -> None:
    """Three writer processes race on one map (distinct seqs); one is killed with SIGKILL
    after its fifth acknowledged version. Versions are numbered 1..N without a gap or a
    duplicate, their seqs increase, every acknowledged version is there and whole."""
    PostgresRepository(postgres_url).close()  # migrated before the race
    writers, count = 3, 40
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    procs = [
        subprocess.Popen(
            [
                sys.executable,
                str(TESTS / "archive_writer.py"),
                postgres_url,
                str(k),
                str(writers),
                # The victim writes until it is killed: on a loaded machine the others may be
                # ahead of each of its first seqs (skipped), and it must still reach 5 acks.
                str(count if k > 1 else 100 * count),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for k in range(1, writers + 1)
    ]
    acked: list[tuple[int, int]] = []
    victim_acks = 0
    assert procs[0].stdout is not None
    try:
        for line in procs[0].stdout:  # the victim: killed mid-run, after 5 acknowledged versions
            if line.startswith("ack "):
                _, version, seq = line.split()
                acked.append((int(version), int(seq)))
                victim_acks += 1
                if victim_acks == 5:
                    os.kill(procs[0].pid, signal.SIGKILL)
                    break
        procs[0].communicate(timeout=60)  # drains and closes its pipes
        assert procs[0].returncode == -signal.SIGKILL
        for proc in procs[1:]:
            out, err = proc.communicate(timeout=240)
            assert proc.returncode == 0, err
            acked += [
                (int(v), int(s))
                for _, v, s in (ln.split() for ln in out.splitlines() if ln.startswith("ack "))
            ]
    finally:  # a failed check leaves no writer running nor a pipe open
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
            proc.communicate(timeout=60)
    repo = PostgresRepository(postgres_url)
    try:
        stored = [(v.version, v.seq) for v in repo.versions("m1")]
        numbers = [v for v, _ in stored]
        assert numbers == list(range(1, len(stored) + 1))  # no gap, no duplicate
        seqs = [s for _, s in stored]
        assert seqs == sorted(set(seqs))  # each state once, in the order of the map
        assert set(acked) <= set(stored)  # 0 acknowledged versions lost
        assert len(stored) - len(acked) <= 1  # at most the victim's commit it had no time to acknowledge
        assert repo.get_map("m1").current_version == len(stored)
        for version, _ in stored:
            assert repo.load_raster("m1", version) is not None  # whole (digest checked)
        assert scalar(repo, "SELECT count(*) FROM pg_stat_activity WHERE state = 'idle in transaction'") == 0
    finally:
        repo.close()


def test_a_write_is_durable_even_where_the_database_says_otherwise(
    postgres_url: str, postgres_server
) -> None:
    dbname = postgres_url.rsplit("/", 1)[1]
    with postgres_server.superuser() as conn:
        conn.execute(f"ALTER DATABASE {dbname} SET synchronous_commit = off")
    repo = PostgresRepository(postgres_url, pool_size=1)
    try:
        with repo._pool.connection() as conn:
            assert conn.execute("SHOW synchronous_commit").fetchone()[0] == "on"
    finally:
        repo.close()


@pytest.fixture
def own_server():
    """A server of this test's own, to crash and restart without disturbing the others."""
    from conftest import free_port
    from pg_support import PostgresServer, find_binaries

    binaries = find_binaries()
    if binaries is None:
        pytest.skip("no PostgreSQL binaries")
    server = PostgresServer(binaries, free_port())
    try:
        yield server.start()
    finally:
        server.stop()


def test_an_archive_carries_on_after_the_server_crashed_and_came_back(own_server) -> None:
    """Writes, reads, pins and the other archives' notices all reconnect by themselves."""
    from archive_support import wait_for
    from archive_writer import grid_at
    from himm.export.raster import raster_of
    from himm_services.archive.storage import NewVersion

    url = own_server.new_database()
    first, second = PostgresRepository(url, pool_size=2), PostgresRepository(url, pool_size=2)
    heard: list[tuple[str, list[int]]] = []
    first.watch_prunes(lambda m, vs: heard.append((m, vs)))
    try:
        for seq in (1, 2, 3):
            first.write_version(NewVersion("m1", "r1", "map", seq, seq, raster_of(grid_at(seq).dense())))
        with first.reading("m1", 1):
            pass  # the pin connection exists
        own_server.restart()  # immediate: like a crash, every session gone
        assert second.prune_versions("m1", [1]) == [1]
        record = first.write_version(NewVersion("m1", "r1", "map", 4, 4, raster_of(grid_at(4).dense())))
        assert record is not None and record.version == 4
        with first.reading("m1", 2):
            assert second.prune_versions("m1", [2]) == []  # the pin holds again
        assert first.writable_reason() is None and first.load_raster("m1", 4) is not None
        # the listener reconnects by itself; a prune after it is back is heard
        assert wait_for(lambda: first.notice_sessions >= 2 and first.listening, 60)
        assert second.prune_versions("m1", [2]) == [2]
        assert wait_for(lambda: ("m1", [2]) in heard, 60), heard
    finally:
        first.close()
        second.close()


def test_migration_2_turns_tile_rows_per_version_into_runs_and_loses_nothing(postgres_url: str) -> None:
    import numpy as np

    from himm.export.raster import raster_of
    from himm.mapping.grid import HistogramGrid
    from himm_services.archive.encoding import digest, hash_tiles

    old = PostgresRepository(postgres_url, migrations=MIGRATIONS[:1])  # tile rows per version
    grid = HistogramGrid()
    grid.apply_delta(np.random.default_rng(4).integers(-100, 100, (2000, 2)), [5] * 2000)
    rasters = []
    sql(old, "INSERT INTO maps VALUES ('m1', 'r1', 'm1', 'map', 0.1, 1, 2, 2, NULL)")
    for version in (1, 2):
        if version == 2:
            grid.apply_delta([(3, 3)], [15])
        raster = raster_of(grid.dense())
        rasters.append(raster)
        hashed = hash_tiles(raster)
        box = raster.box
        sql(
            old,
            "INSERT INTO versions VALUES (?, ?, 1, ?, 1, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            "m1",
            version,
            version,
            box.ix0,
            box.iy0,
            box.ix1,
            box.iy1,
            raster.known_count(),
            raster.occupied_count(),
            len(hashed.placed),
            digest(hashed.raw),
            hashed.content,
        )
        for key, data in hashed.compressed().items():
            sql(old, "INSERT INTO blobs VALUES (?, ?) ON CONFLICT DO NOTHING", key, data)
        for tx, ty, key in hashed.placed:
            sql(old, "INSERT INTO tiles VALUES (?, ?, ?, ?, ?)", "m1", version, tx, ty, key)
    old.close()
    repo = PostgresRepository(postgres_url)
    try:
        assert repo.schema_version == SCHEMA_VERSION
        for version, raster in zip((1, 2), rasters, strict=True):
            _, loaded = repo.load_raster("m1", version)
            assert np.array_equal(loaded.state, raster.state) and loaded.box == raster.box
        per_version = len(hash_tiles(rasters[1]).placed)
        assert scalar(repo, "SELECT count(*) FROM tiles WHERE until_version IS NULL") == per_version
        # the current version's cells again: nothing to write; one more cell: one more row
        from himm_services.archive.storage import NewVersion

        assert repo.write_version(NewVersion("m1", "r1", "map", 3, 3, rasters[1])) is None
        grid.apply_delta([(3, 4)], [9])
        record = repo.write_version(NewVersion("m1", "r1", "map", 3, 3, raster_of(grid.dense())))
        assert record is not None and record.version == 3
        assert scalar(repo, "SELECT count(*) FROM tiles WHERE first_version = 3") == 1
        assert repo.prune_versions("m1", [1, 2]) == [1, 2]
        assert np.array_equal(repo.load_raster("m1", 3)[1].state, raster_of(grid.dense()).state)
        assert scalar(repo, "SELECT count(*) FROM tiles") == per_version
    finally:
        repo.close()
