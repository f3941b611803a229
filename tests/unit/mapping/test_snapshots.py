"""Snapshots as bounded chunks: any chunking and order reassembles the grid exactly; hostile
chunks are refused and counted; a stalled or inconsistent snapshot is abandoned."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.mapping.grid import MAX_DIRECTORY_SPAN, HistogramGrid
from himm.mapping.replica import DeltaOutcome, GridReplica, delta_since
from himm.mapping.snapshots import (
    Snapshot,
    SnapshotAssembler,
    same_tiles,
    snapshot_chunks,
    snapshot_of,
)
from himm.wire import codec
from himm.wire.messages import MAX_CHUNK_TILES, SNAPSHOT_CHUNK_BYTES, GridSnapshot, MessageError

# A cell anywhere in a 12 x 12-tile box around the origin (negative tiles included).
cells = st.tuples(st.integers(-384, 383), st.integers(-384, 383))
grids = st.dictionaries(cells, st.integers(0, 15), max_size=300)


def grid_of(known: dict[tuple[int, int], int]) -> HistogramGrid:
    grid = HistogramGrid()
    if known:
        grid.apply_delta(
            np.array(list(known), dtype=np.int32), np.array(list(known.values()), dtype=np.uint8)
        )
    return grid


def wire(chunk: GridSnapshot) -> GridSnapshot:
    """The chunk as a receiver gets it: encoded, bounded, decoded."""
    data = codec.encode(chunk)
    assert len(data) <= SNAPSHOT_CHUNK_BYTES
    return codec.decode(data, GridSnapshot)


def assemble(chunks: list[GridSnapshot], assembler: SnapshotAssembler | None = None) -> Snapshot | None:
    assembler = assembler or SnapshotAssembler("r1")
    done = [s for c in chunks if (s := assembler.add(wire(c), 0.0)) is not None]
    assert len(done) <= 1
    return done[0] if done else None


@settings(max_examples=60, deadline=None)
@given(known=grids, per_chunk=st.integers(1, MAX_CHUNK_TILES), data=st.data())
def test_any_chunking_and_order_reassembles_the_grid(
    known: dict[tuple[int, int], int], per_chunk: int, data: st.DataObject
) -> None:
    source = grid_of(known)
    snapshot = snapshot_of(source, "r1", "m1", 7, 123)
    chunks = snapshot_chunks(snapshot, snapshot_id=5, tiles_per_chunk=per_chunk)
    order = data.draw(st.permutations(chunks))
    assembler = SnapshotAssembler("r1")
    whole = assemble(list(order), assembler)
    assert whole is not None and assembler.pending == 0
    assert (whole.map_id, whole.seq, whole.stamp_ns, whole.cell_size_m) == ("m1", 7, 123, source.cell_size)
    assert same_tiles(whole, snapshot)
    assert whole.grid().same_as(source)
    assert assembler.counters.chunks_accepted == len(chunks)
    assert assembler.counters.chunks_rejected == 0 and assembler.counters.snapshots_assembled == 1


def _hostile(kind: str, real: list[GridSnapshot], at: int, data: st.DataObject) -> GridSnapshot:
    """A chunk the assembler must refuse, given the real chunks sent before position ``at``."""
    earlier = real[data.draw(st.integers(0, at - 1))]
    if kind == "duplicate":  # a replay, possibly with other content
        states = np.array(earlier.states)
        if states.size:
            states[0, 0] = (int(states[0, 0]) + 1) % 17
        return dataclasses.replace(earlier, states=states)
    if kind == "inconsistent":  # same snapshot id, another header
        return dataclasses.replace(earlier, seq=earlier.seq + 1)
    if kind == "wrong_robot":
        return dataclasses.replace(earlier, robot_id="r2")
    assert kind == "too_large"  # another snapshot claiming more tiles than accepted
    return dataclasses.replace(
        earlier, snapshot_id=earlier.snapshot_id + 1, total_tiles=10**6, chunks=earlier.chunks, first_tile=0
    )


HOSTILE = ["duplicate", "inconsistent", "wrong_robot", "too_large"]


@settings(max_examples=60, deadline=None)
@given(known=grids.filter(bool), per_chunk=st.integers(1, 8), data=st.data())
def test_hostile_chunks_are_refused_counted_and_the_real_snapshot_survives(
    known: dict[tuple[int, int], int], per_chunk: int, data: st.DataObject
) -> None:
    source = grid_of(known)
    snapshot = snapshot_of(source, "r1", "m1", 3, 0)
    real = snapshot_chunks(snapshot, snapshot_id=9, tiles_per_chunk=per_chunk)
    real = list(data.draw(st.permutations(real)))
    stream: list[GridSnapshot] = []
    injected: dict[str, int] = {}
    for at, chunk in enumerate(real):
        stream.append(chunk)
        if at < len(real) - 1:  # between real chunks: the last one completes the snapshot
            for kind in data.draw(st.lists(st.sampled_from(HOSTILE), max_size=2)):
                stream.append(_hostile(kind, real, at + 1, data))
                injected[kind] = injected.get(kind, 0) + 1
    assembler = SnapshotAssembler("r1", max_tiles=4096)
    whole = assemble(stream, assembler)
    assert whole is not None and whole.grid().same_as(source)
    assert dict(assembler.counters.rejected) == injected
    assert assembler.counters.snapshots_assembled == 1 and assembler.pending == 0


def _chunk(**changes: object) -> GridSnapshot:
    """A one-tile chunk of a 2-chunk, 2-tile snapshot (tile (0, 0), one cell of CV 4)."""
    states = np.zeros((1, 4096), dtype=np.uint8)
    states[0, 0] = 5
    fields: dict[str, object] = dict(
        robot_id="r1", map_id="m1", seq=1, stamp_ns=0, frame_id="map", cell_size_m=0.1,
        snapshot_id=1, chunk=0, chunks=2, total_tiles=2, first_tile=0,
        tiles=np.array([[0, 0]], dtype=np.int32), states=states,
    )  # fmt: skip
    fields.update(changes)
    return GridSnapshot(**fields)  # type: ignore[arg-type]


def test_an_empty_map_is_one_empty_chunk() -> None:
    chunks = snapshot_chunks(snapshot_of(HistogramGrid(), "r1", "m1", 0, 0), snapshot_id=1)
    assert len(chunks) == 1 and chunks[0].total_tiles == 0 and chunks[0].chunks == 1
    whole = assemble(chunks)
    assert whole is not None and whole.grid().bounds() is None


def test_a_snapshot_too_large_is_refused_before_memory_is_spent() -> None:
    assembler = SnapshotAssembler("r1", max_tiles=1)
    assert assembler.add(_chunk(), 0.0) is None
    assert assembler.counters.rejected == {"too_large": 1} and assembler.pending == 0


def test_overlapping_ranges_are_refused() -> None:
    assembler = SnapshotAssembler("r1")
    assembler.add(_chunk(total_tiles=3, chunks=2, tiles=np.array([[0, 0], [1, 0]], np.int32),
                         states=np.zeros((2, 4096), np.uint8)), 0.0)  # fmt: skip
    assert (
        assembler.add(_chunk(chunk=1, total_tiles=3, first_tile=1, tiles=np.array([[2, 0]], np.int32)), 0.0)
        is None
    )
    assert assembler.counters.rejected == {"overlap": 1}


@pytest.mark.parametrize(
    ("second", "reason"),
    [
        # tiles 0 and 2 of 3 sent, tile 1 never: both chunks came, with a hole
        ({"chunk": 1, "first_tile": 2, "total_tiles": 3}, "gaps"),
        ({"chunk": 1, "first_tile": 1, "tiles": np.array([[0, 0]], np.int32)}, "duplicate_tiles"),
        ({"chunk": 1, "first_tile": 1, "tiles": np.array([[MAX_DIRECTORY_SPAN, 0]], np.int32)}, "too_wide"),
    ],
)
def test_a_complete_but_inconsistent_snapshot_is_abandoned(second: dict[str, object], reason: str) -> None:
    assembler = SnapshotAssembler("r1")
    assert assembler.add(_chunk(total_tiles=second.get("total_tiles", 2)), 0.0) is None
    assert assembler.add(_chunk(**second), 0.0) is None
    assert assembler.counters.rejected == {reason: 1}
    assert assembler.counters.snapshots_abandoned == 1 and assembler.pending == 0


def test_a_stalled_snapshot_is_abandoned_and_a_new_one_accepted() -> None:
    assembler = SnapshotAssembler("r1", stall_s=10.0, max_pending=1)
    assembler.add(_chunk(), 0.0)
    assert assembler.add(_chunk(snapshot_id=2), 5.0) is None  # the first is alive: busy
    assert assembler.counters.rejected == {"busy": 1}
    assert assembler.expire(9.0) == 0 and assembler.expire(10.5) == 1
    assembler.add(_chunk(snapshot_id=2), 11.0)
    whole = assembler.add(
        _chunk(snapshot_id=2, chunk=1, first_tile=1, tiles=np.array([[1, 0]], np.int32)), 12.0
    )
    assert whole is not None and whole.grid().cv(0, 0) == 4 and whole.grid().cv(64, 0) == 4
    assert assembler.counters.snapshots_abandoned == 1 and assembler.counters.snapshots_assembled == 1
    assembler.add(_chunk(snapshot_id=3), 13.0)
    assert assembler.abandon_all() == 1 and assembler.counters.snapshots_abandoned == 2


def test_chunks_that_cannot_be_built_are_message_errors() -> None:
    with pytest.raises(MessageError, match="chunk: must be below chunks"):
        _chunk(chunk=2)
    with pytest.raises(MessageError, match="states: must be 0..16"):
        _chunk(states=np.full((1, 4096), 17, np.uint8))
    with pytest.raises(MessageError, match="exceeds total_tiles"):
        _chunk(first_tile=2)
    with pytest.raises(MessageError, match="at least one tile"):
        _chunk(tiles=np.zeros((0, 2), np.int32), states=np.zeros((0, 4096), np.uint8))
    with pytest.raises(MessageError, match="tiles: must have 0..224"):
        _chunk(
            total_tiles=300,
            chunks=2,
            tiles=np.zeros((225, 2), np.int32),
            states=np.zeros((225, 4096), np.uint8),
        )


def test_a_replica_keeps_buffering_deltas_until_the_whole_snapshot_is_in() -> None:
    source = HistogramGrid()
    point = source.checkpoint()
    source.apply_delta(np.array([[5, 5], [700, -300]], np.int32), np.array([3, 9], np.uint8))
    delta1, point = delta_since(source, point, "r1", "m1", 1, 1)
    chunks = snapshot_chunks(snapshot_of(source, "r1", "m1", 1, 1), snapshot_id=1, tiles_per_chunk=1)
    source.apply_delta(np.array([[6, 5]], np.int32), np.array([7], np.uint8))
    delta2, point = delta_since(source, point, "r1", "m1", 2, 2)
    replica, assembler = GridReplica("r1"), SnapshotAssembler("r1")
    assert replica.on_delta(delta1) is DeltaOutcome.BUFFERED
    assert assembler.add(wire(chunks[0]), 0.0) is None
    assert replica.on_delta(delta2) is DeltaOutcome.BUFFERED  # the snapshot is not whole yet
    whole = assembler.add(wire(chunks[1]), 0.0)
    assert whole is not None
    replica.on_snapshot(whole)
    assert replica.seq == 2 and replica.grid is not None and replica.grid.same_as(source)


def test_put_tiles_marks_the_changed_cells_for_the_next_delta() -> None:
    source = grid_of({(1, 2): 3, (-70, 64): 15})
    tiles, states = source.known_tiles()
    target = grid_of({(1, 2): 3, (100, 100): 1})
    point = target.checkpoint()
    target.put_tiles(tiles, states)
    changed, values = target.changes_since(point)
    # (1, 2) already held CV 3; (100, 100) lies in tile (1, 1), which the snapshot does not hold.
    assert sorted(map(tuple, changed.tolist())) == [(-70, 64)] and values.tolist() == [15]
    assert target.cv(100, 100) == 1 and target.cv(1, 2) == 3
    with pytest.raises(ValueError, match="states must lie in"):
        target.put_tiles(tiles, np.full_like(states, 17))


def test_installed_tiles_are_changes_like_any_other() -> None:
    """put_tiles into a grid that was already followed: changes_since, changed_tiles_since
    and bounds see the new tiles (a replica's next version writes them)."""
    grid = HistogramGrid()
    grid.apply_delta([[0, 0], [5, 5]], [3, 4])
    assert grid.bounds() == (0, 0, 6, 6)
    point = grid.checkpoint()
    block = np.zeros((1, 64, 64), dtype=np.uint8)
    block[0, 10, 20] = 1 + 9  # cell (64 * 3 + 20, 64 * -2 + 10), CV 9
    grid.put_tiles([[3, -2]], block)
    cells, values = grid.changes_since(point)
    assert cells.tolist() == [[64 * 3 + 20, -128 + 10]] and values.tolist() == [9]
    assert grid.changed_tiles_since(point).tolist() == [[3, -2]]
    assert grid.bounds() == (0, -118, 64 * 3 + 21, 6)
