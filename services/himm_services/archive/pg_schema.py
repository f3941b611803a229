"""The PostgreSQL archive's schema, its versioned migrations, and the advisory locks its processes share.

The tables are SQLite's (:mod:`.schema`, schema 3) in PostgreSQL's types: ``bigint``
nanoseconds and seq (a uint64 as two's complement, as in SQLite), ``bytea`` hashes and
blobs, and foreign keys SQLite does without: a tile row cannot name a blob that is not
there, so a bug or a race in the archive fails a write instead of losing a tile (a tile
row holds a run of versions since migration 2, and may outlive the version that began it).

**Migrations** are numbered; ``schema_version`` holds one row per migration applied
(its number, what it did, when). :func:`migrate` applies the missing ones in order,
in one transaction (PostgreSQL's DDL is transactional: a migration that fails leaves
the schema as it was) under an advisory lock, so archive processes that start
together migrate once. A database migrated by a newer archive (a number this one does
not know) is refused, as SQLite's is.

**Advisory locks** (64-bit keys from :func:`advisory_key`, the same in every process):

* ``map:{map_id}`` (transaction): held by a write, a prune and a delete of that map,
  so its versions are numbered one after another by one writer at a time;
* ``blobs`` (transaction): shared by every write, exclusive while orphaned blobs are
  deleted, so a blob is never deleted while a write that reuses it is under way;
* ``pin:{map_id}:{version}`` (session, shared): held while a request reads that
  version (in any process); a prune skips versions whose lock it cannot take;
* ``schema`` (transaction): held while migrating.
"""

from __future__ import annotations

import hashlib
import logging
import time
from dataclasses import dataclass

import psycopg

log = logging.getLogger("himm.archive.storage")


@dataclass(frozen=True)
class Migration:
    """One step of the schema: its number, what it does, its statements (run in order)."""

    version: int
    description: str
    statements: tuple[str, ...]


MIGRATIONS: tuple[Migration, ...] = (
    Migration(
        1,
        "robots, maps, versions, tiles and blobs (SQLite schema 2 in PostgreSQL)",
        (
            """CREATE TABLE robots (
                robot_id text PRIMARY KEY,
                first_seen_ns bigint NOT NULL,
                last_update_ns bigint NOT NULL
            )""",
            """CREATE TABLE maps (
                map_id text PRIMARY KEY,
                robot_id text NOT NULL,
                mapper_map_id text NOT NULL,
                frame_id text NOT NULL,
                cell_size_m double precision NOT NULL,
                created_ns bigint NOT NULL,
                updated_ns bigint NOT NULL,
                current_version integer NOT NULL,
                deleted_ns bigint
            )""",
            "CREATE INDEX maps_by_robot ON maps (robot_id, updated_ns)",
            "CREATE INDEX maps_by_update ON maps (updated_ns)",
            """CREATE TABLE versions (
                map_id text NOT NULL REFERENCES maps (map_id),
                version integer NOT NULL,
                created_ns bigint NOT NULL,
                seq bigint NOT NULL,
                stamp_ns bigint NOT NULL,
                ix0 integer NOT NULL,
                iy0 integer NOT NULL,
                ix1 integer NOT NULL,
                iy1 integer NOT NULL,
                known_cells bigint NOT NULL,
                occupied_cells bigint NOT NULL,
                tiles integer NOT NULL,
                digest text NOT NULL,
                content bytea NOT NULL,
                PRIMARY KEY (map_id, version)
            )""",
            """CREATE TABLE blobs (
                hash bytea PRIMARY KEY,
                data bytea NOT NULL
            )""",
            # already zlib-compressed: TOAST would only try to compress them again
            "ALTER TABLE blobs ALTER COLUMN data SET STORAGE EXTERNAL",
            """CREATE TABLE tiles (
                map_id text NOT NULL,
                version integer NOT NULL,
                tx integer NOT NULL,
                ty integer NOT NULL,
                blob_hash bytea NOT NULL REFERENCES blobs (hash),
                PRIMARY KEY (map_id, version, ty, tx),
                FOREIGN KEY (map_id, version) REFERENCES versions (map_id, version)
            )""",
            "CREATE INDEX tiles_by_blob ON tiles (blob_hash)",
            """CREATE TABLE health (
                id integer PRIMARY KEY,
                stamp_ns bigint NOT NULL
            )""",
        ),
    ),
    Migration(
        2,
        "a tile row per run of versions (first_version, until_version): SQLite schema 3",
        (
            # a run outlives the version that began it (a pruned version): no key to it
            "ALTER TABLE tiles DROP CONSTRAINT tiles_map_id_version_fkey",
            "ALTER TABLE tiles DROP CONSTRAINT tiles_pkey",
            "ALTER TABLE tiles RENAME COLUMN version TO first_version",
            "ALTER TABLE tiles ADD COLUMN until_version integer",
            "UPDATE tiles t SET until_version = t.first_version + 1 FROM maps m "
            "WHERE m.map_id = t.map_id AND t.first_version <> m.current_version",
            "ALTER TABLE tiles ADD PRIMARY KEY (map_id, ty, tx, first_version)",
        ),
    ),
)

#: The schema this archive writes: the last migration's number.
SCHEMA_VERSION = MIGRATIONS[-1].version


class SchemaTooNew(RuntimeError):
    """The database was migrated by a newer archive."""

    def __init__(self, found: int, known: int) -> None:
        super().__init__(f"database schema {found}, this archive needs {known} or older")
        self.found = found


def advisory_key(*parts: object) -> int:
    """A 64-bit advisory lock key (signed, as PostgreSQL takes it) for ``parts``, e.g.
    ``("map", map_id)``; every process computes the same key."""
    name = "himm.archive:" + ":".join(str(p) for p in parts)
    return int.from_bytes(hashlib.blake2b(name.encode(), digest_size=8).digest(), "big", signed=True)


def migrate(conn: psycopg.Connection, migrations: tuple[Migration, ...] = MIGRATIONS) -> tuple[int, int]:
    """Apply the migrations ``conn``'s database lacks, in one transaction; (the schema
    version found, the schema version now). Raises SchemaTooNew, psycopg.Error."""
    known = migrations[-1].version
    with conn.transaction():
        conn.execute("SELECT pg_advisory_xact_lock(%s)", (advisory_key("schema"),))
        conn.execute(
            "CREATE TABLE IF NOT EXISTS schema_version ("
            "version integer PRIMARY KEY, description text NOT NULL, applied_ns bigint NOT NULL)"
        )
        row = conn.execute("SELECT coalesce(max(version), 0) FROM schema_version").fetchone()
        found = int(row[0]) if row is not None else 0
        if found > known:
            raise SchemaTooNew(found, known)
        for step in migrations:
            if step.version <= found:
                continue
            for statement in step.statements:
                conn.execute(statement)
            conn.execute(
                "INSERT INTO schema_version (version, description, applied_ns) VALUES (%s, %s, %s)",
                (step.version, step.description, time.time_ns()),
            )
            log.info("archive database migrated to schema %d: %s", step.version, step.description)
    return found, max(found, known)
