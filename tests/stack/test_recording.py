"""Record a live run of the real stack, replay it into a fresh mapper, get the same map back."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from stack_support import CORE_SERVICES, busy_cores, client_settings, stack_config

from himm.mapping.certainty import HimmParams
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import GridReplica
from himm.mapping.snapshots import Snapshot, SnapshotAssembler
from himm.wire import codec, keys
from himm.wire.messages import GridDelta, GridSnapshot, SonarScan
from himm_services.runtime.bus import Bus, Inbound, Inbox
from himm_services.runtime.snapshot_fetch import fetch_snapshot
from himm_services.tools.recorder import DEFAULT_REPLAY_TOPICS, read_recording, record, replay
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow


def snapshot(bus: Bus) -> Snapshot | None:
    return fetch_snapshot(bus, "r1", timeout_s=5.0)


def sorted_cells(cells: np.ndarray, values: np.ndarray) -> list[tuple[int, int, int]]:
    return sorted((int(x), int(y), int(v)) for (x, y), v in zip(cells, values, strict=True))


def test_a_recorded_run_replays_into_a_fresh_mapper_and_rebuilds_its_map(tmp_path: Path) -> None:
    with busy_cores():  # issue 14: it recorded no snapshot on a loaded 2-core machine
        _record_and_replay(tmp_path)


def _record_and_replay(tmp_path: Path) -> None:
    run = stack_config(tmp_path / "run", course="fig4")
    supervisor = Supervisor(run, services=CORE_SERVICES, log_dir=tmp_path)
    supervisor.start()
    path = tmp_path / "fig4.mcap"
    try:
        with Bus(client_settings(run), "recorder") as bus:
            # Start once the robot drives (cold numba caches make a first start slow).
            commands: Inbox[Inbound] = Inbox()
            bus.subscribe(keys.drive_cmd_key("r1"), "drive_cmd", commands)
            assert commands.take(timeout=90) is not None, "the stack never commanded the robot"
            time.sleep(2.0)  # the other services may still be compiling, starving the gateways
            summary = record(bus, path, "r1", duration_s=6.0)
    finally:
        supervisor.stop()
    # 6 s hold ~37 scans and 150 odometry messages; a loaded CI machine delivers fewer.
    assert summary.messages["sonar_scan"] >= 10 and summary.messages["odometry"] >= 50
    assert summary.messages["grid_delta"] >= 10 and summary.messages["drive_cmd"] >= 10

    # The recording holds the mapper's snapshot at its start: with the recorded deltas it
    # is the map at any instant, no gap in between.
    assert summary.messages["grid_snapshot"] == 1  # a small map: one chunk
    with path.open("rb") as stream:
        map_samples = read_recording(stream, ["grid_snapshot", "grid_delta"])
    replica, assembler = GridReplica("r1"), SnapshotAssembler("r1")
    deltas = [codec.decode(s.payload, GridDelta) for s in map_samples if s.topic == "grid_delta"]
    for sample in map_samples:
        if sample.topic == "grid_snapshot":
            whole = assembler.add(codec.decode(sample.payload, GridSnapshot), 0.0)
            assert whole is not None
            replica.on_snapshot(whole)
        else:
            replica.on_delta(codec.decode(sample.payload, GridDelta))
    assert not replica.needs_snapshot and replica.counters.gaps == 0 and replica.seq == deltas[-1].seq

    with path.open("rb") as stream:
        samples = read_recording(stream, DEFAULT_REPLAY_TOPICS)
    scans = [codec.decode(s.payload, SonarScan) for s in samples if s.topic == "sonar_scan"]
    expected = HistogramGrid(HimmParams())  # the map the recorded scans imply, by the same core
    for scan in scans:
        expected.apply(scan.x_m, scan.y_m, scan.theta_rad, scan.range_m)

    fresh = stack_config(tmp_path / "fresh", course="fig4")
    supervisor = Supervisor(fresh, services=("router", "mapper"), log_dir=tmp_path / "fresh")
    supervisor.start()
    try:
        with Bus(client_settings(fresh, "replay"), "replay") as bus:
            deadline = time.monotonic() + 30
            while snapshot(bus) is None and time.monotonic() < deadline:
                time.sleep(0.2)
            replayed = replay(bus, samples, speed=3.0)
            assert replayed.messages["sonar_scan"] == len(scans)
            deadline = time.monotonic() + 10
            while (snap := snapshot(bus)) is None or snap.seq < len(scans):
                assert time.monotonic() < deadline, f"the mapper applied {snap and snap.seq} of {len(scans)}"
                time.sleep(0.1)
    finally:
        supervisor.stop()
    assert snap.seq == len(scans)
    assert sorted_cells(*snap.grid().known_cells()) == sorted_cells(*expected.known_cells())
    assert snap.cells > 500  # a real map, not two empty ones
