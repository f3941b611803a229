"""The archive's bus side: one grid replica per robot, snapshot resync, liveliness, versions.

* :class:`ReplicaRegistry` holds every robot's :class:`~himm.mapping.replica.GridReplica` and
  its online state. The archive worker is the only thread that changes a replica (under
  the registry's lock); HTTP handlers read through :meth:`ReplicaRegistry.views` and
  :meth:`ReplicaRegistry.live`, which copy what they return.
* :class:`ArchiveCore` is the worker's logic without zenoh: it takes deltas, snapshots,
  query completions and liveliness changes, says which snapshot queries to send (for a
  stale replica, one that a delta far ahead says may be behind, and a quiet one now and
  then; with exponential backoff while no mapper answers, or while checks find nothing
  newer) and writes versions: on the interval,
  when a map is replaced by a new one, when a robot goes offline, and on shutdown (a
  version with the same cells as the map's current one is not stored: the repository
  says so and the core counts it as ``versions_unchanged``).
* :class:`ArchiveWorker` wires the core to a :class:`~himm_services.runtime.bus.Bus`: a wildcard
  subscriber on ``himm/*/grid/coalesced/delta`` (the mapper's coalesced stream, at most a
  delta a period per robot, and its snapshots: the archive does not need every scan's
  delta, and a fleet's router and archive then carry a fraction of them), a liveliness
  subscriber on
  ``himm/*/alive/mapper`` (with history), snapshot queries (a thread of their own puts
  each snapshot's chunks together, :func:`~himm_services.runtime.snapshot_fetch.fetch_snapshot`)
  whose whole snapshots come back through the same inbox, the archive's own liveliness
  token and status, and the :class:`~himm_services.archive.pruning.Pruner`'s steps
  (retention). zenoh callbacks only enqueue; the worker thread, woken every
  ``DUTY_PERIOD_S`` (not once per message), does the rest.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import zenoh

from himm.export.raster import MapRaster, raster_of
from himm.mapping.grid import CellBounds, HistogramGrid
from himm.mapping.replica import DeltaOutcome, GridReplica, ReplicaCounters, ReplicaState
from himm.mapping.snapshots import Snapshot
from himm.wire import keys
from himm.wire.messages import ALL_ROBOTS, GridDelta
from himm_services.archive.pruning import Pruner
from himm_services.archive.storage import (
    MapConflict,
    MapDeleted,
    MapRepository,
    NewVersion,
    NotIncremental,
    StorageError,
    VersionRecord,
    VersionTiles,
)
from himm_services.runtime.bus import Bus, Counters, Inbound, Inbox
from himm_services.runtime.snapshot_fetch import fetch_snapshot

log = logging.getLogger("himm.archive")

MAPPER_SERVICE = "mapper"


def archive_map_id(robot: str, mapper_map_id: str) -> str:
    """The archive's id of one robot's map session: ``{robot}.{mapper map_id}``.

    A mapper serving several robots uses one ``map_id`` for all of them, so the
    mapper's id alone does not name one robot's map. Both parts match
    ``[A-Za-z0-9_-]{1,64}``, so the dot is unambiguous and the id is URL-safe.
    """
    return f"{robot}.{mapper_map_id}"


_INITIAL_BACKOFF_S = 0.25
#: The worker wakes this often [s], takes what came meanwhile, then runs its periodic
#: duties (snapshot queries, version writes, pruning, status), which look at every robot:
#: not once per delta of a fleet. Nothing here is on a robot's reaction path.
DUTY_PERIOD_S = 0.05
#: Items the worker takes in one wake-up at most (the rest wait for the next one).
DRAIN_LIMIT = 4096


# ---------------------------------------------------------------------- inbox items


@dataclass(frozen=True)
class LivelinessEvent:
    key: str
    alive: bool


@dataclass(frozen=True)
class SnapshotReply:
    """A whole snapshot, put together from its chunks by a query's helper thread."""

    robot: str
    query: int
    snapshot: Snapshot


@dataclass(frozen=True)
class QueryDone:
    robot: str
    query: int


# ---------------------------------------------------------------------- registry


@dataclass(frozen=True)
class RobotView:
    """What the API shows of one robot (a copy)."""

    robot_id: str
    online: bool
    state: str  # "empty" | "synced" | "stale"
    map_id: str | None  # the archive's id (robot.mapper_map_id)
    mapper_map_id: str | None
    seq: int
    frame_id: str
    cell_size_m: float | None
    last_update_ns: int | None
    last_stamp_ns: int | None
    detail: str
    generation: int


@dataclass(frozen=True)
class LiveMap:
    view: RobotView
    raster: MapRaster


@dataclass
class _Entry:
    replica: GridReplica
    token_alive: bool = False
    frame_id: str = "map"
    last_update_ns: int | None = None
    generation: int = 0  # bumped on every change of the grid
    # versions
    written_for: str | None = None  # map id whose last version `written_seq` describes
    written_seq: int | None = None
    last_write_at: float | None = None
    skip_maps: set[str] = field(default_factory=set)
    # snapshot queries
    query_id: int | None = None
    query_sent_at: float = 0.0
    query_answered: bool = False
    next_query_at: float = 0.0
    backoff_s: float = _INITIAL_BACKOFF_S
    unanswered: int = 0
    deltas_since_query: int = 0
    last_delta_at: float = 0.0
    stale_since_ns: int | None = None
    # live picture cache: (generation, raster)
    live_cache: tuple[int, MapRaster] | None = None
    # the last version written or found equal: (grid, map id, version, checkpoint of the
    # grid then), so the next version writes only the tiles changed since
    archived: tuple[HistogramGrid, str, int, int] | None = None


class ReplicaRegistry:
    """Every robot's replica and online state; thread-safe for readers."""

    def __init__(self, max_buffer: int = 512) -> None:
        self.lock = threading.RLock()
        self._entries: dict[str, _Entry] = {}
        self._max_buffer = max_buffer
        self.fleet_mapper_alive = False

    # -- worker side
    def entry(self, robot_id: str) -> _Entry:
        with self.lock:
            entry = self._entries.get(robot_id)
            if entry is None:
                entry = _Entry(GridReplica(robot_id, self._max_buffer))
                self._entries[robot_id] = entry
            return entry

    def entries(self) -> list[tuple[str, _Entry]]:
        with self.lock:
            return list(self._entries.items())

    def online(self, entry: _Entry) -> bool:
        return entry.token_alive or self.fleet_mapper_alive

    # -- reader side
    def _view(self, robot_id: str, entry: _Entry) -> RobotView:
        replica = entry.replica
        return RobotView(
            robot_id=robot_id,
            online=self.online(entry),
            state=replica.state.value,
            map_id=archive_map_id(robot_id, replica.map_id) if replica.map_id else None,
            mapper_map_id=replica.map_id,
            seq=replica.seq,
            frame_id=entry.frame_id,
            cell_size_m=replica.grid.cell_size if replica.grid is not None else None,
            last_update_ns=entry.last_update_ns,
            last_stamp_ns=replica.last_stamp_ns,
            detail=_detail(entry),
            generation=entry.generation,
        )

    def views(self) -> list[RobotView]:
        with self.lock:
            return [self._view(r, e) for r, e in sorted(self._entries.items())]

    def view(self, robot_id: str) -> RobotView | None:
        with self.lock:
            entry = self._entries.get(robot_id)
            return self._view(robot_id, entry) if entry is not None else None

    def live(self, robot_id: str) -> LiveMap | None:
        """The robot's current grid (a copy), or None if it has none yet."""
        with self.lock:
            entry = self._entries.get(robot_id)
            if entry is None or entry.replica.grid is None:
                return None
            view = self._view(robot_id, entry)
            cached = entry.live_cache
            if cached is not None and cached[0] == entry.generation:
                return LiveMap(view, cached[1])
            raster = raster_of(entry.replica.grid.dense())
            entry.live_cache = (entry.generation, raster)
            return LiveMap(view, raster)

    def live_bounds(self, robot_id: str) -> tuple[CellBounds, float] | None:
        """(box of the known cells, cell size [m]) of the robot's current grid, an empty box
        if it knows no cell; None if it has no grid yet. Costs the tiles changed since the
        box was last asked for, not the map (no copy)."""
        with self.lock:
            entry = self._entries.get(robot_id)
            if entry is None or entry.replica.grid is None:
                return None
            grid = entry.replica.grid
            return grid.bounds() or CellBounds(0, 0, 0, 0), grid.cell_size

    def live_region(
        self, robot_id: str, box_of: Callable[[CellBounds, float], CellBounds]
    ) -> tuple[RobotView, CellBounds, MapRaster] | None:
        """(view, bounds, the cells of ``box_of(bounds, cell size)``) of the robot's current
        grid, read at once (one generation), only the tiles of that box; None if it has no
        grid yet, and an empty bounds box if it knows no cell. Costs the box, not the map
        (the grid's bounds grow from the tiles changed since they were last asked for)."""
        with self.lock:
            entry = self._entries.get(robot_id)
            if entry is None or entry.replica.grid is None:
                return None
            grid = entry.replica.grid
            view = self._view(robot_id, entry)
            bounds = grid.bounds()
            if bounds is None:
                return (
                    view,
                    CellBounds(0, 0, 0, 0),
                    MapRaster(np.zeros((0, 0), np.uint8), 0, 0, grid.cell_size),
                )
            box = box_of(bounds, grid.cell_size)
            states = grid.states(*box)
            return view, bounds, MapRaster(states, box.ix0, box.iy0, grid.cell_size)

    def live_map_ids(self) -> set[str]:
        with self.lock:
            return {
                archive_map_id(r, e.replica.map_id)
                for r, e in self._entries.items()
                if e.replica.map_id is not None
            }

    def replica_totals(self) -> dict[str, int]:
        """Every :class:`~himm.mapping.replica.ReplicaCounters` counter, summed over the robots."""
        totals = {f.name: 0 for f in fields(ReplicaCounters)}
        with self.lock:
            for entry in self._entries.values():
                c = entry.replica.counters
                for name in totals:
                    totals[name] += getattr(c, name)
        return totals


def _detail(entry: _Entry) -> str:
    replica = entry.replica
    if replica.state is ReplicaState.SYNCED:
        return f"synced: map {replica.map_id} at seq {replica.seq}"
    waiting = (
        f"no mapper answered {entry.unanswered} snapshot quer{'y' if entry.unanswered == 1 else 'ies'}"
        if entry.unanswered
        else "waiting for a snapshot"
    )
    if replica.state is ReplicaState.EMPTY:
        return f"empty: {waiting}"
    return f"stale (gap or new map): {waiting}; keeping map {replica.map_id} at seq {replica.seq}"


# ---------------------------------------------------------------------- core


class ArchiveCore:
    """The worker's logic: replicas in, snapshot queries and versions out (no zenoh).

    Every method is called from the one worker thread (or after it stopped).
    """

    def __init__(
        self,
        registry: ReplicaRegistry,
        repo: MapRepository,
        counters: Counters,
        *,
        version_interval_s: float = 60.0,
        snapshot_timeout_s: float = 30.0,
        backoff_max_s: float = 10.0,
        idle_probe_s: float = 30.0,
        wall_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.registry = registry
        self.repo = repo
        self.counters = counters
        self.version_interval_s = version_interval_s
        self.snapshot_timeout_s = snapshot_timeout_s
        self.backoff_max_s = backoff_max_s
        self.idle_probe_s = idle_probe_s
        #: the wall clock versions are stamped with [ns since the epoch] (a test's simulated one)
        self.wall_ns = wall_ns
        self._next_query = 1
        self._seen: set[str] = set()

    # -- robots
    def _entry(self, robot: str) -> _Entry:
        entry = self.registry.entry(robot)
        if robot not in self._seen:
            self._seen.add(robot)
            try:
                self.repo.touch_robot(robot)
            except StorageError as exc:
                log.error("cannot record robot %s: %s", robot, exc)
        return entry

    # -- inputs
    def on_delta(self, delta: GridDelta, now: float) -> DeltaOutcome | None:
        entry = self._entry(delta.robot_id)
        replica = entry.replica
        if replica.state is ReplicaState.SYNCED and delta.map_id != replica.map_id:
            self._write(delta.robot_id, entry, now, "map change")
        entry.deltas_since_query += 1
        entry.last_delta_at = now
        was_synced, was_suspecting = replica.state is ReplicaState.SYNCED, replica.suspects_behind
        try:
            with self.registry.lock:
                outcome = replica.on_delta(delta)
                if outcome is DeltaOutcome.APPLIED:
                    entry.generation += 1
                    entry.frame_id = delta.frame_id
                    entry.last_update_ns = time.time_ns()
        except ValueError as exc:
            # Values beyond the grid's CV range or cells beyond its extent: the delta is
            # not applied and the replica's seq does not move, so the next delta is a gap.
            self.counters.add("deltas_rejected")
            log.warning(
                "rejected a delta of %s (map %s seq %d): %s", delta.robot_id, delta.map_id, delta.seq, exc
            )
            return None
        if replica.suspects_behind and not was_suspecting:
            log.info(
                "robot %s: a delta far ahead (map %s seq %d, the replica is at %d); asking for a snapshot",
                delta.robot_id,
                delta.map_id,
                delta.seq,
                replica.seq,
            )
        if was_synced and replica.state is not ReplicaState.SYNCED:
            entry.stale_since_ns = time.time_ns()
            entry.next_query_at = now  # resync at once
            log.info(
                "robot %s: %s at map %s seq %d; resyncing from a snapshot",
                delta.robot_id,
                "new map" if delta.map_id != replica.map_id else "gap",
                delta.map_id,
                delta.seq,
            )
        return outcome

    def on_snapshot(self, robot: str, query: int, snapshot: Snapshot, now: float) -> None:
        if snapshot.robot_id != robot:
            self.counters.add("snapshot_wrong_robot")
            return
        entry = self._entry(robot)
        replica = entry.replica
        if entry.query_id == query:
            entry.query_answered = True
        if not replica.is_newer(snapshot):
            # An idle probe, a late answer or a check that found nothing missed. A check
            # (a delta far ahead) found nothing: maybe a forgery, so the next one waits
            # longer: forged deltas cannot have snapshots fetched at the worker's pace.
            if replica.suspects_behind:
                entry.next_query_at = now + entry.backoff_s
                entry.backoff_s = min(entry.backoff_s * 2, self.backoff_max_s)
            with self.registry.lock:
                replica.offer_snapshot(snapshot)  # ends the suspicion
            self.counters.add("snapshots_not_newer")
            return
        if replica.grid is not None and replica.map_id != snapshot.map_id:
            self._write(robot, entry, now, "map change")
        behind_on_same_map = replica.state is ReplicaState.SYNCED and replica.map_id == snapshot.map_id
        seq_before = replica.seq
        try:
            with self.registry.lock:
                replica.offer_snapshot(snapshot)
                entry.generation += 1
                entry.frame_id = snapshot.frame_id
                entry.last_update_ns = time.time_ns()
        except ValueError as exc:
            self.counters.add("snapshots_rejected")
            log.warning("rejected a snapshot of %s (map %s): %s", robot, snapshot.map_id, exc)
            return
        if behind_on_same_map:
            log.info(
                "robot %s: the mapper is at seq %d, the replica was at %d: a delta was lost",
                robot,
                snapshot.seq,
                seq_before,
            )
        self.counters.add("resyncs")
        entry.unanswered = 0
        entry.backoff_s = _INITIAL_BACKOFF_S
        if replica.state is ReplicaState.SYNCED:
            entry.stale_since_ns = None
        log.info("robot %s: synced map %s at seq %d from a snapshot", robot, replica.map_id, replica.seq)

    def on_query_done(self, robot: str, query: int, now: float) -> None:
        entry = self.registry.entry(robot)
        if entry.query_id != query:
            return
        entry.query_id = None
        if entry.query_answered and not entry.replica.wants_snapshot:
            return
        if not entry.query_answered:
            entry.unanswered += 1
            self.counters.add("snapshot_queries_unanswered")
            if entry.unanswered == 1 or entry.unanswered % 10 == 0:
                log.warning(
                    "robot %s: no mapper answered %d snapshot quer%s; keeping the map it has",
                    robot,
                    entry.unanswered,
                    "y" if entry.unanswered == 1 else "ies",
                )
        entry.next_query_at = now + entry.backoff_s
        entry.backoff_s = min(entry.backoff_s * 2, self.backoff_max_s)

    def on_liveliness(self, key: str, alive: bool, now: float) -> None:
        try:
            robot = keys.parse_key(key).robot
        except ValueError:
            self.counters.add("malformed_liveliness")
            return
        if robot == ALL_ROBOTS:
            with self.registry.lock:
                before = self.registry.fleet_mapper_alive
                self.registry.fleet_mapper_alive = alive
            if before and not alive:
                for name, entry in self.registry.entries():
                    if not entry.token_alive:
                        self._went_offline(name, entry, now)
            return
        entry = self._entry(robot)
        with self.registry.lock:
            before = self.registry.online(entry)
            entry.token_alive = alive
            after = self.registry.online(entry)
        if alive and not before:
            log.info("robot %s: mapper online", robot)
            entry.next_query_at = min(entry.next_query_at, now)
            entry.backoff_s = _INITIAL_BACKOFF_S
        elif before and not after:
            self._went_offline(robot, entry, now)

    def _went_offline(self, robot: str, entry: _Entry, now: float) -> None:
        log.info("robot %s: mapper offline", robot)
        self._write(robot, entry, now, "offline")

    # -- outputs
    def due_queries(self, now: float) -> list[tuple[str, int]]:
        """Snapshot queries to send now, as (robot, query id); marks them in flight."""
        due = []
        for robot, entry in self.registry.entries():
            if entry.query_id is not None:
                if now - entry.query_sent_at < self.snapshot_timeout_s + 5.0:
                    continue
                self.on_query_done(robot, entry.query_id, now)  # its completion was lost
            online = self.registry.online(entry)
            if entry.replica.wants_snapshot:  # out of date, or a delta far ahead: maybe behind
                if now < entry.next_query_at or not (online or entry.deltas_since_query):
                    continue
            elif not (
                # A synced replica cannot see that the *last* delta was lost (only the next
                # one would show the gap): while its robot is quiet, ask now and then.
                online and now - max(entry.last_delta_at, entry.query_sent_at) >= self.idle_probe_s
            ):
                continue
            else:
                self.counters.add("idle_probes")
            entry.query_id = self._next_query
            self._next_query += 1
            entry.query_sent_at = now
            entry.query_answered = False
            entry.deltas_since_query = 0
            due.append((robot, entry.query_id))
            self.counters.add("snapshot_queries")
        return due

    def due_versions(self, now: float) -> None:
        """Write a version of every map that changed and whose interval has passed."""
        for robot, entry in self.registry.entries():
            if entry.last_write_at is not None and now - entry.last_write_at < self.version_interval_s:
                continue
            self._write(robot, entry, now, "interval")

    def flush(self, reason: str = "shutdown") -> None:
        """Write a version of every map that changed since its last version."""
        now = time.monotonic()
        for robot, entry in self.registry.entries():
            self._write(robot, entry, now, reason)

    def status(self) -> tuple[str, str]:
        entries = self.registry.entries()
        stale = [r for r, e in entries if e.replica.state is ReplicaState.STALE]
        if stale:
            return "degraded", f"{len(stale)} of {len(entries)} replicas stale: {', '.join(stale[:8])}"
        synced = sum(1 for _, e in entries if e.replica.state is ReplicaState.SYNCED)
        return "ok", f"{synced} of {len(entries)} robots synced"

    # -- versions
    def _dirty(self, robot: str, entry: _Entry) -> bool:
        replica = entry.replica
        if replica.grid is None or replica.map_id is None:
            return False
        map_id = archive_map_id(robot, replica.map_id)
        if map_id in entry.skip_maps:
            return False
        if entry.written_for != map_id:
            entry.written_for, entry.written_seq = map_id, None
            try:
                record = self.repo.get_map(map_id)
                if record is not None:
                    version = self.repo.get_version(map_id, record.current_version)
                    entry.written_seq = version.seq if version is not None else None
                elif self.repo.is_deleted(map_id):
                    entry.skip_maps.add(map_id)
                    return False
            except StorageError as exc:
                log.error("cannot read map %s: %s", map_id, exc)
                entry.written_for = None
                return False
        return entry.written_seq != replica.seq

    def _write(self, robot: str, entry: _Entry, now: float, reason: str) -> None:
        if not self._dirty(robot, entry):
            return
        replica = entry.replica
        grid = replica.grid
        assert grid is not None and replica.map_id is not None
        map_id, seq = archive_map_id(robot, replica.map_id), replica.seq
        base = entry.archived
        if base is not None and (base[0] is not grid or base[1] != map_id):
            base = None  # another grid (a snapshot replaced it) or another map: write it whole
        with self.registry.lock:  # the API's readers ask the grid for its bounds meanwhile
            point = grid.checkpoint()
            tiles = _changed_tiles(grid, base[3], base[2]) if base is not None else _all_tiles(grid)
        if tiles is None:
            return  # nothing known yet: nothing to archive
        entry.last_write_at = now
        try:
            try:
                record = self.repo.write_version(self._version(robot, entry, map_id, tiles), self.wall_ns())
            except NotIncremental as exc:
                # the current version is not the one these changes are on (another archive
                # process wrote one): the whole map, compared with the stored rows, instead
                log.info("map %s: %s; writing the whole map", map_id, exc)
                self.counters.add("versions_not_incremental")
                with self.registry.lock:
                    whole = _all_tiles(grid)
                assert whole is not None
                record = self.repo.write_version(self._version(robot, entry, map_id, whole), self.wall_ns())
        except MapDeleted:
            entry.skip_maps.add(map_id)
            log.info("map %s was deleted; not archiving it again", map_id)
            return
        except MapConflict as exc:
            entry.skip_maps.add(map_id)
            self.counters.add("map_conflicts")
            log.error("not archiving map %s: %s", map_id, exc)
            return
        except StorageError as exc:
            self.counters.add("version_write_errors")
            log.error("could not write a version of map %s: %s", map_id, exc)
            return
        entry.archived = self._archived_now(grid, map_id, seq, point, record)
        entry.written_for, entry.written_seq = map_id, seq
        if record is None:  # the same cells as the map's current version (a parked robot)
            self.counters.add("versions_unchanged")
            log.debug("map %s unchanged at seq %d: no new version (%s)", map_id, seq, reason)
            return
        self.counters.add("versions_written")
        log.info(
            "version written map=%s version=%d robot=%s seq=%d known=%d reason=%s",
            map_id,
            record.version,
            robot,
            seq,
            record.known_cells,
            reason,
        )

    def _version(self, robot: str, entry: _Entry, map_id: str, tiles: VersionTiles) -> NewVersion:
        replica = entry.replica
        return NewVersion(
            map_id=map_id,
            robot_id=robot,
            frame_id=entry.frame_id,
            seq=replica.seq,
            stamp_ns=replica.last_stamp_ns or 0,
            mapper_map_id=replica.map_id,
            tiles=tiles,
        )

    def _archived_now(
        self, grid: HistogramGrid, map_id: str, seq: int, point: int, record: VersionRecord | None
    ) -> tuple[HistogramGrid, str, int, int] | None:
        """What the next version of this map is written on: the version just written, or
        if none was (nothing changed), the current one when it holds this grid's cells."""
        if record is not None:
            return grid, map_id, record.version, point
        try:
            current = self.repo.get_map(map_id)
            held = self.repo.get_version(map_id, current.current_version) if current is not None else None
        except StorageError:
            return None
        if held is None or held.seq > seq:  # another archive process wrote a newer one
            return None
        return grid, map_id, held.version, point


def _changed_tiles(grid: HistogramGrid, point: int, version: int) -> VersionTiles:
    """The tiles of ``grid`` changed since checkpoint ``point``, as changes on ``version``."""
    tiles = []
    for tx, ty in grid.changed_tiles_since(point).tolist():
        states = grid.tile_states(tx, ty)
        if states is not None:
            tiles.append((tx, ty, states))
    return VersionTiles(grid.cell_size, tiles, base=version)


def _all_tiles(grid: HistogramGrid) -> VersionTiles | None:
    """Every tile of ``grid`` with a known cell, or None if no cell is known."""
    bounds = grid.bounds()
    if bounds is None:
        return None
    return VersionTiles(grid.cell_size, list(grid.tiles()), bounds)


# ---------------------------------------------------------------------- worker


class ArchiveWorker:
    """The archive's one worker thread, fed by zenoh through an inbox."""

    def __init__(
        self,
        bus: Bus,
        core: ArchiveCore,
        *,
        status_period_s: float = 1.0,
        inbox_size: int = 8192,
        pruner: Pruner | None = None,
    ) -> None:
        self.bus = bus
        self.core = core
        self.pruner = pruner
        self.inbox: Inbox[Any] = Inbox(inbox_size)
        self.status_period_s = status_period_s
        self._thread: threading.Thread | None = None
        # One long-lived thread fetches the snapshots (robot, query id), in turn: a
        # thread per query would churn threads (and their allocator arenas).
        self._fetches: Inbox[tuple[str, int]] = Inbox(maxlen=1024)
        self._fetcher: threading.Thread | None = None
        self._stop = threading.Event()
        self._liveliness: Any = None
        self._publish_status: Any = None

    def start(self) -> None:
        bus = self.bus
        session = bus.session
        assert session is not None, "open the bus first"
        bus.subscribe(keys.grid_coalesced_delta_key(ALL_ROBOTS), "grid_coalesced_delta", self.inbox)
        inbox = self.inbox

        def on_alive(sample: zenoh.Sample) -> None:
            inbox.offer(LivelinessEvent(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        self._liveliness = session.liveliness().declare_subscriber(
            keys.alive_key(ALL_ROBOTS, MAPPER_SERVICE), on_alive, history=True
        )
        bus.liveliness_token(ALL_ROBOTS)
        self._publish_status = bus.status_publisher(ALL_ROBOTS)
        self._publish_status("starting", "archive starting")
        self._thread = threading.Thread(target=self._run, name="archive-worker", daemon=True)
        self._thread.start()
        self._fetcher = threading.Thread(target=self._fetch_loop, name="archive-snapshots", daemon=True)
        self._fetcher.start()

    def stop(self) -> None:
        """Stop the thread, then write a final version of every changed map."""
        self._stop.set()
        self.inbox.close()
        self._fetches.close()
        if self._thread is not None:
            self._thread.join(timeout=30.0)
        if self._liveliness is not None:
            try:
                self._liveliness.undeclare()
            except Exception:  # noqa: BLE001 - shutting down
                log.debug("undeclare failed", exc_info=True)
            self._liveliness = None
        self.core.flush("shutdown")
        if self._publish_status is not None:
            try:
                self._publish_status("stopping", "archive stopped")
            except Exception:  # noqa: BLE001 - shutting down
                log.debug("status publish failed", exc_info=True)

    # -- the thread
    def _run(self) -> None:
        next_status = 0.0
        while not self._stop.wait(DUTY_PERIOD_S):
            self.handle_batch(self.inbox.drain(DRAIN_LIMIT))
            try:
                now = time.monotonic()
                for robot, query in self.core.due_queries(now):
                    self._query(robot, query)
                self.core.due_versions(now)
                if self.pruner is not None:
                    self.pruner.step(now)  # a bounded share: one map, one batch of versions
                if now >= next_status:
                    next_status = now + self.status_period_s
                    state, detail = self.core.status()
                    self._publish_status(state, detail)
            except Exception:  # noqa: BLE001 - the worker must survive a bad message
                self.core.counters.add("worker_errors")
                log.exception("archive worker error")

    def handle_batch(self, items: list[Any]) -> None:
        """Handle what one wake-up took, in order; an item that fails is counted
        (``worker_errors``) and logged, and the rest are still handled (a lost query
        completion would leave its robot waiting for an answer that never comes)."""
        for item in items:
            try:
                self._handle(item, time.monotonic())
            except Exception:  # noqa: BLE001 - the worker must survive a bad message
                self.core.counters.add("worker_errors")
                log.exception("archive worker error")

    def _handle(self, item: object, now: float) -> None:
        if isinstance(item, Inbound):
            delta = self.bus.decode(item, GridDelta)
            if delta is None:
                return
            try:
                key_robot = keys.robot_from_key(item.key)
            except ValueError:
                key_robot = None
            if key_robot != delta.robot_id:
                self.core.counters.add(f"malformed_{item.topic}")
                return
            self.core.on_delta(delta, now)
        elif isinstance(item, SnapshotReply):
            self.core.on_snapshot(item.robot, item.query, item.snapshot, now)
        elif isinstance(item, QueryDone):
            self.core.on_query_done(item.robot, item.query, now)
        elif isinstance(item, LivelinessEvent):
            self.core.on_liveliness(item.key, item.alive, now)

    def _query(self, robot: str, query: int) -> None:
        """Have ``robot``'s snapshot fetched (its chunks can take seconds); the snapshot,
        then the query's end, come back through the inbox."""
        self._fetches.offer((robot, query))

    def _fetch_loop(self) -> None:
        while not self._stop.is_set():
            item = self._fetches.take(timeout=0.5)
            if item is None:
                continue
            robot, query = item
            try:
                snapshot = fetch_snapshot(
                    self.bus, robot, timeout_s=self.core.snapshot_timeout_s, coalesced=True
                )
                if snapshot is not None:
                    self.inbox.offer(SnapshotReply(robot, query, snapshot))
            except Exception as exc:  # noqa: BLE001 - a failed query is an unanswered one
                log.warning("snapshot query for %s failed: %s", robot, exc)
            finally:
                self.inbox.offer(QueryDone(robot, query))
