"""The archive database's schema and its migrations (SQLite).

Schema 3 (this archive) stores a tile row once for the run of versions that hold it:
``tiles (map_id, tx, ty, first_version, until_version, blob_hash)`` places the blob at
(tx, ty) in versions ``first_version <= v < until_version`` (``until_version`` NULL: up
to the current one), so a version that changes one tile writes one row and ends one
instead of copying a row per tile of the map. The migration from schema 2 turns every
row of version v into the run ``[v, v + 1)``, or ``[v, NULL)`` for a map's current version.

Schema 2 differs from schema 1 in two ways:

* ``versions.content``: a 16-byte hash of a version's content (its bounds and the
  hashes of its tiles, see :func:`content_key`), so a version equal to the map's
  current one is not written again; the migration computes it for every stored
  version from the tile rows (no tile is decoded);
* ``auto_vacuum=INCREMENTAL``, so the pages of pruned versions go back to the file
  system (``PRAGMA incremental_vacuum``). A database made without it needs a one-time
  ``VACUUM`` to switch (it rewrites the file, so it needs free space about the size of
  the database); :func:`ensure_incremental_vacuum` does it at every open until it has
  succeeded once, and an archive that cannot do it still works (deleted pages are then
  reused inside the file, not returned).
"""

from __future__ import annotations

import hashlib
import logging
import sqlite3
from collections.abc import Iterable

from himm.mapping.grid import CellBounds

log = logging.getLogger("himm.archive.storage")

SCHEMA_VERSION = 3

SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS robots (
    robot_id TEXT PRIMARY KEY,
    first_seen_ns INTEGER NOT NULL,
    last_update_ns INTEGER NOT NULL
);
CREATE TABLE IF NOT EXISTS maps (
    map_id TEXT PRIMARY KEY,
    robot_id TEXT NOT NULL,
    mapper_map_id TEXT NOT NULL,
    frame_id TEXT NOT NULL,
    cell_size_m REAL NOT NULL,
    created_ns INTEGER NOT NULL,
    updated_ns INTEGER NOT NULL,
    current_version INTEGER NOT NULL,
    deleted_ns INTEGER
);
CREATE INDEX IF NOT EXISTS maps_by_robot ON maps (robot_id, updated_ns);
CREATE INDEX IF NOT EXISTS maps_by_update ON maps (updated_ns);
CREATE TABLE IF NOT EXISTS versions (
    map_id TEXT NOT NULL,
    version INTEGER NOT NULL,
    created_ns INTEGER NOT NULL,
    seq INTEGER NOT NULL,
    stamp_ns INTEGER NOT NULL,
    ix0 INTEGER NOT NULL,
    iy0 INTEGER NOT NULL,
    ix1 INTEGER NOT NULL,
    iy1 INTEGER NOT NULL,
    known_cells INTEGER NOT NULL,
    occupied_cells INTEGER NOT NULL,
    tiles INTEGER NOT NULL,
    digest TEXT NOT NULL,
    content BLOB,
    PRIMARY KEY (map_id, version)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS tiles (
    map_id TEXT NOT NULL,
    tx INTEGER NOT NULL,
    ty INTEGER NOT NULL,
    first_version INTEGER NOT NULL,
    until_version INTEGER,
    blob_hash BLOB NOT NULL,
    PRIMARY KEY (map_id, ty, tx, first_version)
) WITHOUT ROWID;
CREATE INDEX IF NOT EXISTS tiles_by_blob ON tiles (blob_hash);
CREATE TABLE IF NOT EXISTS blobs (
    hash BLOB PRIMARY KEY,
    data BLOB NOT NULL
) WITHOUT ROWID;
"""

#: PRAGMA auto_vacuum value of INCREMENTAL.
AUTO_VACUUM_INCREMENTAL = 2


def content_key(box: CellBounds, tiles: Iterable[tuple[int, int, bytes]]) -> bytes:
    """A version's content as 16 bytes: BLAKE2b of its cell box and its ``(tx, ty,
    tile hash)`` in (ty, tx) order. Equal keys mean equal cells (the tile hashes are
    BLAKE2b of the tiles' states); it costs no more than the tile hashes it is made of."""
    h = hashlib.blake2b(digest_size=16)
    h.update(f"{box.ix0},{box.iy0},{box.ix1},{box.iy1};".encode("ascii"))
    for tx, ty, tile_hash in sorted(tiles, key=lambda t: (t[1], t[0])):
        h.update(f"{tx},{ty}:".encode("ascii"))
        h.update(tile_hash)
    return h.digest()


def ensure_incremental_vacuum(conn: sqlite3.Connection, path: object) -> bool:
    """Switch the database to ``auto_vacuum=INCREMENTAL`` (a new, empty one at once; an
    existing one with a ``VACUUM``); True if it is. Never inside a transaction."""
    if conn.execute("PRAGMA auto_vacuum").fetchone()[0] == AUTO_VACUUM_INCREMENTAL:
        return True
    try:
        conn.execute("PRAGMA auto_vacuum=INCREMENTAL")
        conn.execute("VACUUM")
    except sqlite3.Error as exc:
        log.warning("%s: cannot switch to incremental vacuum (%s); pruned pages stay in the file", path, exc)
        return False
    return bool(conn.execute("PRAGMA auto_vacuum").fetchone()[0] == AUTO_VACUUM_INCREMENTAL)


def create_or_migrate(conn: sqlite3.Connection) -> int:
    """Create the tables of a new database, or migrate an older one, in the caller's
    transaction; the schema version the database had (``SCHEMA_VERSION`` if new)."""
    found = conn.execute("SELECT name FROM sqlite_master WHERE type='table' AND name='meta'").fetchone()
    row = conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone() if found else None
    before = int(row[0]) if row is not None else SCHEMA_VERSION
    if before == 1:
        _migrate_1_to_2(conn)
    if before in (1, 2):
        _migrate_2_to_3(conn)
    if before <= SCHEMA_VERSION:
        for statement in SCHEMA.split(";"):
            if statement.strip():
                conn.execute(statement)
        conn.execute(
            "INSERT OR REPLACE INTO meta (key, value) VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
        )
    return before


def _migrate_1_to_2(conn: sqlite3.Connection) -> None:
    """Add ``versions.content`` and fill it in from the tile rows."""
    conn.execute("ALTER TABLE versions ADD COLUMN content BLOB")
    versions = conn.execute("SELECT map_id, version, ix0, iy0, ix1, iy1 FROM versions").fetchall()
    for map_id, version, *box in versions:
        tiles = conn.execute(
            "SELECT tx, ty, blob_hash FROM tiles WHERE map_id = ? AND version = ?", (map_id, version)
        ).fetchall()
        key = content_key(CellBounds(*box), ((int(tx), int(ty), bytes(h)) for tx, ty, h in tiles))
        conn.execute(
            "UPDATE versions SET content = ? WHERE map_id = ? AND version = ?", (key, map_id, version)
        )
    log.info("archive database migrated from schema 1 to 2 (%d versions hashed)", len(versions))


def _migrate_2_to_3(conn: sqlite3.Connection) -> None:
    """Tile rows per run of versions: version v's rows become ``[v, v + 1)``, the current
    version's ``[v, NULL)``."""
    conn.execute("ALTER TABLE tiles RENAME TO tiles_2")
    conn.execute("DROP INDEX IF EXISTS tiles_by_blob")
    for statement in SCHEMA.split(";"):
        if "TABLE IF NOT EXISTS tiles " in statement:
            conn.execute(statement)
    moved = conn.execute(
        "INSERT INTO tiles (map_id, tx, ty, first_version, until_version, blob_hash) "
        "SELECT t.map_id, t.tx, t.ty, t.version, "
        "CASE WHEN t.version = m.current_version THEN NULL ELSE t.version + 1 END, t.blob_hash "
        "FROM tiles_2 t JOIN maps m ON m.map_id = t.map_id"
    ).rowcount
    conn.execute("DROP TABLE tiles_2")
    log.info("archive database migrated from schema 2 to 3 (%d tile rows)", moved)
