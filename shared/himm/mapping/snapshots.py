"""Grid snapshots of any size: whole tiles, cut into bounded chunks and put back together.

A :class:`Snapshot` is every known 64 x 64-cell tile of a grid as of a delta seq (the
mapper's side: :func:`snapshot_of`). On the wire it travels as a sequence of
:class:`~himm.wire.messages.GridSnapshot` chunks, each under 1 MiB
(:func:`snapshot_chunks`), so a map of any size replicates over a bus that bounds its
messages. A receiver feeds the chunks, in any order, to a :class:`SnapshotAssembler`,
which checks every one before it costs memory (same header, no duplicate or
overlapping chunk, the whole snapshot within a maximum map size) and hands back the
:class:`Snapshot` once it is complete and consistent (no tile twice, within the grid's
largest extent). Only then does a replica swap to it (:meth:`GridReplica.on_snapshot
<himm.mapping.replica.GridReplica.on_snapshot>`); deltas that arrive meanwhile wait in
the replica's buffer. A snapshot that stops arriving is abandoned (counted) by
:meth:`SnapshotAssembler.expire` or :meth:`SnapshotAssembler.abandon_all`.

Pure code: no bus, no clock (callers pass ``now`` in seconds of any monotonic clock).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from himm.mapping import kernels
from himm.mapping.certainty import HimmParams
from himm.mapping.grid import MAX_DIRECTORY_SPAN, HistogramGrid
from himm.wire.messages import MAX_CHUNK_TILES, SNAPSHOT_TILE_CELLS, GridSnapshot

TileArray = npt.NDArray[np.int32]  # (k, 2): tx, ty
StateArray = npt.NDArray[np.uint8]  # (k, 64, 64): 0 unknown, 1 + CV known

#: Largest snapshot an assembler accepts by default, in tiles: 65_536 tiles = 268 M
#: cells (a 1.6 km square fully known at 10 cm cells); 256 MiB of states.
DEFAULT_MAX_TILES = 65_536
#: A snapshot none of whose chunks arrived for this long is abandoned [s].
DEFAULT_STALL_S = 10.0


@dataclass(frozen=True, eq=False)
class Snapshot:
    """Every known tile of one robot's grid as of delta ``seq`` of ``map_id``.

    Attributes:
        robot_id, map_id, seq, stamp_ns, frame_id, cell_size_m: as in GridSnapshot.
        tiles: int32[k, 2] tile coordinates (tx, ty), no tile twice.
        states: uint8[k, 64, 64]; ``states[j, ly, lx]`` is cell (64 tx + lx, 64 ty + ly):
            0 unknown, 1 + CV known.
    """

    robot_id: str
    map_id: str
    seq: int
    stamp_ns: int
    frame_id: str
    cell_size_m: float
    tiles: TileArray
    states: StateArray

    @property
    def cells(self) -> int:
        """Known cells of the snapshot."""
        return int(np.count_nonzero(self.states))

    def grid(self, params: HimmParams | None = None) -> HistogramGrid:
        """A new grid holding exactly this snapshot (``params`` default: its cell size)."""
        grid = HistogramGrid(params if params is not None else HimmParams(cell_size=self.cell_size_m))
        grid.put_tiles(self.tiles, self.states)
        return grid


def snapshot_of(
    grid: HistogramGrid, robot_id: str, map_id: str, seq: int, stamp_ns: int, frame_id: str = "map"
) -> Snapshot:
    """Every known tile of ``grid`` as of delta ``seq`` (a copy: the grid may change on)."""
    tiles, states = grid.known_tiles()
    tiles.flags.writeable = False
    states.flags.writeable = False
    return Snapshot(robot_id, map_id, seq, stamp_ns, frame_id, grid.cell_size, tiles, states)


def snapshot_chunks(
    snapshot: Snapshot, snapshot_id: int, tiles_per_chunk: int = MAX_CHUNK_TILES
) -> list[GridSnapshot]:
    """``snapshot`` as GridSnapshot chunks 0..n-1 of at most ``tiles_per_chunk`` tiles each
    (one empty chunk for an empty map)."""
    if not 1 <= tiles_per_chunk <= MAX_CHUNK_TILES:
        raise ValueError(f"tiles_per_chunk must be in 1..{MAX_CHUNK_TILES}, got {tiles_per_chunk}")
    total = len(snapshot.tiles)
    flat = snapshot.states.reshape(total, SNAPSHOT_TILE_CELLS)
    starts = range(0, total, tiles_per_chunk) if total else range(1)
    return [
        GridSnapshot(
            robot_id=snapshot.robot_id,
            map_id=snapshot.map_id,
            seq=snapshot.seq,
            stamp_ns=snapshot.stamp_ns,
            frame_id=snapshot.frame_id,
            cell_size_m=snapshot.cell_size_m,
            snapshot_id=snapshot_id,
            chunk=index,
            chunks=len(starts),
            total_tiles=total,
            first_tile=start,
            tiles=snapshot.tiles[start : start + tiles_per_chunk],
            states=flat[start : start + tiles_per_chunk],
        )
        for index, start in enumerate(starts)
    ]


# ---------------------------------------------------------------- assembling


@dataclass
class AssemblerCounters:
    """What a :class:`SnapshotAssembler` did; ``rejected`` counts refused chunks by reason."""

    chunks_accepted: int = 0
    snapshots_assembled: int = 0
    snapshots_abandoned: int = 0  # stalled, given up at the end of a query, or inconsistent
    rejected: Counter[str] = field(default_factory=Counter)

    @property
    def chunks_rejected(self) -> int:
        return sum(self.rejected.values())


class ChunkRejected(ValueError):
    """A chunk the assembler refused; ``reason`` is its counter name."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def _header(chunk: GridSnapshot) -> tuple[object, ...]:
    return (
        chunk.robot_id,
        chunk.map_id,
        chunk.seq,
        chunk.stamp_ns,
        chunk.frame_id,
        chunk.cell_size_m,
        chunk.snapshot_id,
        chunk.chunks,
        chunk.total_tiles,
    )


class _Partial:
    """The chunks of one snapshot received so far (memory for total_tiles, bounded)."""

    def __init__(self, chunk: GridSnapshot, now: float) -> None:
        self.header = _header(chunk)
        self.first = chunk
        total = chunk.total_tiles
        # np.empty commits no pages until written: a snapshot that never comes costs
        # only what its chunks brought.
        self.tiles = np.empty((total, 2), dtype=np.int32)
        self.states = np.empty((total, SNAPSHOT_TILE_CELLS), dtype=np.uint8)
        self.covered = np.zeros(total, dtype=np.bool_)
        self.received: set[int] = set()
        self.last_seen = now

    @property
    def total(self) -> int:
        return self.first.total_tiles

    def add(self, chunk: GridSnapshot, now: float) -> None:
        if _header(chunk) != self.header:
            raise ChunkRejected("inconsistent", f"chunk {chunk.chunk} disagrees with the snapshot's header")
        if chunk.chunk in self.received:
            raise ChunkRejected("duplicate", f"chunk {chunk.chunk} arrived twice")
        lo, hi = chunk.first_tile, chunk.first_tile + len(chunk.tiles)
        if self.covered[lo:hi].any():
            raise ChunkRejected("overlap", f"chunk {chunk.chunk} overlaps tiles {lo}..{hi - 1}")
        self.tiles[lo:hi] = chunk.tiles
        self.states[lo:hi] = chunk.states
        self.covered[lo:hi] = True
        self.received.add(chunk.chunk)
        self.last_seen = now

    @property
    def complete(self) -> bool:
        return len(self.received) == self.first.chunks

    def finish(self) -> Snapshot:
        """The snapshot, once every chunk is in; ChunkRejected if they do not add up."""
        if not self.covered.all():
            missing = int(np.count_nonzero(~self.covered))
            raise ChunkRejected("gaps", f"all {self.first.chunks} chunks came, {missing} tiles missing")
        if self.total:
            keys = self.tiles.astype(np.int64)
            packed = (keys[:, 0] << 32) | (keys[:, 1] & 0xFFFFFFFF)
            if np.unique(packed).size != self.total:
                raise ChunkRejected("duplicate_tiles", "a tile appears twice")
            span = keys.max(axis=0) - keys.min(axis=0) + 1
            if int(span.max()) > MAX_DIRECTORY_SPAN:
                raise ChunkRejected("too_wide", f"spans {span.tolist()} tiles, over {MAX_DIRECTORY_SPAN}")
        self.tiles.flags.writeable = False
        states = self.states.reshape(self.total, kernels.TILE, kernels.TILE)
        states.flags.writeable = False
        c = self.first
        header = (c.robot_id, c.map_id, c.seq, c.stamp_ns, c.frame_id, c.cell_size_m)
        return Snapshot(*header, self.tiles, states)


class SnapshotAssembler:
    """Puts the chunks of one robot's snapshots back together, refusing hostile ones.

    Args:
        robot_id: chunks for another robot are refused.
        max_tiles: the largest snapshot accepted [tiles of 64 x 64 cells]; also the
            bound on the tiles of all snapshots being assembled at once.
        stall_s: :meth:`expire` abandons a snapshot with no chunk for this long [s].
        max_pending: snapshots assembled at once (e.g. two mappers answering); a chunk
            of one more is refused (``busy``) while the others are alive.
    """

    def __init__(
        self,
        robot_id: str,
        *,
        max_tiles: int = DEFAULT_MAX_TILES,
        stall_s: float = DEFAULT_STALL_S,
        max_pending: int = 2,
    ) -> None:
        self.robot_id = robot_id
        self.max_tiles = max_tiles
        self.stall_s = stall_s
        self.max_pending = max_pending
        self.counters = AssemblerCounters()
        self.last_error = ""
        self._partials: dict[tuple[str, int], _Partial] = {}

    @property
    def pending(self) -> int:
        """Snapshots begun and not yet complete."""
        return len(self._partials)

    def add(self, chunk: GridSnapshot, now: float) -> Snapshot | None:
        """Take one chunk; the whole snapshot when this chunk completes it, else None.

        A refused chunk is counted under its reason (``counters.rejected``) and changes
        nothing; a snapshot found inconsistent once complete is abandoned.
        """
        try:
            return self._add(chunk, now)
        except ChunkRejected as exc:
            self.counters.rejected[exc.reason] += 1
            self.last_error = str(exc)
            return None

    def _add(self, chunk: GridSnapshot, now: float) -> Snapshot | None:
        if chunk.robot_id != self.robot_id:
            raise ChunkRejected("wrong_robot", f"chunk for {chunk.robot_id!r}, not {self.robot_id!r}")
        if chunk.total_tiles > self.max_tiles:
            raise ChunkRejected("too_large", f"{chunk.total_tiles} tiles, over the limit of {self.max_tiles}")
        key = (chunk.map_id, chunk.snapshot_id)
        partial = self._partials.get(key)
        if partial is None:
            self.expire(now)
            held = sum(p.total for p in self._partials.values())
            if len(self._partials) >= self.max_pending or held + chunk.total_tiles > self.max_tiles:
                raise ChunkRejected("busy", f"{len(self._partials)} snapshots ({held} tiles) under way")
            partial = _Partial(chunk, now)
            partial.add(chunk, now)
            self._partials[key] = partial
        else:
            partial.add(chunk, now)
        self.counters.chunks_accepted += 1
        if not partial.complete:
            return None
        del self._partials[key]
        try:
            snapshot = partial.finish()
        except ChunkRejected:
            self.counters.snapshots_abandoned += 1
            raise
        self.counters.snapshots_assembled += 1
        return snapshot

    def expire(self, now: float) -> int:
        """Abandon the snapshots with no chunk for ``stall_s``; how many (counted)."""
        stalled = [k for k, p in self._partials.items() if now - p.last_seen > self.stall_s]
        for key in stalled:
            del self._partials[key]
        self.counters.snapshots_abandoned += len(stalled)
        return len(stalled)

    def abandon_all(self) -> int:
        """Abandon every snapshot under way (its query ended); how many (counted)."""
        n = len(self._partials)
        self._partials.clear()
        self.counters.snapshots_abandoned += n
        return n


def same_tiles(a: Snapshot, b: Snapshot) -> bool:
    """Whether two snapshots hold the same tiles with the same states (in any order);
    tiles with no known cell count as absent. Fast on maps of millions of cells."""

    def canonical(s: Snapshot) -> tuple[np.ndarray, np.ndarray]:
        keep = s.states.reshape(len(s.tiles), SNAPSHOT_TILE_CELLS).any(axis=1)
        keys = s.tiles[keep].astype(np.int64)
        order = np.lexsort((keys[:, 0], keys[:, 1]))
        return keys[order], s.states[keep][order]

    (ka, sa), (kb, sb) = canonical(a), canonical(b)
    return ka.shape == kb.shape and bool(np.array_equal(ka, kb) and np.array_equal(sa, sb))
