"""A replica of a robot's histogram grid, kept from the mapper's deltas.

The planner and the archive hold one per robot. The procedure (see proto/README.md,
"Replicating a grid"): deltas of one ``map_id`` are numbered 1, 2, 3, ...; a replica
applies them in order. It never guesses across a hole: a gap in the numbering, or a
new ``map_id`` (the mapper restarted), makes it *stale* until a snapshot arrives.
Deltas that arrive while it waits are buffered, and after the snapshot those that
follow it without a hole are applied. While stale it keeps the grid it has, so a
consumer can go on using the last good map and say so in its status.

It always converges, whatever arrives (a buggy or forged delta included):

* a delta more than ``window`` ahead of the next expected seq is not a gap: it is
  either a forgery or the sign of an outage longer than the window. The replica stays
  synced (a forgery cannot halt it), keeps the delta aside and *suspects it is behind*
  (``far_ahead``): a snapshot tells. One newer than the replica replaces its grid (the
  deltas kept aside that follow it are applied); one that is not ends the suspicion;
* a snapshot is the truth: it discards every buffered delta it supersedes or that
  cannot follow it (another map's, or one after a hole); the next real delta either
  follows it or, if it does not, asks for the next snapshot;
* a delta whose seq was applied already but whose content differs (a forgery took
  the seq first, or the real one did) is a conflict: the replica goes stale and asks
  for a snapshot (``conflicts``). Digests of the last ``window`` deltas are kept.

Pure state machine: the service decides how to fetch a snapshot when
:attr:`GridReplica.wants_snapshot` is set (:attr:`~GridReplica.needs_snapshot`: the grid
is out of date; :attr:`~GridReplica.suspects_behind`: it may be) and hands each one that
arrives to :meth:`GridReplica.offer_snapshot`; a snapshot reaches it whole, put together from
its chunks by a :class:`~himm.mapping.snapshots.SnapshotAssembler`. :func:`delta_since`
and :func:`~himm.mapping.snapshots.snapshot_of` are the mapper's side: what a replica is
kept from.
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict, deque
from dataclasses import dataclass
from enum import Enum

from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import Snapshot, snapshot_of
from himm.wire.messages import GridDelta

__all__ = ["DeltaOutcome", "GridReplica", "ReplicaCounters", "ReplicaState", "delta_since", "snapshot_of"]


class ReplicaState(Enum):
    """EMPTY: nothing yet. SYNCED: up to date. STALE: a snapshot is needed."""

    EMPTY = "empty"
    SYNCED = "synced"
    STALE = "stale"


class DeltaOutcome(Enum):
    APPLIED = "applied"
    DUPLICATE = "duplicate"  # seq already applied: dropped
    BUFFERED = "buffered"  # waiting for a snapshot
    AHEAD = "ahead"  # far ahead of the next expected seq: kept aside until a snapshot tells


@dataclass
class ReplicaCounters:
    deltas_applied: int = 0
    duplicates: int = 0
    gaps: int = 0
    map_changes: int = 0
    snapshots_applied: int = 0
    buffer_overflows: int = 0
    far_ahead: int = 0
    discarded: int = 0
    conflicts: int = 0
    snapshots_not_newer: int = 0


class GridReplica:
    """Replica of one robot's grid.

    Args:
        robot_id: the robot whose grid this is (messages for others are refused).
        max_buffer: deltas kept while waiting for a snapshot; older ones are dropped
            (the snapshot will cover them).
        max_buffer_cells: cells those deltas may hold together; older ones are dropped
            beyond it, the newest is always kept (a delta may carry 2^20 cells, ~9 MB: a
            flood of large ones must not take 512 times that).
        window: a delta of the current map more than this many seqs ahead of the next
            expected one is not taken for a gap but makes the replica suspect it is
            behind (a mapper publishes one per scan: 64 is 10 s of loss).
    """

    def __init__(
        self, robot_id: str, max_buffer: int = 512, window: int = 64, max_buffer_cells: int = 1 << 21
    ) -> None:
        self.window = window
        self._digests: OrderedDict[int, bytes] = OrderedDict()  # seq -> digest, last `window`
        self.robot_id = robot_id
        self.grid: HistogramGrid | None = None
        self.map_id: str | None = None
        self.seq = 0
        self.state = ReplicaState.EMPTY
        self.counters = ReplicaCounters()
        self.last_stamp_ns: int | None = None
        # Deltas waiting for a snapshot: while empty or stale, those that came meanwhile;
        # while synced, only deltas far ahead (a gap or a new map makes it stale).
        self._buffer: deque[GridDelta] = deque()
        self._buffered_cells = 0
        self.max_buffer, self.max_buffer_cells = max_buffer, max_buffer_cells

    @property
    def needs_snapshot(self) -> bool:
        """True while the replica is empty or stale: its grid is out of date."""
        return self.state is not ReplicaState.SYNCED

    @property
    def suspects_behind(self) -> bool:
        """True while a synced replica has seen a delta of its map far ahead of its seq
        since its last snapshot: it may have missed more than ``window`` deltas (a long
        outage), or the delta was forged. Its grid is still used meanwhile."""
        return self.state is ReplicaState.SYNCED and bool(self._buffer)

    @property
    def buffered_cells(self) -> int:
        """Cells held by the deltas waiting for a snapshot (bounded by ``max_buffer_cells``,
        but for the newest delta alone)."""
        return self._buffered_cells

    @property
    def wants_snapshot(self) -> bool:
        """True while a snapshot should be asked for (out of date, or maybe behind)."""
        return self.needs_snapshot or self.suspects_behind

    def is_newer(self, snapshot: Snapshot) -> bool:
        """Whether ``snapshot`` would change the replica: False for one of the map it is
        synced on at or before its seq (a late answer, or a check that found nothing
        missed), True otherwise."""
        return not (
            self.state is ReplicaState.SYNCED and snapshot.map_id == self.map_id and snapshot.seq <= self.seq
        )

    def offer_snapshot(self, snapshot: Snapshot) -> bool:
        """Take ``snapshot`` if it is newer (:meth:`is_newer`, then as :meth:`on_snapshot`);
        otherwise it ends a suspicion of being behind and discards the deltas kept aside
        (counted). Whether it was taken. ValueError as :meth:`on_snapshot`."""
        self._check_robot(snapshot.robot_id)
        if self.is_newer(snapshot):
            self.on_snapshot(snapshot)
            return True
        self.counters.snapshots_not_newer += 1
        self.counters.discarded += len(self._buffer)
        self._clear_buffer()
        return False

    def on_delta(self, delta: GridDelta) -> DeltaOutcome:
        """Take one delta in arrival order."""
        self._check_robot(delta.robot_id)
        if self.state is ReplicaState.SYNCED:
            if delta.map_id != self.map_id:
                self.counters.map_changes += 1
                self._go_stale(delta)
                return DeltaOutcome.BUFFERED
            if delta.seq <= self.seq:
                known = self._digests.get(delta.seq)
                if known is not None and known != _digest(delta):
                    self.counters.conflicts += 1
                    self._go_stale(delta)
                    return DeltaOutcome.BUFFERED
                self.counters.duplicates += 1
                return DeltaOutcome.DUPLICATE
            if delta.seq > self.seq + 1 + self.window:
                self.counters.far_ahead += 1
                self._buffer_delta(delta)  # what a newer snapshot's next deltas may be
                return DeltaOutcome.AHEAD
            if delta.seq != self.seq + 1:
                self.counters.gaps += 1
                self._go_stale(delta)
                return DeltaOutcome.BUFFERED
            self._apply(delta)
            return DeltaOutcome.APPLIED
        self._buffer_delta(delta)
        return DeltaOutcome.BUFFERED

    def on_snapshot(self, snapshot: Snapshot) -> None:
        """Replace the grid with a (whole, assembled) snapshot, then apply the buffered
        deltas that follow it without a hole; every other buffered delta is discarded
        (counted). ValueError (and nothing changed) if its tiles cannot form a grid."""
        self._check_robot(snapshot.robot_id)
        grid = snapshot.grid()
        self.grid = grid
        self.map_id = snapshot.map_id
        self.seq = snapshot.seq
        self.last_stamp_ns = snapshot.stamp_ns
        self.state = ReplicaState.SYNCED
        self.counters.snapshots_applied += 1
        self._digests.clear()
        pending = sorted(
            (d for d in self._buffer if d.map_id == snapshot.map_id and d.seq > snapshot.seq),
            key=lambda d: d.seq,
        )
        followed = 0
        for delta in pending:
            if delta.seq == self.seq + 1:
                self._apply(delta)
                followed += 1
            elif delta.seq > self.seq + 1:
                break  # a hole: what lies beyond it cannot follow this snapshot
        # Another map's deltas (the mapper moved on, or a forgery), stale ones and those
        # beyond a hole: the snapshot is the truth. A real newer map shows itself again
        # with its next delta, which asks for that map's snapshot.
        self.counters.discarded += len(self._buffer) - followed
        self._clear_buffer()

    def _apply(self, delta: GridDelta) -> None:
        assert self.grid is not None
        self.grid.apply_delta(delta.cells, delta.values)
        self.seq = delta.seq
        self.last_stamp_ns = delta.stamp_ns
        self.counters.deltas_applied += 1
        self._digests[delta.seq] = _digest(delta)
        while len(self._digests) > self.window:
            self._digests.popitem(last=False)

    def _go_stale(self, delta: GridDelta) -> None:
        self.state = ReplicaState.STALE  # the deltas kept aside stay: they may follow the snapshot
        self._buffer_delta(delta)

    def _buffer_delta(self, delta: GridDelta) -> None:
        self._buffer.append(delta)
        self._buffered_cells += len(delta.cells)
        while len(self._buffer) > 1 and (
            len(self._buffer) > self.max_buffer or self._buffered_cells > self.max_buffer_cells
        ):
            self._buffered_cells -= len(self._buffer.popleft().cells)
            self.counters.buffer_overflows += 1

    def _clear_buffer(self) -> None:
        self._buffer.clear()
        self._buffered_cells = 0

    def _check_robot(self, robot_id: str) -> None:
        if robot_id != self.robot_id:
            raise ValueError(f"message for robot {robot_id!r} given to the replica of {self.robot_id!r}")


def _digest(delta: GridDelta) -> bytes:
    """What identifies a delta's content (its cells and values)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(delta.cells.tobytes())
    h.update(delta.values.tobytes())
    return h.digest()


def delta_since(
    grid: HistogramGrid,
    point: int,
    robot_id: str,
    map_id: str,
    seq: int,
    stamp_ns: int,
    frame_id: str = "map",
) -> tuple[GridDelta, int]:
    """The cells of ``grid`` changed since checkpoint ``point`` as delta ``seq``, and the
    checkpoint the next delta starts from."""
    cells, values = grid.changes_since(point)
    delta = GridDelta(
        robot_id=robot_id,
        map_id=map_id,
        seq=seq,
        stamp_ns=stamp_ns,
        frame_id=frame_id,
        cell_size_m=grid.cell_size,
        cells=cells,
        values=values,
    )
    return delta, grid.checkpoint()
