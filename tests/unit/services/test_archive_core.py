"""The archive worker's logic without zenoh: resync on gaps, backoff, and versions
on the interval, on going offline and on a map change."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from himm.export.raster import raster_of
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since, snapshot_of
from himm.mapping.snapshots import Snapshot
from himm.wire.messages import GridDelta
from himm_services.archive.replicas import (
    ArchiveCore,
    ArchiveWorker,
    QueryDone,
    ReplicaRegistry,
    SnapshotReply,
)
from himm_services.archive.storage import NewVersion, SQLiteRepository
from himm_services.runtime.bus import Bus, Counters
from himm_services.runtime.settings import HimmSettings

ALIVE = "himm/r1/alive/mapper"


class Mapper:
    """A grid and the messages a mapper would send for it (no bus)."""

    def __init__(self, map_id: str = "m1", robot: str = "r1") -> None:
        self.map_id = map_id
        self.robot = robot
        self.grid = HistogramGrid()
        self.point = self.grid.checkpoint()
        self.seq = 0
        self.rng = np.random.default_rng(len(map_id))

    def delta(self) -> GridDelta:
        cells = self.rng.integers(-40, 40, (50, 2))
        values = self.rng.integers(0, 16, 50)
        self.grid.apply_delta(cells, values)
        self.seq += 1
        delta, self.point = delta_since(self.grid, self.point, self.robot, self.map_id, self.seq, self.seq)
        return delta

    def snapshot(self) -> Snapshot:
        return snapshot_of(self.grid, self.robot, self.map_id, self.seq, self.seq)


@pytest.fixture
def setup(tmp_path: Path):
    repo = SQLiteRepository(tmp_path / "archive.sqlite3")
    registry = ReplicaRegistry()
    counters = Counters()
    core = ArchiveCore(
        registry, repo, counters, version_interval_s=10.0, snapshot_timeout_s=1.0, backoff_max_s=4.0
    )
    yield core, repo, registry, counters
    repo.close()


def sync(core: ArchiveCore, mapper: Mapper, now: float) -> None:
    [(robot, query)] = core.due_queries(now)
    core.on_snapshot(robot, query, mapper.snapshot(), now)
    core.on_query_done(robot, query, now)


def archived_once(core: ArchiveCore) -> Mapper:
    """A robot that comes online at t = 0 s with one change, is synced from its snapshot
    and has that map archived as version 1; its mapper, to go on with."""
    mapper = Mapper()
    mapper.delta()
    core.on_liveliness(ALIVE, True, 0.0)
    sync(core, mapper, 0.0)
    core.due_versions(0.0)
    return mapper


def test_a_new_robot_is_synced_from_a_snapshot_and_archived_on_the_interval(setup, caplog) -> None:
    core, repo, registry, counters = setup
    mapper = Mapper()
    core.on_liveliness(ALIVE, True, 0.0)
    core.on_delta(mapper.delta(), 0.0)
    assert registry.view("r1").state == "empty"
    with caplog.at_level(logging.INFO):
        sync(core, mapper, 0.1)
    assert "synced map m1 at seq 1" in caplog.text and "lost" not in caplog.text
    assert registry.view("r1").state == "synced" and registry.view("r1").online
    core.due_versions(0.2)
    assert [v.seq for v in repo.versions("r1.m1")] == [1]
    for _ in range(3):
        core.on_delta(mapper.delta(), 1.0)
    core.due_versions(5.0)  # within the interval: nothing
    assert len(repo.versions("r1.m1")) == 1
    core.due_versions(10.3)
    versions = repo.versions("r1.m1")
    assert [v.seq for v in versions] == [1, 4]
    _, raster = repo.load_raster("r1.m1", 2)
    assert np.array_equal(raster.state, raster_of(mapper.grid.dense()).state)
    core.due_versions(30.0)  # unchanged: no new version
    assert len(repo.versions("r1.m1")) == 2 and counters.get("versions_written") == 2


def test_a_gap_makes_the_replica_stale_and_it_keeps_its_map_while_no_mapper_answers(setup) -> None:
    core, repo, registry, counters = setup
    mapper = Mapper()
    core.on_liveliness(ALIVE, True, 0.0)
    sync(core, mapper, 0.0)
    core.on_delta(mapper.delta(), 0.0)
    mapper.delta()  # lost
    core.on_delta(mapper.delta(), 0.5)
    view = registry.view("r1")
    assert view.state == "stale" and view.seq == 1
    times = []
    now = 0.5
    for _ in range(5):  # nobody answers: each query waits longer
        due = core.due_queries(now)
        if due:
            times.append(now)
            core.on_query_done("r1", due[0][1], now)
        now += 0.25
    gaps = np.diff(times)
    assert len(times) >= 3 and all(b >= a for a, b in zip(gaps, gaps[1:], strict=False))
    view = registry.view("r1")
    assert view.state == "stale" and "no mapper answered" in view.detail and view.seq == 1
    assert core.status()[0] == "degraded"
    assert registry.live("r1").raster.known_count() > 0  # the last good map is still served
    assert counters.get("snapshot_queries_unanswered") >= 3
    # the mapper answers again
    now = 100.0
    sync(core, mapper, now)
    assert registry.view("r1").state == "synced" and registry.view("r1").seq == mapper.seq


def test_going_offline_writes_a_version(setup) -> None:
    core, repo, registry, _ = setup
    mapper = archived_once(core)
    core.on_delta(mapper.delta(), 1.0)
    core.on_liveliness(ALIVE, False, 2.0)  # long before the interval
    assert not registry.view("r1").online
    assert [v.seq for v in repo.versions("r1.m1")] == [1, 2]


def test_a_new_map_id_archives_the_old_map_first(setup) -> None:
    core, repo, registry, _ = setup
    old = Mapper("m1")
    core.on_liveliness(ALIVE, True, 0.0)
    core.on_delta(old.delta(), 0.0)
    sync(core, old, 0.0)
    core.due_versions(0.0)
    core.on_delta(old.delta(), 1.0)
    new = Mapper("m2")
    core.on_delta(new.delta(), 2.0)  # the mapper restarted
    assert repo.get_map("r1.m1").current_version == 2 and repo.versions("r1.m1")[-1].seq == 2
    sync(core, new, 2.1)
    core.due_versions(100.0)
    assert registry.view("r1").mapper_map_id == "m2" and repo.get_map("r1.m2") is not None


def test_shutdown_flushes_and_a_restart_does_not_duplicate(setup, tmp_path: Path) -> None:
    core, repo, registry, _ = setup
    mapper = archived_once(core)
    core.on_delta(mapper.delta(), 1.0)
    core.flush()
    assert [v.seq for v in repo.versions("r1.m1")] == [1, 2]
    # a new archive process over the same database: same state, no new version
    again = ArchiveCore(ReplicaRegistry(), repo, Counters(), version_interval_s=10.0)
    again.on_liveliness(ALIVE, True, 0.0)
    sync(again, mapper, 0.0)
    again.due_versions(50.0)
    again.flush()
    assert len(repo.versions("r1.m1")) == 2


def test_a_deleted_map_is_not_archived_again(setup) -> None:
    core, repo, _, _ = setup
    mapper = archived_once(core)
    assert repo.delete_map("r1.m1")
    core.on_delta(mapper.delta(), 20.0)
    core.due_versions(20.0)
    core.flush()
    assert repo.get_map("r1.m1") is None


def test_bad_deltas_are_rejected_not_raised(setup) -> None:
    core, _, registry, counters = setup
    mapper = Mapper()
    core.on_liveliness(ALIVE, True, 0.0)
    sync(core, mapper, 0.0)
    bad = GridDelta(
        robot_id="r1",
        map_id="m1",
        seq=1,
        stamp_ns=0,
        frame_id="map",
        cell_size_m=0.1,
        cells=np.array([[0, 0]], dtype=np.int32),
        values=np.array([200], dtype=np.uint8),
    )
    assert core.on_delta(bad, 0.0) is None and counters.get("deltas_rejected") == 1
    assert registry.view("r1").seq == 0
    core.on_liveliness("himm/not a key", True, 0.0)
    assert counters.get("malformed_liveliness") == 1


def test_robots_sharing_a_mappers_map_id_get_a_map_each(setup) -> None:
    core, repo, registry, _ = setup
    for robot in ("r1", "r2"):
        mapper = Mapper("shared", robot)
        mapper.delta()
        core.on_liveliness(f"himm/{robot}/alive/mapper", True, 0.0)
        [(asked, query)] = core.due_queries(0.0)
        core.on_snapshot(asked, query, mapper.snapshot(), 0.0)
    core.due_versions(0.0)
    maps, total = repo.maps()
    assert total == 2 and {m.map_id for m in maps} == {"r1.shared", "r2.shared"}
    assert {m.mapper_map_id for m in maps} == {"shared"} and {m.robot_id for m in maps} == {"r1", "r2"}
    assert registry.live_map_ids() == {"r1.shared", "r2.shared"}


def test_a_lost_last_delta_is_found_by_the_idle_probe(setup, caplog) -> None:
    core, _, registry, counters = setup
    core.idle_probe_s = 5.0
    mapper = Mapper()
    core.on_liveliness(ALIVE, True, 0.0)
    sync(core, mapper, 0.0)
    core.on_delta(mapper.delta(), 1.0)
    mapper.delta()  # the last delta of a burst, lost: no later delta reveals the gap
    assert registry.view("r1").state == "synced" and registry.view("r1").seq == 1
    assert core.due_queries(3.0) == []  # not quiet for long enough yet
    [(robot, query)] = core.due_queries(6.5)
    with caplog.at_level(logging.INFO):
        core.on_snapshot(robot, query, mapper.snapshot(), 6.5)
    assert "the mapper is at seq 2, the replica was at 1: a delta was lost" in caplog.text
    core.on_query_done(robot, query, 6.5)
    assert registry.view("r1").seq == 2 and counters.get("idle_probes") == 1
    assert core.due_queries(8.0) == []  # the next probe waits another idle period
    [(robot, query)] = core.due_queries(12.0)
    core.on_snapshot(robot, query, mapper.snapshot(), 12.0)  # nothing new this time
    assert counters.get("snapshots_not_newer") == 1 and registry.view("r1").seq == 2


def test_an_outage_longer_than_the_window_is_caught_up_while_deltas_keep_coming(setup, caplog) -> None:
    # The CI failure of a split deployment: the fleet's link down for 30 s, more coalesced
    # deltas lost than the replica's window; every delta after it was far ahead (not a gap)
    # and kept the robot from looking quiet, so no idle probe came: the archive stood at
    # the map of before the cut for good.
    core, repo, registry, counters = setup
    mapper = archived_once(core)
    for _ in range(80):
        mapper.delta()  # lost while the link is down
    with caplog.at_level(logging.INFO):
        core.on_delta(mapper.delta(), 30.0)
    assert "a delta far ahead" in caplog.text
    view = registry.view("r1")
    assert view.state == "synced" and view.seq == 1  # its map still served meanwhile
    [(robot, query)] = core.due_queries(30.0)  # at once, not after an idle period
    core.on_delta(mapper.delta(), 30.2)  # arrives while the snapshot is fetched
    core.on_snapshot(robot, query, mapper.snapshot(), 30.4)
    core.on_query_done(robot, query, 30.4)
    core.on_delta(mapper.delta(), 30.8)
    assert registry.view("r1").seq == mapper.seq and counters.get("resyncs") == 2
    assert registry.replica_totals()["far_ahead"] == 2
    core.due_versions(31.0)
    _, raster = repo.load_raster(repo.maps()[0][0].map_id, 2)
    assert np.array_equal(raster.state, raster_of(mapper.grid.dense()).state)
    assert core.due_queries(32.0) == []


def test_forged_deltas_far_ahead_get_snapshots_asked_less_and_less_often(setup) -> None:
    core, _, registry, counters = setup
    mapper = archived_once(core)
    asked = []
    now = 1.0
    while now < 20.0:
        forged = GridDelta(
            robot_id="r1",
            map_id=mapper.map_id,
            seq=mapper.seq + 10_000,
            stamp_ns=0,
            frame_id="map",
            cell_size_m=0.1,
            cells=np.array([[5, 5]], dtype=np.int32),
            values=np.array([15], dtype=np.uint8),
        )
        core.on_delta(forged, now)
        for robot, query in core.due_queries(now):
            asked.append(now)
            core.on_snapshot(robot, query, mapper.snapshot(), now)  # nothing was missed
            core.on_query_done(robot, query, now)
        now = round(now + 0.05, 2)
    gaps = np.diff(asked)
    assert len(asked) >= 5 and all(b >= a for a, b in zip(gaps, gaps[1:], strict=False))
    assert gaps[-1] == pytest.approx(4.0, abs=0.06)  # up to the longest backoff (4 s here)
    assert registry.view("r1").state == "synced" and registry.view("r1").seq == 1
    assert counters.get("resyncs") == 1  # only the first sync: no forgery was taken


def test_later_versions_write_only_the_tiles_changed_since_the_last(setup) -> None:
    core, repo, registry, counters = setup
    mapper = archived_once(core)
    map_id = repo.maps()[0][0].map_id
    assert repo.get_version(map_id, 1) is not None
    rows = int(repo._writer.execute("SELECT count(*) FROM tiles").fetchone()[0])
    for step in range(1, 4):
        mapper.grid.apply_delta([(5, 5)], [step])  # one cell of one tile
        mapper.seq += 1
        delta, mapper.point = delta_since(
            mapper.grid, mapper.point, "r1", mapper.map_id, mapper.seq, mapper.seq
        )
        core.on_delta(delta, 10.0 * step)
        core.due_versions(10.0 * step)
        assert repo.get_map(map_id).current_version == 1 + step
        assert int(repo._writer.execute("SELECT count(*) FROM tiles").fetchone()[0]) == rows + step
        _, raster = repo.load_raster(map_id, 1 + step)
        assert np.array_equal(raster.state, raster_of(mapper.grid.dense()).state)
    assert counters.get("versions_written") == 4 and counters.get("versions_not_incremental") == 0
    # another writer moved the map on: the next version is written whole (against the
    # stored rows), and is right
    other = HistogramGrid()
    other.apply_delta([(300, 300)], [3])
    repo.write_version(
        NewVersion(map_id, "r1", "map", mapper.seq, 0, raster_of(other.dense()), mapper.map_id)
    )
    mapper.grid.apply_delta([(6, 6)], [9])
    mapper.seq += 1
    delta, mapper.point = delta_since(mapper.grid, mapper.point, "r1", mapper.map_id, mapper.seq, mapper.seq)
    core.on_delta(delta, 40.0)
    core.due_versions(40.0)
    assert counters.get("versions_not_incremental") == 1 and repo.get_map(map_id).current_version == 6
    _, raster = repo.load_raster(map_id, 6)
    assert np.array_equal(raster.state, raster_of(mapper.grid.dense()).state)
    repo.delete_map(map_id)
    mapper.grid.apply_delta([(7, 7)], [9])
    mapper.seq += 1
    delta, mapper.point = delta_since(mapper.grid, mapper.point, "r1", mapper.map_id, mapper.seq, mapper.seq)
    core.on_delta(delta, 50.0)
    core.due_versions(50.0)  # a deleted map is not archived again
    assert repo.get_map(map_id) is None


def test_live_bounds_and_regions_read_the_replica_without_copying_it(setup) -> None:
    from himm.mapping.grid import CellBounds

    core, repo, registry, counters = setup
    assert registry.live_bounds("r1") is None and registry.live_region("r1", lambda b, s: b) is None
    mapper = archived_once(core)
    box = CellBounds(-5, -7, 13, 4)
    for step in range(3):
        delta = mapper.delta()
        core.on_delta(delta, 1.0 + step)
        whole = registry.live("r1")
        assert whole is not None
        assert registry.live_bounds("r1") == (whole.raster.box, 0.1) == (mapper.grid.bounds(), 0.1)
        view, bounds, region = registry.live_region("r1", lambda b, s: box)
        assert bounds == whole.raster.box and view.generation == whole.view.generation
        assert region.box == box and np.array_equal(region.state, whole.raster.crop(box).state)


def test_an_item_that_fails_does_not_lose_the_rest_of_its_batch(setup, caplog) -> None:
    """The worker takes what came in one wake-up; one item that raises must not lose the
    snapshot or the query completion behind it (the robot would wait for an answer that
    never comes, and never resync)."""
    core, _, registry, counters = setup
    mapper = Mapper()
    mapper.delta()
    core.on_liveliness(ALIVE, True, 0.0)
    [(robot, query)] = core.due_queries(0.0)
    worker = ArchiveWorker(Bus(HimmSettings(zenoh_insecure=True), "archive"), core)  # never opened
    broken = SnapshotReply(robot, query, None)  # type: ignore[arg-type]
    with caplog.at_level(logging.ERROR, logger="himm.archive"):
        worker.handle_batch([broken, SnapshotReply(robot, query, mapper.snapshot()), QueryDone(robot, query)])
    assert counters.get("worker_errors") == 1 and "archive worker error" in caplog.text
    assert counters.get("resyncs") == 1 and not registry.entry(robot).replica.needs_snapshot
    assert registry.entry(robot).query_id is None  # answered and done: the next one can go out
