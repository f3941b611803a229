"""The archive's PostgreSQL backend: :class:`PostgresRepository`, shared by several archive processes.

Chosen by ``HIMM_DATABASE_URL=postgresql://USER:PASSWORD@HOST:PORT/DB`` (see
:mod:`.backends`). The same model and semantics as SQLite (:mod:`.storage`): immutable
versions numbered 1, 2, ... per map, tiles stored once per content and shared between
versions and maps, a version equal to the current one not written, tombstones for
deleted maps, retention pruning that never deletes the current version nor one being
read. The schema and its migrations are in :mod:`.pg_schema`.

**Several processes, one database.** Every archive process serves reads (each read is
one ``REPEATABLE READ, READ ONLY`` transaction: a version and its tiles are read as of
one instant, whatever is pruned meanwhile). Writes of a map are serialized by an
advisory lock per map (``pg_advisory_xact_lock``) and checked by the primary key
``(map_id, version)``: each version number is given once, in order, and a version is
written only if its ``seq`` is newer than the current version's, so two archives fed
the same deltas do not write a map's state twice (the second finds its content or an
older seq: nothing written, as for a parked robot). A version is durable when
:meth:`~PostgresRepository.write_version` returns: its sessions set
``synchronous_commit = on`` (a database whose default is off does not weaken it). A process killed
mid-write leaves an open transaction that the server rolls back when the connection
drops: the others see nothing of it and carry on.

**Space.** Pruned versions' rows are deleted; PostgreSQL's autovacuum makes their space
reusable by later versions in the same tables (the file does not shrink, unlike SQLite's
incremental vacuum; ``VACUUM FULL`` would, with an exclusive lock: not the archive's job,
an operator's). The repository never runs VACUUM.

A version being read is pinned by a shared session advisory lock, held on one
connection of its own per process (see :mod:`.pg_schema`), so a prune in any process
leaves it alone. Prune listeners (:meth:`~PostgresRepository.watch_prunes`) hear of the
prunes and deletes of every process: each one is announced on the channel
``himm_archive`` (``pg_notify``, delivered at its commit) and a thread of each process
that has listeners listens (``LISTEN``) to it, so no process's API keeps serving a version
another one pruned, or a map another one deleted, from its caches. (A notice sent
while that thread was reconnecting is missed: the cache then forgets those versions
only as it evicts them.)
"""

from __future__ import annotations

import json
import logging
import threading
import time
import uuid
import zlib
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import replace

import psycopg
from psycopg_pool import ConnectionPool

from himm.export.raster import MapRaster
from himm.mapping.grid import CellBounds
from himm_services.archive.backends import redact_url
from himm_services.archive.cache import ByteLRU
from himm_services.archive.encoding import VersionPlan, to_i64
from himm_services.archive.pg_schema import MIGRATIONS, Migration, SchemaTooNew, advisory_key, migrate
from himm_services.archive.storage import (
    UNHELD_TILES,
    VERSION_COLUMNS,
    NewVersion,
    RobotRecord,
    SqlReads,
    StorageError,
    VersionRecord,
    check_map,
    decode_loaded,
    new_version_record,
    plan_write,
    previous_version,
    tiles_query,
    version_record,
)

__all__ = ["PostgresRepository"]

log = logging.getLogger("himm.archive.storage")

_BLOBS_LOCK = advisory_key("blobs")
_INSERT_VERSION = f"INSERT INTO versions ({VERSION_COLUMNS}, content) VALUES ({', '.join(['%s'] * 14)})"
_TOUCH_ROBOT = (
    "INSERT INTO robots (robot_id, first_seen_ns, last_update_ns) VALUES (%s, %s, %s) "
    "ON CONFLICT (robot_id) DO UPDATE SET "
    "last_update_ns = greatest(robots.last_update_ns, excluded.last_update_ns)"
)
_DELETE_ORPHANS = (
    "DELETE FROM blobs b WHERE b.hash = ANY(%s) "
    "AND NOT EXISTS (SELECT 1 FROM tiles t WHERE t.blob_hash = b.hash)"
)


#: The channel of prune and delete notices between archive processes.
CHANNEL = "himm_archive"


def _map_lock(map_id: str) -> int:
    return advisory_key("map", map_id)


def _pin_lock(map_id: str, version: int) -> int:
    return advisory_key("pin", map_id, version)


class PostgresRepository(SqlReads):
    """:class:`~himm_services.archive.storage.MapRepository` in a PostgreSQL database.

    Args:
        url: ``postgresql://USER:PASSWORD@HOST:PORT/DB`` (any libpq connection string);
            a secret: only :attr:`shown` (its password replaced) is logged.
        pool_size: most connections this process opens (reads and writes share them).
        connect_timeout_s: how long opening waits for the server [s].
        pool_timeout_s: how long a read or write waits for a free connection [s].
        tile_cache_mb: memory for decoded tiles shared by all loads [MiB]; 0 turns it off.
        migrations: the schema steps (tests add their own).
    """

    #: psycopg's placeholder (:class:`SqlReads`' queries are written with ``?``).
    PARAM = "%s"
    #: Most versions :meth:`prune_versions` deletes in one transaction.
    PRUNE_BATCH = 256

    def __init__(
        self,
        url: str,
        *,
        pool_size: int = 8,
        connect_timeout_s: float = 30.0,
        pool_timeout_s: float = 10.0,
        tile_cache_mb: float = 32.0,
        migrations: tuple[Migration, ...] = MIGRATIONS,
    ) -> None:
        self._url = url
        self.shown = redact_url(url)
        self.last_write_error: str | None = None
        self.tile_cache = ByteLRU(int(tile_cache_mb * 1024 * 1024))
        self._connect_timeout_s = connect_timeout_s
        try:
            with self._connect() as conn:
                before, self.schema_version = migrate(conn, migrations)
        except SchemaTooNew as exc:
            raise StorageError(f"{self.shown}: {exc}") from exc
        except psycopg.Error as exc:
            raise StorageError(f"cannot open the archive database {self.shown}: {self._why(exc)}") from exc
        if before != self.schema_version:
            log.info("%s: schema %d -> %d", self.shown, before, self.schema_version)
        self._pool = ConnectionPool(
            url,
            min_size=1,
            max_size=max(1, pool_size),
            kwargs={"autocommit": True, "application_name": "himm-archive"},
            check=ConnectionPool.check_connection,
            configure=self._configure,
            timeout=pool_timeout_s,
            name="himm-archive",
            open=False,
        )
        try:
            self._pool.open(wait=True, timeout=connect_timeout_s)
        except psycopg.Error as exc:
            self._pool.close()
            raise StorageError(f"cannot open the archive database {self.shown}: {self._why(exc)}") from exc
        self._pins: dict[int, int] = {}  # pin lock key -> readers in this process
        self._pins_lock = threading.Lock()
        self._pin_conn: psycopg.Connection | None = None
        self._prune_listeners: list[Callable[[str, list[int]], None]] = []
        self._token = uuid.uuid4().hex  # names this process's notices
        self._listener: threading.Thread | None = None
        self._stopping = threading.Event()
        self._listening = threading.Event()
        #: How many times the listening connection was opened (1, then one per reconnection).
        self.notice_sessions = 0
        self._closed = False

    def __repr__(self) -> str:
        return f"PostgresRepository({self.shown!r})"

    # ------------------------------------------------------------------ connections
    def _connect(self) -> psycopg.Connection:
        return psycopg.connect(
            self._url,
            autocommit=True,
            connect_timeout=max(1, round(self._connect_timeout_s)),
            application_name="himm-archive",
        )

    @staticmethod
    def _configure(conn: psycopg.Connection) -> None:
        """Each pooled connection: a commit returns once the version is on the server's disk
        (and its synchronous standbys'), whatever the database's default says."""
        conn.execute("SET synchronous_commit = on")

    def _why(self, exc: BaseException) -> str:
        """The error's message, without the password if the driver quoted the URL."""
        text = str(exc).strip() or type(exc).__name__
        return text.replace(self._url, self.shown)

    def _check_open(self) -> None:
        if self._closed:
            raise StorageError("the archive database is closed")

    @contextmanager
    def _write(self) -> Iterator[psycopg.Connection]:
        self._check_open()
        try:
            with self._pool.connection() as conn, conn.transaction():
                yield conn
        except psycopg.Error as exc:
            self.last_write_error = self._why(exc)
            raise StorageError(f"write to {self.shown} failed: {self.last_write_error}") from exc
        self.last_write_error = None

    @contextmanager
    def _read(self) -> Iterator[psycopg.Connection]:
        self._check_open()
        try:
            with self._pool.connection() as conn, conn.transaction():
                conn.execute("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ, READ ONLY")
                yield conn
        except psycopg.Error as exc:
            raise StorageError(f"read from {self.shown} failed: {self._why(exc)}") from exc

    # ------------------------------------------------------------------ robots
    def touch_robot(self, robot_id: str, update_ns: int | None = None) -> None:
        with self._write() as conn:
            conn.execute(_TOUCH_ROBOT, (robot_id, time.time_ns(), update_ns if update_ns is not None else 0))

    def robots(self) -> list[RobotRecord]:
        with self._read() as conn:
            rows = conn.execute(
                "SELECT robot_id, first_seen_ns, last_update_ns FROM robots ORDER BY robot_id"
            ).fetchall()
        return [RobotRecord(r[0], int(r[1]), int(r[2])) for r in rows]

    # ------------------------------------------------------------------ versions
    def write_version(self, new: NewVersion, now_ns: int | None = None) -> VersionRecord | None:
        """Store the next version of ``new.map_id`` (creating the map) in one transaction,
        durable when it returns; None, and nothing written, when its cells equal the
        current version's or its seq is not newer (another archive wrote it first)."""
        now = now_ns if now_ns is not None else time.time_ns()
        given = new.as_tiles()
        with self._write() as conn:
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_map_lock(new.map_id),))
            superseded, current = self._map_state(conn, new)
            if superseded:
                return None
            previous = previous_version(current)
            plan = plan_write(
                given,
                previous,
                lambda keys: self._current_rows(conn, new.map_id, keys),
                lambda hashes: self._blob_states(conn, hashes),
            )
            if plan.same_as(previous):
                return None
            version = 1 if current is None else current.version + 1
            record = replace(new_version_record(new, now, plan), version=version)
            self._save_map(conn, new, version, now)
            r, box = record, record.bounds
            conn.execute(
                _INSERT_VERSION,
                (r.map_id, version, now, to_i64(r.seq), r.stamp_ns, box.ix0, box.iy0, box.ix1, box.iy1)
                + (r.known_cells, r.occupied_cells, r.tiles, r.digest, plan.content),
            )
            self._store_blobs(conn, plan)
            with conn.cursor() as cur:
                if plan.close:
                    cur.executemany(
                        "UPDATE tiles SET until_version = %s "
                        "WHERE map_id = %s AND ty = %s AND tx = %s AND until_version IS NULL",
                        [(version, new.map_id, ty, tx) for tx, ty in plan.close],
                    )
                with cur.copy("COPY tiles (map_id, tx, ty, first_version, blob_hash) FROM STDIN") as copy:
                    for tx, ty, key in plan.insert:
                        copy.write_row((new.map_id, tx, ty, version, key))
            conn.execute(_TOUCH_ROBOT, (new.robot_id, now, now))
        return record

    @staticmethod
    def _map_state(conn: psycopg.Connection, new: NewVersion) -> tuple[bool, VersionRecord | None]:
        """Under the map's lock: whether the current version's seq is at least ``new.seq``
        (another archive wrote it first), and that version (None for a new map).
        Raises MapDeleted, or MapConflict if the map is another robot's or cell size's."""
        row = conn.execute(
            "SELECT robot_id, cell_size_m, current_version, deleted_ns FROM maps WHERE map_id = %s",
            (new.map_id,),
        ).fetchone()
        if row is None:
            return False, None
        check_map(new, row[0], float(row[1]), row[3])
        got = conn.execute(
            f"SELECT {VERSION_COLUMNS} FROM versions WHERE map_id = %s AND version = %s",
            (new.map_id, int(row[2])),
        ).fetchone()
        if got is None:
            raise StorageError(f"map {new.map_id}: its current version {row[2]} is missing")
        record = version_record(got)
        return record.seq >= new.seq, record

    @staticmethod
    def _save_map(conn: psycopg.Connection, new: NewVersion, version: int, now: int) -> None:
        if version == 1:
            conn.execute(
                "INSERT INTO maps (map_id, robot_id, mapper_map_id, frame_id, cell_size_m, created_ns, "
                "updated_ns, current_version) VALUES (%s, %s, %s, %s, %s, %s, %s, 1)",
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
                "UPDATE maps SET updated_ns = %s, current_version = %s WHERE map_id = %s",
                (now, version, new.map_id),
            )

    @staticmethod
    def _current_rows(
        conn: psycopg.Connection, map_id: str, keys: Iterable[tuple[int, int]] | None
    ) -> dict[tuple[int, int], bytes]:
        """The map's current tile rows, (tx, ty) -> hash: all, or those at ``keys``."""
        query = "SELECT tx, ty, blob_hash FROM tiles WHERE map_id = %s AND until_version IS NULL"
        if keys is None:
            rows = conn.execute(query, (map_id,)).fetchall()
        else:
            wanted = list(keys)
            rows = conn.execute(
                query + " AND (tx, ty) IN (SELECT * FROM unnest(%s::integer[], %s::integer[]))",
                (map_id, [tx for tx, _ in wanted], [ty for _, ty in wanted]),
            ).fetchall()
        return {(int(r[0]), int(r[1])): bytes(r[2]) for r in rows}

    def _blob_states(self, conn: psycopg.Connection, hashes: set[bytes]) -> dict[bytes, bytes]:
        """The decoded states of these blobs (from the tile cache where it has them)."""
        out = {h: raw for h in hashes if (raw := self.tile_cache.get(h))}
        missing = sorted(hashes - out.keys())
        if missing:
            for h, data in conn.execute("SELECT hash, data FROM blobs WHERE hash = ANY(%s)", (missing,)):
                out[bytes(h)] = zlib.decompress(data)
        return out

    @staticmethod
    def _store_blobs(conn: psycopg.Connection, plan: VersionPlan) -> None:
        """Store the plan's new blobs not stored yet (compressing only those), holding the
        blobs lock shared so no orphan deletion runs meanwhile."""
        conn.execute("SELECT pg_advisory_xact_lock_shared(%s)", (_BLOBS_LOCK,))
        keys = sorted(plan.raw)  # one order for every writer: no deadlock on a shared new blob
        if not keys:
            return
        stored = {bytes(r[0]) for r in conn.execute("SELECT hash FROM blobs WHERE hash = ANY(%s)", (keys,))}
        compressed = plan.compressed(k for k in keys if k not in stored)
        with conn.cursor() as cur:
            cur.executemany(
                "INSERT INTO blobs (hash, data) VALUES (%s, %s) ON CONFLICT (hash) DO NOTHING",
                [(key, compressed[key]) for key in keys if key in compressed],
            )

    # ------------------------------------------------------------------ reads (and SqlReads)
    def load_raster(
        self, map_id: str, version: int, box: CellBounds | None = None
    ) -> tuple[VersionRecord, MapRaster] | None:
        with self._read() as conn:
            row = conn.execute(
                f"SELECT {VERSION_COLUMNS}, (SELECT cell_size_m FROM maps WHERE map_id = %s) "
                "FROM versions WHERE map_id = %s AND version = %s",
                (map_id, map_id, version),
            ).fetchone()
            if row is None:
                return None
            query, args = tiles_query(map_id, version, box)
            tile_rows = (
                [(int(r[0]), int(r[1]), bytes(r[2])) for r in conn.execute(self._sql(query), args)]
                if query
                else []
            )
            hashes = {h for _, _, h in tile_rows}
            cached = {h: raw for h in hashes if (raw := self.tile_cache.get(h))}
            missing = sorted(hashes - cached.keys())
            stored = (
                [
                    (bytes(r[0]), bytes(r[1]))
                    for r in conn.execute("SELECT hash, data FROM blobs WHERE hash = ANY(%s)", (missing,))
                ]
                if missing
                else []
            )
        record = version_record(row[:13])
        return record, decode_loaded(record, tile_rows, stored, cached, self.tile_cache, float(row[13]), box)

    # ------------------------------------------------------------------ deletes
    def delete_map(self, map_id: str, now_ns: int | None = None) -> bool:
        now = now_ns if now_ns is not None else time.time_ns()
        with self._write() as conn:
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_map_lock(map_id),))
            row = conn.execute(
                "SELECT deleted_ns, current_version FROM maps WHERE map_id = %s", (map_id,)
            ).fetchone()
            if row is None or row[0] is not None:
                return False
            hashes = [
                bytes(r[0])
                for r in conn.execute("SELECT DISTINCT blob_hash FROM tiles WHERE map_id = %s", (map_id,))
            ]
            conn.execute("DELETE FROM tiles WHERE map_id = %s", (map_id,))
            conn.execute("DELETE FROM versions WHERE map_id = %s", (map_id,))
            conn.execute("UPDATE maps SET deleted_ns = %s WHERE map_id = %s", (now, map_id))
            self._delete_orphans(conn, hashes)
            self._notify(conn, map_id, list(range(1, int(row[1]) + 1)))
        return True

    @staticmethod
    def _delete_orphans(conn: psycopg.Connection, hashes: list[bytes]) -> None:
        """Delete the blobs among ``hashes`` no tile uses, in the caller's transaction. The
        exclusive blobs lock waits for the writes under way (one may be reusing one of
        these blobs) and holds new ones off until the commit."""
        if hashes:
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_BLOBS_LOCK,))
            conn.execute(_DELETE_ORPHANS, (hashes,))

    # ------------------------------------------------------------------ retention
    @contextmanager
    def reading(self, map_id: str, version: int) -> Iterator[None]:
        """While this is open, no archive process prunes ``version`` of ``map_id``."""
        key = _pin_lock(map_id, version)
        self._pin(key)
        try:
            yield
        finally:
            self._unpin(key)

    def _pin(self, key: int) -> None:
        self._check_open()
        with self._pins_lock:
            held = self._pins.get(key, 0)
            if held == 0:
                self._on_pin_conn("SELECT pg_advisory_lock_shared(%s)", key)
            self._pins[key] = held + 1

    def _unpin(self, key: int) -> None:
        with self._pins_lock:
            left = self._pins.pop(key) - 1
            if left:
                self._pins[key] = left
                return
            conn = self._pin_conn
            if conn is None:
                return
            try:
                conn.execute("SELECT pg_advisory_unlock_shared(%s)", (key,))
            except psycopg.Error:  # its session is gone, and its locks with it
                self._drop_pin_conn()

    def _on_pin_conn(self, query: str, key: int) -> None:
        """Run ``query`` with ``key`` on the pin connection (under the pins lock); once
        more on a new connection, holding the pins again, if the first has died."""
        for attempt in (1, 2):
            try:
                if self._pin_conn is None:
                    conn = self._connect()
                    conn.execute("SET lock_timeout = '30s'")
                    for held in self._pins:
                        conn.execute("SELECT pg_advisory_lock_shared(%s)", (held,))
                    self._pin_conn = conn
                self._pin_conn.execute(query, (key,))
                return
            except psycopg.Error as exc:
                self._drop_pin_conn()
                if attempt == 2:
                    raise StorageError(f"cannot pin a version in {self.shown}: {self._why(exc)}") from exc

    def _drop_pin_conn(self) -> None:
        conn, self._pin_conn = self._pin_conn, None
        if conn is not None:
            try:
                conn.close()
            except psycopg.Error:
                pass

    def watch_prunes(self, listener: Callable[[str, list[int]], None]) -> None:
        """Call ``listener(map_id, versions)`` after versions were pruned: by this process
        (in the pruning thread), or by another archive process on the database, or with
        every version of a map another process deleted (in the listening thread)."""
        self._prune_listeners.append(listener)
        if self._listener is None:
            self._listener = threading.Thread(target=self._listen, name="himm-archive-notices", daemon=True)
            self._listener.start()
            if not self._listening.wait(self._connect_timeout_s):  # it goes on trying
                log.warning("%s: not yet listening for other archives' prunes", self.shown)

    @property
    def listening(self) -> bool:
        """Whether the other archives' prune and delete notices reach this one now."""
        return self._listening.is_set()

    def _notify(self, conn: psycopg.Connection, map_id: str, versions: list[int]) -> None:
        """Announce, at the commit of ``conn``'s transaction, that these versions are gone."""
        payload = json.dumps({"from": self._token, "map": map_id, "versions": versions})
        if len(payload) > 7900:  # NOTIFY's limit is 8000 bytes: say "all of them up to the last"
            payload = json.dumps({"from": self._token, "map": map_id, "upto": max(versions)})
        conn.execute("SELECT pg_notify(%s, %s)", (CHANNEL, payload))

    def _listen(self) -> None:
        """The listening thread: other processes' notices to this process's listeners."""
        while not self._stopping.is_set():
            try:
                with self._connect() as conn:
                    conn.execute(f"LISTEN {CHANNEL}")
                    self.notice_sessions += 1
                    self._listening.set()
                    while not self._stopping.is_set():
                        for notice in conn.notifies(timeout=0.5):
                            self._heard(notice.payload)
            except psycopg.Error as exc:
                self._listening.clear()
                log.warning("%s: listening for other archives' prunes: %s", self.shown, self._why(exc))
                self._stopping.wait(1.0)  # then reconnect

    def _heard(self, payload: str) -> None:
        try:
            notice = json.loads(payload)
            if notice["from"] == self._token:
                return
            map_id = str(notice["map"])
            versions = (
                [int(v) for v in notice["versions"]]
                if "versions" in notice
                else list(range(1, int(notice["upto"]) + 1))
            )
        except (ValueError, KeyError, TypeError):
            log.warning("ignored a malformed notice on %s", CHANNEL)
            return
        for listener in self._prune_listeners:
            listener(map_id, versions)

    def prune_versions(self, map_id: str, versions: Iterable[int]) -> list[int]:
        """Delete these versions of a map (at most :data:`PRUNE_BATCH`), never its current
        version nor one being read in any process; the versions deleted. Their rows'
        space is reused after autovacuum (no VACUUM here)."""
        wanted = sorted(set(versions))
        if not wanted:
            return []
        with self._write() as conn:
            conn.execute("SELECT pg_advisory_xact_lock(%s)", (_map_lock(map_id),))
            row = conn.execute(
                "SELECT current_version FROM maps WHERE map_id = %s AND deleted_ns IS NULL", (map_id,)
            ).fetchone()
            if row is None:
                return []
            present = [
                int(r[0])
                for r in conn.execute(
                    "SELECT version FROM versions WHERE map_id = %s AND version = ANY(%s) AND version <> %s "
                    "ORDER BY version",
                    (map_id, wanted, int(row[0])),
                )
            ][: self.PRUNE_BATCH]
            if not present:
                return []
            # a version being read holds its pin shared: the exclusive try fails, it stays
            gone = [
                int(r[0])
                for r in conn.execute(
                    "SELECT v FROM unnest(%s::integer[], %s::bigint[]) AS u(v, k) "
                    "WHERE pg_try_advisory_xact_lock(k) ORDER BY v",
                    (present, [_pin_lock(map_id, v) for v in present]),
                )
            ]
            if not gone:
                return []
            conn.execute("DELETE FROM versions WHERE map_id = %s AND version = ANY(%s)", (map_id, gone))
            # the rows only the deleted versions held (runs meeting [min(gone), max(gone)])
            hashes = sorted(
                {
                    bytes(r[0])
                    for r in conn.execute(
                        self._sql(f"DELETE {UNHELD_TILES} RETURNING blob_hash"), (map_id, gone[0], gone[-1])
                    )
                }
            )
            self._delete_orphans(conn, hashes)
            self._notify(conn, map_id, gone)
        for listener in self._prune_listeners:
            listener(map_id, gone)
        return gone

    # ------------------------------------------------------------------ health
    def check_writable(self) -> bool:
        return self.writable_reason() is None

    def writable_reason(self) -> str | None:
        """None if writes work now; else why not. A real write (a row of ``health``, in
        at most 5 s), so an unreachable, read-only or full server shows even when no
        version is being written; its success clears the last write's error."""
        if self._closed:
            return "the archive database is closed"
        try:
            with self._pool.connection(timeout=5.0) as conn, conn.transaction():
                conn.execute("SET LOCAL statement_timeout = '5s'")
                conn.execute(
                    "INSERT INTO health (id, stamp_ns) VALUES (1, %s) "
                    "ON CONFLICT (id) DO UPDATE SET stamp_ns = excluded.stamp_ns",
                    (time.time_ns(),),
                )
        except psycopg.Error as exc:
            return f"cannot write to the database: {self._why(exc)}"
        self.last_write_error = None
        return None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stopping.set()
        if self._listener is not None:
            self._listener.join(timeout=10)
        with self._pins_lock:
            self._drop_pin_conn()
        self._pool.close()
