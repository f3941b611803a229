"""Durable storage of the archive's maps: the repository interface and its SQLite backend.

Model:

* a **robot** is a robot id the archive has seen (a delta, a snapshot or a liveliness
  token), with the wall-clock time of its last map update;
* a **map** is one robot's mapper session: the archive names it
  ``{robot_id}.{map_id}`` after the robot and the mapper's ``map_id``
  (``GridDelta.map_id``, which a mapper serving several robots shares between them);
  it has a frame, a cell size and versions;
* a **version** is an immutable snapshot of the map, numbered 1, 2, ... per map, with
  the delta ``seq`` it includes. It is stored as 64 x 64-cell tiles of states (0
  unknown, CV + 1 known: :class:`himm.export.raster.MapRaster`), zlib-compressed and
  shared between versions by content hash, and written in one transaction with its
  row, so a version is either wholly there or not at all. A version given as the tiles
  changed since the current one (:class:`VersionTiles` with a ``base``) writes only
  those: one tile row per changed tile (:mod:`.encoding`), whatever the map's size.

A version whose cells equal the map's current version is not written
(:meth:`~MapRepository.write_version` returns None): a parked robot's map does not grow
a version a minute. Retention deletes old versions (:meth:`~MapRepository.prune_versions`,
never the current one nor one being read, see :mod:`.pruning`) and gives their pages back
to the file system (``auto_vacuum=INCREMENTAL``, see :mod:`.schema`); a pruned version's
number is not reused.

Deleting a map removes its versions and leaves a tombstone: the archive does not
recreate a deleted map (a restarted mapper starts a new ``map_id``).

:class:`MapRepository` is the interface the service and the API use; the backend is
chosen by ``HIMM_DATABASE_URL`` (:mod:`.backends`): for a fleet that outgrows one
machine, :class:`~himm_services.archive.postgres.PostgresRepository` implements the same
methods on the same tables, shared by several archive processes.
:class:`SQLiteRepository` is the embedded default: one file, WAL journal,
``synchronous=FULL`` (a version is durable once :meth:`~MapRepository.write_version`
returns), one write connection behind a lock and one read connection per thread.

Tiles are stored once per content (a blob keyed by its hash), so the versions of a map
share every tile that did not change between them. Loads keep the decoded tiles in a
:class:`ByteLRU` keyed by that hash: reading a version mostly decodes only the tiles
that changed since a version read before (the hash names the content, so a cached tile
is never stale).
"""

from __future__ import annotations

import logging
import os
import sqlite3
import threading
import time
import zlib
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from himm.export.raster import TILE, MapRaster, split_tiles
from himm.mapping.grid import CellBounds
from himm_services.archive.cache import ByteLRU
from himm_services.archive.encoding import (
    DamagedVersion,
    NotIncremental,
    PreviousVersion,
    VersionPlan,
    decode_version,
    from_i64,
    plan_version,
    to_i64,
)
from himm_services.archive.schema import SCHEMA_VERSION, create_or_migrate, ensure_incremental_vacuum

__all__ = ["SCHEMA_VERSION", "MapRepository", "NotIncremental", "SQLiteRepository", "StorageError"]

log = logging.getLogger("himm.archive.storage")


class StorageError(RuntimeError):
    """The storage cannot do what was asked (I/O error, corrupt data)."""


class MapDeleted(StorageError):
    """The map was deleted; it is not archived again."""


class MapConflict(StorageError):
    """The map id already belongs to another robot or has another cell size."""


@dataclass(frozen=True)
class RobotRecord:
    robot_id: str
    first_seen_ns: int
    last_update_ns: int


@dataclass(frozen=True)
class MapRecord:
    map_id: str
    robot_id: str
    mapper_map_id: str  # the mapper's map_id (GridDelta.map_id)
    frame_id: str
    cell_size_m: float
    created_ns: int
    updated_ns: int
    current_version: int
    bounds: CellBounds  # of the current version


@dataclass(frozen=True)
class VersionRecord:
    map_id: str
    version: int
    created_ns: int
    seq: int
    stamp_ns: int
    bounds: CellBounds
    known_cells: int
    occupied_cells: int  # CV >= 12
    tiles: int
    digest: str


@dataclass(frozen=True)
class VersionTiles:
    """A version as 64 x 64-cell tiles of states (tile (tx, ty) holds cells
    ``tx * 64 .. tx * 64 + 63``, rows = y): with ``base`` None, every tile with a known cell
    and the version's cell box ``bounds``; with ``base``, only the tiles that changed since
    version ``base`` of the map (``bounds`` is then worked out from that version's)."""

    cell_size: float
    tiles: Sequence[tuple[int, int, np.ndarray]]
    bounds: CellBounds | None = None
    base: int | None = None


@dataclass(frozen=True)
class NewVersion:
    """What :meth:`MapRepository.write_version` stores: the map's state at ``seq``, as a
    raster or as tiles (exactly one of the two)."""

    map_id: str
    robot_id: str
    frame_id: str
    seq: int
    stamp_ns: int
    raster: MapRaster | None = None
    mapper_map_id: str | None = None  # the mapper's map_id; default: map_id
    tiles: VersionTiles | None = None

    @property
    def cell_size(self) -> float:
        """Side of a cell [m]."""
        if self.tiles is not None:
            return self.tiles.cell_size
        assert self.raster is not None, "a NewVersion needs a raster or tiles"
        return self.raster.cell_size

    def as_tiles(self) -> VersionTiles:
        """The version as :class:`VersionTiles`."""
        if self.tiles is not None:
            return self.tiles
        assert self.raster is not None, "a NewVersion needs a raster or tiles"
        raster = self.raster
        return VersionTiles(raster.cell_size, split_tiles(raster), raster.box)


class MapRepository(Protocol):
    """Storage of robots, maps and their immutable versions (thread-safe)."""

    def touch_robot(self, robot_id: str, update_ns: int | None = None) -> None:
        """Record a robot as seen; with ``update_ns``, its map was updated then."""

    def robots(self) -> list[RobotRecord]: ...

    def write_version(self, new: NewVersion, now_ns: int | None = None) -> VersionRecord | None:
        """Store the next version of ``new.map_id`` (creating the map) in one transaction;
        durable when it returns. None, and nothing written, when its cells equal the map's
        current version's. Raises MapDeleted, MapConflict, NotIncremental (tiles given as
        changes that cannot be written as such: give the whole map) or StorageError."""

    def maps(
        self,
        robot_id: str | None = None,
        since_ns: int | None = None,
        until_ns: int | None = None,
        limit: int = 100,
        offset: int = 0,
    ) -> tuple[list[MapRecord], int]:
        """Maps (newest update first) whose [created, updated] meets [since, until]; and the total."""

    def get_map(self, map_id: str) -> MapRecord | None: ...

    def is_deleted(self, map_id: str) -> bool: ...

    def versions(self, map_id: str) -> list[VersionRecord]: ...

    def get_version(self, map_id: str, version: int) -> VersionRecord | None: ...

    def load_raster(
        self, map_id: str, version: int, box: CellBounds | None = None
    ) -> tuple[VersionRecord, MapRaster] | None:
        """A version's cells (only the tiles meeting ``box`` read, the raster of ``box``);
        None if there is no such version. StorageError if corrupt."""

    def delete_map(self, map_id: str, now_ns: int | None = None) -> bool:
        """Delete every version of a map; False if there was no such (live) map."""

    def prune_versions(self, map_id: str, versions: Iterable[int]) -> list[int]:
        """Delete some versions of a map (not the current one, none being read) and reclaim
        their storage; the versions deleted (maybe fewer: a backend may delete in batches)."""

    def reading(self, map_id: str, version: int) -> AbstractContextManager[None]:
        """A context in which :meth:`prune_versions` leaves this version alone."""

    def watch_prunes(self, listener: Callable[[str, list[int]], None]) -> None:
        """Call ``listener(map_id, versions)`` after versions were pruned."""

    def check_writable(self) -> bool: ...

    def writable_reason(self) -> str | None:
        """None if writes work now; else why not (a full disk, the last write's error)."""

    def close(self) -> None: ...


# ---------------------------------------------------------------------- rows

MAP_COLUMNS = (
    "m.map_id, m.robot_id, m.mapper_map_id, m.frame_id, m.cell_size_m, m.created_ns, m.updated_ns, "
    "m.current_version, v.ix0, v.iy0, v.ix1, v.iy1"
)
MAP_FROM = "maps m JOIN versions v ON v.map_id = m.map_id AND v.version = m.current_version"
VERSION_COLUMNS = (
    "map_id, version, created_ns, seq, stamp_ns, ix0, iy0, ix1, iy1, "
    "known_cells, occupied_cells, tiles, digest"
)
_INSERT_VERSION = f"INSERT INTO versions ({VERSION_COLUMNS}, content) VALUES ({', '.join('?' * 14)})"
_TOUCH_ROBOT = (
    "INSERT INTO robots (robot_id, first_seen_ns, last_update_ns) VALUES (?, ?, ?) "
    "ON CONFLICT (robot_id) DO UPDATE SET last_update_ns = max(last_update_ns, excluded.last_update_ns)"
)


def map_record(row: tuple) -> MapRecord:
    return MapRecord(
        map_id=row[0],
        robot_id=row[1],
        mapper_map_id=row[2],
        frame_id=row[3],
        cell_size_m=float(row[4]),
        created_ns=int(row[5]),
        updated_ns=int(row[6]),
        current_version=int(row[7]),
        bounds=CellBounds(int(row[8]), int(row[9]), int(row[10]), int(row[11])),
    )


def version_record(row: tuple) -> VersionRecord:
    return VersionRecord(
        map_id=row[0],
        version=int(row[1]),
        created_ns=int(row[2]),
        seq=from_i64(int(row[3])),
        stamp_ns=int(row[4]),
        bounds=CellBounds(int(row[5]), int(row[6]), int(row[7]), int(row[8])),
        known_cells=int(row[9]),
        occupied_cells=int(row[10]),
        tiles=int(row[11]),
        digest=str(row[12]),
    )


def new_version_record(new: NewVersion, now_ns: int, plan: VersionPlan) -> VersionRecord:
    """The record of ``new`` as written at ``now_ns`` [ns since the epoch]; its number
    (0 here) is given in the write transaction."""
    return VersionRecord(
        map_id=new.map_id,
        version=0,
        created_ns=now_ns,
        seq=new.seq,
        stamp_ns=new.stamp_ns,
        bounds=plan.bounds,
        known_cells=plan.known_cells,
        occupied_cells=plan.occupied_cells,
        tiles=plan.tiles,
        digest=plan.digest,
    )


def previous_version(record: VersionRecord | None) -> PreviousVersion | None:
    """What :func:`~.encoding.plan_version` needs of a map's current version."""
    if record is None:
        return None
    return PreviousVersion(
        record.version, record.bounds, record.known_cells, record.occupied_cells, record.tiles, record.digest
    )


def tile_range(box: CellBounds) -> tuple[int, int, int, int]:
    """The inclusive tile range (tx0, ty0, tx1, ty1) meeting a non-empty cell box."""
    return box.ix0 // TILE, box.iy0 // TILE, (box.ix1 - 1) // TILE, (box.iy1 - 1) // TILE


def tiles_query(map_id: str, version: int, box: CellBounds | None) -> tuple[str, list[object]]:
    """The query of a version's tile rows (tx, ty, hash), those meeting ``box`` if given
    (an empty query for an empty box), with ``?`` placeholders, and its arguments."""
    args: list[object] = [map_id, version, version]
    if box is None:
        return TILES_OF_VERSION, args
    if box.width <= 0 or box.height <= 0:
        return "", []
    tx0, ty0, tx1, ty1 = tile_range(box)
    return TILES_OF_VERSION + TILES_IN_RANGE, [*args, tx0, tx1, ty0, ty1]


#: The rows of version ? (map, version, version) of a map: the runs that hold it.
TILES_OF_VERSION = (
    "SELECT tx, ty, blob_hash FROM tiles WHERE map_id = ? AND first_version <= ? "
    "AND (until_version IS NULL OR until_version > ?)"
)
#: ... and only those in a tile range (tx0, tx1, ty0, ty1).
TILES_IN_RANGE = " AND tx BETWEEN ? AND ? AND ty BETWEEN ? AND ?"
#: Rows no remaining version holds after versions were deleted (map, lowest and highest
#: deleted version): a run ending after the lowest and starting before the highest.
UNHELD_TILES = (
    "FROM tiles WHERE map_id = ? AND until_version IS NOT NULL AND until_version > ? AND first_version <= ? "
    "AND NOT EXISTS (SELECT 1 FROM versions v WHERE v.map_id = tiles.map_id "
    "AND v.version >= tiles.first_version AND v.version < tiles.until_version)"
)


def check_map(new: NewVersion, robot_id: str, cell_size: float, deleted_ns: int | None) -> None:
    """Raise MapDeleted or MapConflict if ``new`` cannot be the next version of this map."""
    if deleted_ns is not None:
        raise MapDeleted(f"map {new.map_id} was deleted")
    if robot_id != new.robot_id or cell_size != new.cell_size:
        raise MapConflict(
            f"map {new.map_id} belongs to robot {robot_id} with {cell_size} m cells, "
            f"not to {new.robot_id} with {new.cell_size} m cells"
        )


def plan_write(
    given: VersionTiles,
    previous: PreviousVersion | None,
    current_rows: Callable[[Iterable[tuple[int, int]] | None], dict[tuple[int, int], bytes]],
    blob_states: Callable[[set[bytes]], dict[bytes, bytes]],
) -> VersionPlan:
    """The rows of a new version, read from the backend through ``current_rows(keys)``
    (the current rows at ``keys``, or all of them for None) and ``blob_states(hashes)``.
    Raises NotIncremental if ``given`` are changes on another version than the current."""
    if given.base is None:
        if given.bounds is None:
            raise ValueError("a whole version's tiles need its bounds")
        return plan_version(given.tiles, current_rows(None), previous, bounds=given.bounds)
    if previous is None or previous.version != given.base:
        raise NotIncremental(
            f"changes on version {given.base}, but the current version is "
            f"{previous.version if previous is not None else 'none'}"
        )
    current = current_rows([(tx, ty) for tx, ty, _ in given.tiles])
    return plan_version(
        given.tiles, current, previous, bounds=None, old_states=blob_states(set(current.values()))
    )


def decode_loaded(
    record: VersionRecord,
    tile_rows: Iterable[tuple[int, int, bytes]],
    stored: Iterable[tuple[bytes, bytes]],
    cached: dict[bytes, bytes],
    cache: ByteLRU,
    cell_size: float,
    box: CellBounds | None,
) -> MapRaster:
    """The raster of a loaded version (of ``box`` if given: its rows are then a region's);
    StorageError if it is damaged."""
    try:
        return decode_version(
            tile_rows,
            stored,
            cached,
            cache,
            tiles=record.tiles,
            digest_value=record.digest,
            bounds=box if box is not None else record.bounds,
            cell_size=cell_size,
            whole=box is None,
        )
    except DamagedVersion as exc:
        raise StorageError(f"map {record.map_id} version {record.version}: {exc}") from exc


class SqlReads:
    """The reads both SQL backends answer with the same queries: a subclass gives
    ``_read()`` (a read-only connection whose ``execute(sql, params)`` has
    ``fetchone``/``fetchall``) and :attr:`PARAM`, its driver's placeholder; the queries
    are written with ``?``."""

    PARAM = "?"

    def _read(self) -> AbstractContextManager[Any]:
        raise NotImplementedError

    def _sql(self, text: str) -> str:
        return text if self.PARAM == "?" else text.replace("?", self.PARAM)

    def _one(self, text: str, params: Sequence[object]) -> Any:
        with self._read() as conn:
            return conn.execute(self._sql(text), params).fetchone()

    def _all(self, text: str, params: Sequence[object]) -> list[Any]:
        with self._read() as conn:
            return list(conn.execute(self._sql(text), params).fetchall())

    def maps(
        self,
        robot_id: str | None = None,
        since_ns: int | None = None,
        until_ns: int | None = None,
        limit: int = 100,
        offset: int = 0,
    ) -> tuple[list[MapRecord], int]:
        where = ["m.deleted_ns IS NULL"]
        args: list[object] = []
        for value, condition in (
            (robot_id, "m.robot_id = ?"),
            (since_ns, "m.updated_ns >= ?"),
            (until_ns, "m.created_ns <= ?"),
        ):
            if value is not None:
                where.append(condition)
                args.append(value)
        clause = " AND ".join(where)
        with self._read() as conn:  # one read: the count and the page agree
            total = conn.execute(self._sql(f"SELECT count(*) FROM maps m WHERE {clause}"), args).fetchone()
            rows = conn.execute(
                self._sql(
                    f"SELECT {MAP_COLUMNS} FROM {MAP_FROM} WHERE {clause} "
                    "ORDER BY m.updated_ns DESC, m.map_id LIMIT ? OFFSET ?"
                ),
                [*args, limit, offset],
            ).fetchall()
        return [map_record(r) for r in rows], int(total[0]) if total is not None else 0

    def get_map(self, map_id: str) -> MapRecord | None:
        row = self._one(
            f"SELECT {MAP_COLUMNS} FROM {MAP_FROM} WHERE m.map_id = ? AND m.deleted_ns IS NULL", (map_id,)
        )
        return map_record(row) if row is not None else None

    def is_deleted(self, map_id: str) -> bool:
        row = self._one("SELECT deleted_ns FROM maps WHERE map_id = ?", (map_id,))
        return row is not None and row[0] is not None

    def versions(self, map_id: str) -> list[VersionRecord]:
        rows = self._all(
            f"SELECT {VERSION_COLUMNS} FROM versions WHERE map_id = ? ORDER BY version", (map_id,)
        )
        return [version_record(r) for r in rows]

    def get_version(self, map_id: str, version: int) -> VersionRecord | None:
        row = self._one(
            f"SELECT {VERSION_COLUMNS} FROM versions WHERE map_id = ? AND version = ?", (map_id, version)
        )
        return version_record(row) if row is not None else None


class SQLiteRepository(SqlReads):
    """:class:`MapRepository` in one SQLite file (WAL, synchronous=FULL).

    Args:
        path: the database file (created with its directory if missing).
        busy_timeout_s: how long a statement waits for a lock held by another connection.
        tile_cache_mb: memory for decoded tiles shared by all loads [MiB]; 0 turns it off.
    """

    def __init__(self, path: Path | str, busy_timeout_s: float = 5.0, tile_cache_mb: float = 32.0) -> None:
        self.path = Path(path)
        self.last_write_error: str | None = None
        self.tile_cache = ByteLRU(int(tile_cache_mb * 1024 * 1024))
        self._busy_ms = int(busy_timeout_s * 1000)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = self._connect()
            self._writer.execute("PRAGMA journal_mode=WAL")
            with self._transaction(self._writer):
                found = create_or_migrate(self._writer)
            if found > SCHEMA_VERSION:
                raise StorageError(
                    f"{self.path}: database schema {found}, this archive needs {SCHEMA_VERSION} or older"
                )
            #: pages of deleted versions go back to the file system (schema.py)
            self.reclaims_space = ensure_incremental_vacuum(self._writer, self.path)
        except (sqlite3.Error, OSError) as exc:
            raise StorageError(f"cannot open the archive database {self.path}: {exc}") from exc
        self._write_lock = threading.Lock()
        self._pins: dict[tuple[str, int], int] = {}  # versions being read -> readers
        self._pins_lock = threading.Lock()
        self._prune_listeners: list[Callable[[str, list[int]], None]] = []
        self._local = threading.local()
        self._readers: list[sqlite3.Connection] = []
        self._readers_lock = threading.Lock()
        self._closed = False

    def __repr__(self) -> str:
        return f"SQLiteRepository({str(self.path)!r})"

    # ------------------------------------------------------------------ connections
    def _connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        conn.execute(f"PRAGMA busy_timeout={self._busy_ms}")
        conn.execute("PRAGMA synchronous=FULL")
        return conn

    def _reader(self) -> sqlite3.Connection:
        if self._closed:
            raise StorageError("the archive database is closed")
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._connect()
            conn.execute("PRAGMA query_only=ON")
            self._local.conn = conn
            with self._readers_lock:
                self._readers.append(conn)
        return conn

    @staticmethod
    @contextmanager
    def _transaction(conn: sqlite3.Connection, mode: str = "IMMEDIATE") -> Iterator[sqlite3.Connection]:
        conn.execute(f"BEGIN {mode}")
        try:
            yield conn
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        conn.execute("COMMIT")

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        if self._closed:
            raise StorageError("the archive database is closed")
        with self._write_lock:
            try:
                with self._transaction(self._writer) as conn:
                    yield conn
            except sqlite3.Error as exc:
                self.last_write_error = str(exc)
                raise StorageError(f"write to {self.path} failed: {exc}") from exc
            self.last_write_error = None

    @contextmanager
    def _read(self) -> Iterator[sqlite3.Connection]:
        conn = self._reader()
        try:
            with self._transaction(conn, "DEFERRED"):
                yield conn
        except sqlite3.Error as exc:
            raise StorageError(f"read from {self.path} failed: {exc}") from exc

    # ------------------------------------------------------------------ robots
    def touch_robot(self, robot_id: str, update_ns: int | None = None) -> None:
        now = time.time_ns()
        with self._write() as conn:
            conn.execute(
                _TOUCH_ROBOT,
                (robot_id, now, update_ns if update_ns is not None else 0),
            )

    def robots(self) -> list[RobotRecord]:
        with self._read() as conn:
            rows = conn.execute(
                "SELECT robot_id, first_seen_ns, last_update_ns FROM robots ORDER BY robot_id"
            ).fetchall()
        return [RobotRecord(r[0], int(r[1]), int(r[2])) for r in rows]

    # ------------------------------------------------------------------ versions
    def write_version(self, new: NewVersion, now_ns: int | None = None) -> VersionRecord | None:
        now = now_ns if now_ns is not None else time.time_ns()
        given = new.as_tiles()
        # Hashing and compressing a whole map takes a while: done against a read of the
        # current version, outside the write lock, and redone inside only if another
        # version was written meanwhile (versions are immutable: same number, same rows).
        with self._read() as reader:
            seen = self._map_state(reader, new)
            plan = self._plan(reader, new, given, seen)
            compressed = plan.compressed(plan.raw.keys() - self._stored(reader, list(plan.raw)))
        if plan.same_as(previous_version(seen)):
            return None
        with self._write() as conn:
            current = self._map_state(conn, new)
            if (current.version if current else None) != (seen.version if seen else None):
                plan = self._plan(conn, new, given, current)
                if plan.same_as(previous_version(current)):
                    return None
            version = 1 if current is None else current.version + 1
            record = replace(new_version_record(new, now, plan), version=version)
            self._store_blobs(conn, plan, compressed)
            self._save_map(conn, new, version, now)
            r, box = record, record.bounds
            conn.execute(
                _INSERT_VERSION,
                (r.map_id, version, now, to_i64(r.seq), r.stamp_ns, box.ix0, box.iy0, box.ix1, box.iy1)
                + (r.known_cells, r.occupied_cells, r.tiles, r.digest, plan.content),
            )
            conn.executemany(
                "UPDATE tiles SET until_version = ? "
                "WHERE map_id = ? AND ty = ? AND tx = ? AND until_version IS NULL",
                [(version, new.map_id, ty, tx) for tx, ty in plan.close],
            )
            conn.executemany(
                "INSERT INTO tiles (map_id, tx, ty, first_version, blob_hash) VALUES (?, ?, ?, ?, ?)",
                [(new.map_id, tx, ty, version, key) for tx, ty, key in plan.insert],
            )
            conn.execute(_TOUCH_ROBOT, (new.robot_id, now, now))
        return record

    def _map_state(self, conn: sqlite3.Connection, new: NewVersion) -> VersionRecord | None:
        """In the write transaction: the current version of ``new``'s map (None for a new
        map). Raises MapDeleted, or MapConflict if the map is another robot's or cell size's."""
        row = conn.execute(
            "SELECT robot_id, cell_size_m, current_version, deleted_ns FROM maps WHERE map_id = ?",
            (new.map_id,),
        ).fetchone()
        if row is None:
            return None
        check_map(new, row[0], float(row[1]), row[3])
        got = conn.execute(
            f"SELECT {VERSION_COLUMNS} FROM versions WHERE map_id = ? AND version = ?",
            (new.map_id, int(row[2])),
        ).fetchone()
        if got is None:
            raise StorageError(f"map {new.map_id}: its current version {row[2]} is missing")
        return version_record(got)

    @staticmethod
    def _save_map(conn: sqlite3.Connection, new: NewVersion, version: int, now: int) -> None:
        if version == 1:
            conn.execute(
                "INSERT INTO maps (map_id, robot_id, mapper_map_id, frame_id, cell_size_m, created_ns, "
                "updated_ns, current_version) VALUES (?, ?, ?, ?, ?, ?, ?, 1)",
                (
                    new.map_id,
                    new.robot_id,
                    new.mapper_map_id or new.map_id,
                    new.frame_id,
                    new.cell_size,
                    now,
                    now,
                ),
            )
        else:
            conn.execute(
                "UPDATE maps SET updated_ns = ?, current_version = ? WHERE map_id = ?",
                (now, version, new.map_id),
            )

    @staticmethod
    def _current_rows(
        conn: sqlite3.Connection, map_id: str, keys: Iterable[tuple[int, int]] | None
    ) -> dict[tuple[int, int], bytes]:
        """The map's current tile rows, (tx, ty) -> hash: all, or those at ``keys``."""
        if keys is None:
            rows = conn.execute(
                "SELECT tx, ty, blob_hash FROM tiles WHERE map_id = ? AND until_version IS NULL", (map_id,)
            ).fetchall()
        else:
            rows = []
            for tx, ty in keys:
                rows += conn.execute(
                    "SELECT tx, ty, blob_hash FROM tiles WHERE map_id = ? AND ty = ? AND tx = ? "
                    "AND until_version IS NULL",
                    (map_id, ty, tx),
                ).fetchall()
        return {(int(r[0]), int(r[1])): bytes(r[2]) for r in rows}

    def _blob_states(self, conn: sqlite3.Connection, hashes: set[bytes]) -> dict[bytes, bytes]:
        """The decoded states of these blobs (from the tile cache where it has them)."""
        out = {h: raw for h in hashes if (raw := self.tile_cache.get(h))}
        missing = list(hashes - out.keys())
        for i in range(0, len(missing), 500):
            chunk = missing[i : i + 500]
            for h, data in conn.execute(
                f"SELECT hash, data FROM blobs WHERE hash IN ({','.join('?' * len(chunk))})", chunk
            ).fetchall():
                out[bytes(h)] = zlib.decompress(data)
        return out

    def _plan(
        self, conn: sqlite3.Connection, new: NewVersion, given: VersionTiles, current: VersionRecord | None
    ) -> VersionPlan:
        return plan_write(
            given,
            previous_version(current),
            lambda keys: self._current_rows(conn, new.map_id, keys),
            lambda hashes: self._blob_states(conn, hashes),
        )

    @staticmethod
    def _stored(conn: sqlite3.Connection, keys: list[bytes]) -> set[bytes]:
        """Which of these blobs are stored."""
        present: set[bytes] = set()
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            present.update(
                bytes(r[0])
                for r in conn.execute(
                    f"SELECT hash FROM blobs WHERE hash IN ({','.join('?' * len(chunk))})", chunk
                ).fetchall()
            )
        return present

    def _store_blobs(
        self, conn: sqlite3.Connection, plan: VersionPlan, compressed: dict[bytes, bytes]
    ) -> None:
        """Store the plan's new blobs that are not stored yet (``compressed`` has most of
        them compressed already; the others are compressed now)."""
        stored = self._stored(conn, list(plan.raw))
        missing = [k for k in plan.raw if k not in stored]
        late = plan.compressed(k for k in missing if k not in compressed)
        conn.executemany(
            "INSERT OR IGNORE INTO blobs (hash, data) VALUES (?, ?)",
            [(k, compressed[k] if k in compressed else late[k]) for k in missing],
        )

    # ------------------------------------------------------------------ reads (and SqlReads)
    def load_raster(
        self, map_id: str, version: int, box: CellBounds | None = None
    ) -> tuple[VersionRecord, MapRaster] | None:
        with self._read() as conn:
            row = conn.execute(
                f"SELECT {VERSION_COLUMNS}, (SELECT cell_size_m FROM maps WHERE map_id = ?) "
                "FROM versions WHERE map_id = ? AND version = ?",
                (map_id, map_id, version),
            ).fetchone()
            if row is None:
                return None
            query, args = tiles_query(map_id, version, box)
            tile_rows = conn.execute(query, args).fetchall() if query else []
            decoded = {h: raw for h in {bytes(r[2]) for r in tile_rows} if (raw := self.tile_cache.get(h))}
            missing = list({bytes(r[2]) for r in tile_rows} - decoded.keys())
            stored = []
            for i in range(0, len(missing), 500):  # SQLite's default limit on bound parameters
                chunk = missing[i : i + 500]
                stored += conn.execute(
                    f"SELECT hash, data FROM blobs WHERE hash IN ({','.join('?' * len(chunk))})", chunk
                ).fetchall()
        record = version_record(row[:13])
        return record, decode_loaded(record, tile_rows, stored, decoded, self.tile_cache, float(row[13]), box)

    # ------------------------------------------------------------------ deletes
    def delete_map(self, map_id: str, now_ns: int | None = None) -> bool:
        now = now_ns if now_ns is not None else time.time_ns()
        with self._write() as conn:
            row = conn.execute("SELECT deleted_ns FROM maps WHERE map_id = ?", (map_id,)).fetchone()
            if row is None or row[0] is not None:
                return False
            hashes = [
                r[0] for r in conn.execute("SELECT DISTINCT blob_hash FROM tiles WHERE map_id = ?", (map_id,))
            ]
            conn.execute("DELETE FROM tiles WHERE map_id = ?", (map_id,))
            conn.execute("DELETE FROM versions WHERE map_id = ?", (map_id,))
            conn.execute("UPDATE maps SET deleted_ns = ? WHERE map_id = ?", (now, map_id))
            conn.executemany(
                "DELETE FROM blobs WHERE hash = ? AND NOT EXISTS (SELECT 1 FROM tiles WHERE blob_hash = ?)",
                [(h, h) for h in hashes],
            )
        return True

    # ------------------------------------------------------------------ retention
    #: Most versions :meth:`prune_versions` deletes in one transaction (a prune of a long
    #: history goes in steps, so neither the writer nor the readers wait long).
    PRUNE_BATCH = 256

    @contextmanager
    def reading(self, map_id: str, version: int) -> Iterator[None]:
        """While this is open, :meth:`prune_versions` leaves ``version`` of ``map_id`` alone."""
        key = (map_id, version)
        with self._pins_lock:
            self._pins[key] = self._pins.get(key, 0) + 1
        try:
            yield
        finally:
            with self._pins_lock:
                left = self._pins.pop(key) - 1
                if left:
                    self._pins[key] = left

    def watch_prunes(self, listener: Callable[[str, list[int]], None]) -> None:
        """Call ``listener(map_id, versions)`` after versions were pruned (in the pruning thread)."""
        self._prune_listeners.append(listener)

    def prune_versions(self, map_id: str, versions: Iterable[int]) -> list[int]:
        """Delete these versions of a map (at most :data:`PRUNE_BATCH`), never its current
        version nor one being read (:meth:`reading`), then reclaim their pages; the
        versions deleted."""
        wanted = sorted(set(versions))
        with self._pins_lock:  # held through the delete: a reader pins before or after it
            candidates = [v for v in wanted if (map_id, v) not in self._pins][: self.PRUNE_BATCH]
            if not candidates:
                return []
            with self._write() as conn:
                gone = self._delete_versions(conn, map_id, candidates)
        if gone:
            self._reclaim()
            for listener in self._prune_listeners:
                listener(map_id, gone)
        return gone

    @staticmethod
    def _delete_versions(conn: sqlite3.Connection, map_id: str, candidates: list[int]) -> list[int]:
        row = conn.execute(
            "SELECT current_version FROM maps WHERE map_id = ? AND deleted_ns IS NULL", (map_id,)
        ).fetchone()
        if row is None:
            return []
        marks = ",".join("?" * len(candidates))
        present = conn.execute(
            f"SELECT version FROM versions WHERE map_id = ? AND version IN ({marks})", (map_id, *candidates)
        ).fetchall()
        gone = sorted(int(r[0]) for r in present if int(r[0]) != int(row[0]))
        if not gone:
            return []
        marks = ",".join("?" * len(gone))
        conn.execute(f"DELETE FROM versions WHERE map_id = ? AND version IN ({marks})", (map_id, *gone))
        # the rows only the deleted versions held (runs meeting [min(gone), max(gone)])
        held = (map_id, gone[0], gone[-1])
        hashes = list({r[0] for r in conn.execute(f"SELECT blob_hash {UNHELD_TILES}", held)})
        conn.execute(f"DELETE {UNHELD_TILES}", held)
        conn.executemany(
            "DELETE FROM blobs WHERE hash = ? AND NOT EXISTS (SELECT 1 FROM tiles WHERE blob_hash = ?)",
            [(h, h) for h in hashes],
        )
        return gone

    def _reclaim(self) -> None:
        """Give the free pages back to the file system (incremental vacuum), and let the WAL
        carry that into the database file (a passive checkpoint: readers are not waited for)."""
        with self._write_lock:
            try:
                # executescript steps the pragma to its end (execute frees a single page)
                self._writer.executescript("PRAGMA incremental_vacuum;")
                self._writer.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
            except sqlite3.Error as exc:  # the rows are gone either way; the pages are reused
                log.warning("%s: incremental vacuum failed: %s", self.path, exc)

    def page_counts(self) -> tuple[int, int]:
        """(pages, free pages) of the database file."""
        with self._write_lock:
            pages = self._writer.execute("PRAGMA page_count").fetchone()[0]
            free = self._writer.execute("PRAGMA freelist_count").fetchone()[0]
        return int(pages), int(free)

    # ------------------------------------------------------------------ health
    #: Bytes the health probe writes next to the database: a disk with less room than
    #: this cannot take a map version either.
    PROBE_BYTES = 64 * 1024

    def check_writable(self) -> bool:
        return self.writable_reason() is None

    def writable_reason(self) -> str | None:
        """None if writes work now; else why not.

        Writes a real probe (``PROBE_BYTES`` next to the database, synced, removed) so a
        full disk shows even when no version is being written; after a failed write,
        a small real write must succeed before the archive says writable again (then
        the error is cleared: writes resume by themselves when space returns).
        """
        if self._closed:
            return "the archive database is closed"
        probe = self.path.parent / ".himm-healthz"
        try:
            fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
            try:
                os.write(fd, bytes(self.PROBE_BYTES))
                os.fsync(fd)
            finally:
                os.close(fd)
                probe.unlink(missing_ok=True)
        except OSError as exc:
            return f"cannot write next to the database ({exc.strerror})"
        if self.last_write_error is not None:
            try:
                with self._write() as conn:
                    conn.execute(
                        "CREATE TABLE IF NOT EXISTS health (id INTEGER PRIMARY KEY, stamp_ns INTEGER)"
                    )
                    conn.execute("INSERT OR REPLACE INTO health VALUES (1, ?)", (time.time_ns(),))
            except StorageError:
                return f"the last write failed: {self.last_write_error}"
        if not self._write_lock.acquire(timeout=2.0):
            return "the database is busy"
        try:
            self._writer.execute("BEGIN IMMEDIATE")
            self._writer.execute("ROLLBACK")
        except sqlite3.Error as exc:
            return f"cannot start a write: {exc}"
        finally:
            self._write_lock.release()
        return None

    def integrity_check(self) -> str:
        """``PRAGMA integrity_check``: "ok" or the problems found."""
        with self._write_lock:
            rows = self._writer.execute("PRAGMA integrity_check").fetchall()
        return "\n".join(str(r[0]) for r in rows)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with self._write_lock:
            self._writer.close()
        with self._readers_lock:
            for conn in self._readers:
                try:
                    conn.close()
                except sqlite3.Error:
                    pass
            self._readers.clear()
