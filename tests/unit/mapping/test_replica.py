"""Grid replicas from deltas: in order, duplicates, gaps, restarts, resync from a snapshot."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import DeltaOutcome, GridReplica, ReplicaState, delta_since, snapshot_of
from himm.mapping.snapshots import Snapshot
from himm.wire.messages import GridDelta


class Mapper:
    """A master grid that publishes numbered deltas like the mapper service."""

    def __init__(self, map_id: str = "m1", seed: int = 0) -> None:
        self.grid = HistogramGrid()
        self.map_id = map_id
        self.seq = 0
        self.point = self.grid.checkpoint()
        self.rng = np.random.default_rng(seed)

    def scan(self) -> GridDelta:
        n = 24
        r = self.rng
        self.grid.apply(r.uniform(-3, 3, n), r.uniform(-3, 3, n), r.uniform(-4, 4, n), r.uniform(0.3, 2.2, n))
        self.seq += 1
        delta, self.point = delta_since(self.grid, self.point, "r1", self.map_id, self.seq, self.seq)
        return delta

    def snapshot(self) -> Snapshot:
        return snapshot_of(self.grid, "r1", self.map_id, self.seq, self.seq)


def test_snapshot_then_deltas_in_order_stay_identical() -> None:
    mapper, replica = Mapper(), GridReplica("r1")
    assert replica.needs_snapshot and replica.state is ReplicaState.EMPTY
    early = [mapper.scan() for _ in range(3)]
    for d in early:
        assert replica.on_delta(d) is DeltaOutcome.BUFFERED
    replica.on_snapshot(mapper.snapshot())
    for _ in range(20):
        assert replica.on_delta(mapper.scan()) is DeltaOutcome.APPLIED
    assert replica.state is ReplicaState.SYNCED and replica.grid.same_as(mapper.grid)


def test_deltas_buffered_during_the_snapshot_fetch_are_applied_after_it() -> None:
    mapper, replica = Mapper(), GridReplica("r1")
    mapper.scan()
    snapshot = mapper.snapshot()  # taken at seq 1
    for d in (mapper.scan(), mapper.scan()):  # 2 and 3 arrive before the snapshot reply
        replica.on_delta(d)
    replica.on_snapshot(snapshot)
    assert replica.seq == 3 and replica.grid.same_as(mapper.grid)


def test_a_gap_is_noticed_and_the_old_grid_kept_until_resync() -> None:
    mapper, replica = Mapper(), GridReplica("r1")
    replica.on_snapshot(mapper.snapshot())
    replica.on_delta(mapper.scan())
    before = replica.grid
    mapper.scan()  # lost on the way
    assert replica.on_delta(mapper.scan()) is DeltaOutcome.BUFFERED
    assert replica.state is ReplicaState.STALE and replica.counters.gaps == 1
    assert replica.grid is before  # still usable, flagged stale
    replica.on_snapshot(mapper.snapshot())
    assert replica.state is ReplicaState.SYNCED and replica.grid.same_as(mapper.grid)


def test_duplicates_are_dropped() -> None:
    mapper, replica = Mapper(), GridReplica("r1")
    replica.on_snapshot(mapper.snapshot())
    d = mapper.scan()
    assert replica.on_delta(d) is DeltaOutcome.APPLIED
    assert replica.on_delta(d) is DeltaOutcome.DUPLICATE
    assert replica.counters.duplicates == 1


def test_a_restarted_mapper_means_a_new_map_and_a_resync() -> None:
    first, replica = Mapper("m1"), GridReplica("r1")
    replica.on_snapshot(first.snapshot())
    replica.on_delta(first.scan())
    second = Mapper("m2", seed=5)
    assert replica.on_delta(second.scan()) is DeltaOutcome.BUFFERED
    assert replica.counters.map_changes == 1 and replica.needs_snapshot
    replica.on_snapshot(second.snapshot())
    assert replica.map_id == "m2" and replica.grid.same_as(second.grid)


def test_messages_of_another_robot_are_refused() -> None:
    with pytest.raises(ValueError, match="r2"):
        GridReplica("r2").on_delta(Mapper().scan())


def forged(map_id: str, seq: int, n: int = 1) -> GridDelta:
    """A delta no mapper sent: ``n`` cells set to 15."""
    return GridDelta(
        robot_id="r1",
        map_id=map_id,
        seq=seq,
        stamp_ns=0,
        frame_id="map",
        cell_size_m=0.1,
        cells=np.array([[500 + i, 500] for i in range(n)], dtype=np.int32).reshape(n, 2),
        values=np.full(n, 15, dtype=np.uint8),
    )


def test_a_forged_delta_far_ahead_is_not_a_gap_that_halts_the_replica() -> None:
    mapper, replica = Mapper(), GridReplica("r1", window=64)
    replica.on_snapshot(mapper.snapshot())
    replica.on_delta(mapper.scan())
    assert not replica.wants_snapshot
    assert replica.on_delta(forged(mapper.map_id, replica.seq + 1000)) is DeltaOutcome.AHEAD
    assert replica.counters.far_ahead == 1 and replica.state is ReplicaState.SYNCED
    # Still synced (its grid in use), but it asks whether it fell behind.
    assert replica.suspects_behind and replica.wants_snapshot and not replica.needs_snapshot
    assert replica.on_delta(mapper.scan()) is DeltaOutcome.APPLIED  # the real next one still follows
    # The mapper's snapshot is not newer: nothing was missed; the forgery is discarded.
    assert replica.offer_snapshot(mapper.snapshot()) is False
    assert not replica.wants_snapshot and replica.counters.snapshots_not_newer == 1
    assert replica.counters.discarded == 1
    assert replica.on_delta(mapper.scan()) is DeltaOutcome.APPLIED
    assert replica.grid.same_as(mapper.grid)


def test_a_replica_that_missed_more_than_its_window_catches_up_from_a_snapshot() -> None:
    # A link down for longer than the window: every delta that arrives after it is far
    # ahead, none a gap. The failure this guards against: the replica dropped them all
    # and stood still while its robot mapped on.
    mapper, replica = Mapper(), GridReplica("r1", window=8)
    replica.on_snapshot(mapper.snapshot())
    replica.on_delta(mapper.scan())
    before = replica.grid
    for _ in range(20):
        mapper.scan()  # lost on the way
    snapshot = mapper.snapshot()  # what the check will get, taken now
    after_it = [mapper.scan(), mapper.scan()]  # arrive while the snapshot is fetched
    assert [replica.on_delta(d) for d in after_it] == [DeltaOutcome.AHEAD] * 2
    assert replica.suspects_behind and replica.grid is before and replica.seq == 1
    assert replica.offer_snapshot(snapshot) is True
    # The deltas kept aside that follow the snapshot are applied: no second round.
    assert replica.state is ReplicaState.SYNCED and not replica.wants_snapshot
    assert replica.seq == mapper.seq and replica.grid.same_as(mapper.grid)
    assert replica.on_delta(mapper.scan()) is DeltaOutcome.APPLIED


def test_a_flood_of_large_forged_deltas_is_bounded_in_cells_and_costs_no_convergence() -> None:
    mapper, replica = Mapper(), GridReplica("r1", max_buffer=512, max_buffer_cells=3000)
    replica.on_snapshot(mapper.snapshot())
    for k in range(50):  # far ahead: kept aside while synced, 1000 cells each
        replica.on_delta(forged(mapper.map_id, 10_000 + k, 1000))
    assert replica.buffered_cells <= 3000 and replica.counters.buffer_overflows == 47
    assert replica.suspects_behind
    replica.on_delta(forged(mapper.map_id, 20_000, 5000))
    assert replica.buffered_cells == 5000  # one beyond the bound alone: the newest is kept
    replica.offer_snapshot(mapper.snapshot())
    assert not replica.wants_snapshot and replica.buffered_cells == 0
    assert replica.on_delta(mapper.scan()) is DeltaOutcome.APPLIED
    assert replica.grid.same_as(mapper.grid)


def test_a_late_snapshot_is_not_taken_but_a_newer_one_is() -> None:
    mapper, replica = Mapper(), GridReplica("r1")
    old = mapper.snapshot()
    replica.on_snapshot(old)
    for _ in range(3):
        replica.on_delta(mapper.scan())
    assert not replica.is_newer(old) and replica.offer_snapshot(old) is False
    assert replica.seq == 3 and replica.grid.same_as(mapper.grid)
    mapper.scan()  # lost, and the replica cannot know it yet
    assert replica.is_newer(mapper.snapshot()) and replica.offer_snapshot(mapper.snapshot())
    assert replica.seq == 4 and replica.grid.same_as(mapper.grid)


def test_a_forgery_that_takes_the_next_seq_is_caught_when_the_real_delta_comes() -> None:
    mapper, replica = Mapper(), GridReplica("r1")
    replica.on_snapshot(mapper.snapshot())
    assert replica.on_delta(forged(mapper.map_id, mapper.seq + 1)) is DeltaOutcome.APPLIED  # looks real
    assert replica.on_delta(mapper.scan()) is DeltaOutcome.BUFFERED  # same seq, other content
    assert replica.counters.conflicts == 1 and replica.needs_snapshot
    replica.on_snapshot(mapper.snapshot())
    assert replica.grid.same_as(mapper.grid)


def test_a_snapshot_discards_what_cannot_follow_it_so_one_forgery_cannot_halt_it() -> None:
    # The failure of issue 14: a buffered delta that can never follow kept the replica
    # stale after every snapshot. Another map's delta, one after a hole, and a near gap.
    mapper, replica = Mapper(), GridReplica("r1")
    replica.on_snapshot(mapper.snapshot())
    assert replica.on_delta(forged("not-the-map", 1)) is DeltaOutcome.BUFFERED
    replica.on_delta(forged(mapper.map_id, mapper.seq + 30))
    replica.on_snapshot(mapper.snapshot())
    assert replica.state is ReplicaState.SYNCED and replica.counters.discarded == 2
    for _ in range(3):
        assert replica.on_delta(mapper.scan()) is DeltaOutcome.APPLIED
    assert replica.grid.same_as(mapper.grid)


EVENTS = st.lists(
    st.sampled_from(
        ["scan", "lose", "lose_many", "duplicate", "reorder", "snapshot", "forge_map", "forge_seq"]
        + ["forge_near"]
    ),
    max_size=60,
)


@settings(max_examples=200, deadline=None)
@given(EVENTS, st.integers(0, 3))
def test_whatever_arrives_the_replica_equals_the_mapper_after_the_next_snapshot(events, seed) -> None:
    """Real, duplicated, reordered, lost (one, or more than the window) and forged deltas
    and snapshots in any order: once the mapper's own traffic follows (its deltas, and a
    snapshot whenever the replica asks for one) the replica is the mapper's grid."""
    mapper, replica = Mapper(seed=seed), GridReplica("r1", window=8)
    held: list[GridDelta] = []
    for event in events:
        if event == "scan":
            replica.on_delta(mapper.scan())
        elif event == "lose":
            mapper.scan()
        elif event == "lose_many":  # an outage longer than the window
            for _ in range(replica.window + 3):
                mapper.scan()
        elif event == "duplicate" and mapper.seq:
            replica.on_delta(mapper.scan())
            replica.on_delta(held[-1] if held else mapper.scan())
        elif event == "reorder":
            held.append(mapper.scan())
            if len(held) > 1:
                replica.on_delta(held.pop(-1))
                replica.on_delta(held.pop(0))
        elif event == "snapshot":
            replica.on_snapshot(mapper.snapshot())
        elif event == "forge_map":
            replica.on_delta(forged("forged", mapper.seq + 1))
        elif event == "forge_seq":
            replica.on_delta(forged(mapper.map_id, mapper.seq + 10**9))
        elif event == "forge_near":
            replica.on_delta(forged(mapper.map_id, mapper.seq + 3))
    for delta in held:  # late arrivals
        replica.on_delta(delta)
    # Then the mapper's own traffic: its deltas, and a snapshot whenever the replica asks
    # (a forgery that took a seq first is noticed when the real delta of that seq comes).
    for _ in range(12):
        replica.on_delta(mapper.scan())
        if replica.wants_snapshot:
            replica.offer_snapshot(mapper.snapshot())
    assert replica.state is ReplicaState.SYNCED and replica.seq == mapper.seq
    assert replica.grid is not None and replica.grid.same_as(mapper.grid)
