"""Delta streams: the scan stream and the coalesced stream of one grid keep replicas equal."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import DeltaOutcome, GridReplica, ReplicaState
from himm.mapping.streams import DeltaStream


def _scan(grid: HistogramGrid, rng: np.random.Generator) -> None:
    n = 24
    grid.apply(rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(-4, 4, n), rng.uniform(0.3, 2.2, n))


def test_a_stream_numbers_its_deltas_and_its_snapshot_carries_its_seq() -> None:
    grid, rng = HistogramGrid(), np.random.default_rng(1)
    stream = DeltaStream(grid, "r1", "m1")
    assert not stream.pending() and stream.snapshot().seq == 0
    _scan(grid, rng)
    assert stream.pending()
    delta = stream.next_delta(stamp_ns=42)
    assert (delta.seq, delta.stamp_ns, delta.map_id, delta.robot_id) == (1, 42, "m1", "r1")
    assert len(delta.values) > 0 and not stream.pending()
    assert len(stream.next_delta(43).values) == 0  # nothing changed: an empty delta, seq 2
    snapshot = stream.snapshot()
    assert (snapshot.seq, snapshot.stamp_ns) == (2, 43)


def test_a_coalesced_delta_holds_every_cell_the_scan_deltas_changed_at_its_values() -> None:
    grid, rng = HistogramGrid(), np.random.default_rng(2)
    scans, coalesced = DeltaStream(grid, "r1", "m1"), DeltaStream(grid, "r1", "m1")
    changed: dict[tuple[int, int], int] = {}
    for k in range(10):
        _scan(grid, rng)
        delta = scans.next_delta(k)
        changed.update(zip(map(tuple, delta.cells.tolist()), delta.values.tolist(), strict=True))
    merged = coalesced.next_delta(9)
    assert merged.seq == 1 and scans.seq == 10
    assert dict(zip(map(tuple, merged.cells.tolist()), merged.values.tolist(), strict=True)) == changed


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    steps=st.lists(
        st.sampled_from(["scan", "scan", "coalesce", "restart", "answer"]), min_size=1, max_size=60
    ),
)
def test_a_replica_of_the_coalesced_stream_holds_the_grid_as_of_each_delta(
    seed: int, steps: list[str]
) -> None:
    """Scans (each with its scan-stream delta), a coalesced delta now and then, and a
    replica of the coalesced stream that restarts at any point: it asks for a snapshot,
    the deltas that come before the answer are buffered, and the snapshot (which may
    hold changes the next delta carries again) is answered later. After the answer and
    after every delta applied, the replica is the mapper's grid as of its newest delta;
    the scan stream's replica is the grid after every scan, and a replica that never
    restarts is the grid after every coalesced delta."""
    grid, rng = HistogramGrid(), np.random.default_rng(seed)
    scans, coalesced = DeltaStream(grid, "r1", "m1"), DeltaStream(grid, "r1", "m1")
    fast, slow, steady = GridReplica("r1"), GridReplica("r1"), GridReplica("r1")
    fast.on_snapshot(scans.snapshot())
    slow.on_snapshot(coalesced.snapshot())
    steady.on_snapshot(coalesced.snapshot())  # never restarts: another's snapshot must not cost it
    as_of: dict[int, HistogramGrid] = {}  # coalesced seq -> the grid when that delta was made
    asked = None  # the restarted replica's snapshot, taken when asked, answered later
    for step in steps:
        if step == "scan":
            _scan(grid, rng)
            assert fast.on_delta(scans.next_delta(scans.seq + 1)) is DeltaOutcome.APPLIED
            assert fast.grid is not None and fast.grid.same_as(grid)
        elif step == "coalesce" and coalesced.pending():
            delta = coalesced.next_delta(scans.stamp_ns)
            as_of[delta.seq] = coalesced.snapshot().grid()
            assert steady.on_delta(delta) is DeltaOutcome.APPLIED
            assert steady.grid is not None and steady.grid.same_as(grid)
            outcome = slow.on_delta(delta)
            assert outcome is (DeltaOutcome.BUFFERED if asked is not None else DeltaOutcome.APPLIED)
            if outcome is DeltaOutcome.APPLIED:
                assert slow.grid is not None and slow.grid.same_as(grid)
        elif step == "restart" and asked is None:
            slow, asked = GridReplica("r1"), coalesced.snapshot()
        elif step == "answer" and asked is not None:
            slow.on_snapshot(asked)
            assert slow.state is ReplicaState.SYNCED and slow.seq == coalesced.seq
            expected = as_of[slow.seq] if slow.seq > asked.seq else asked.grid()
            assert slow.grid is not None and slow.grid.same_as(expected)
            asked = None
    assert len(as_of) == coalesced.seq and scans.seq == steps.count("scan")
