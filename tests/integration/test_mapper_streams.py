"""The mapper's two delta streams on a real bus: a delta per scan, and the coalesced one."""

from __future__ import annotations

import threading
import time

import numpy as np

from archive_support import wait_for
from conftest import free_port
from himm.mapping.grid import HistogramGrid
from himm.wire import codec, keys
from himm.wire.messages import GridDelta, SonarScan
from himm_services.mapper.service import COALESCED_HEARTBEAT_S, Mapper, MapperSettings
from himm_services.runtime.bus import Bus, Inbound, Inbox
from himm_services.runtime.settings import HimmSettings
from himm_services.runtime.snapshot_fetch import fetch_snapshot

SCANS = 12


def _scan(seq: int, rng: np.random.Generator) -> Inbound:
    n = 24
    scan = SonarScan(
        "r1",
        seq,
        seq * 160_000_000,
        "map",
        np.arange(n, dtype=np.uint8),
        rng.uniform(0.3, 2.5, n),
        np.full(n, seq * 160_000_000, dtype=np.int64),
        rng.uniform(-1, 1, n),
        rng.uniform(-1, 1, n),
        rng.uniform(-np.pi, np.pi, n),
    )
    return Inbound("sonar_scan", keys.sonar_scan_key("r1"), codec.encode(scan), time.monotonic_ns())


def test_the_coalesced_stream_carries_what_the_scan_deltas_changed_once_a_period() -> None:
    port = free_port()
    settings = MapperSettings(
        zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{port}"], zenoh_insecure=True, robots=["r1"]
    )
    client = HimmSettings(zenoh_mode="peer", zenoh_connect=[f"tcp/127.0.0.1:{port}"], zenoh_insecure=True)
    with Bus(settings, "mapper") as bus, Bus(client, "monitor") as listener:
        mapper = Mapper(settings, bus)
        queries: Inbox = Inbox()
        bus.queryable(keys.grid_snapshot_key("*"), queries)
        bus.queryable(keys.grid_coalesced_snapshot_key("*"), queries)
        stop = threading.Event()

        def answer() -> None:
            while not stop.is_set():
                if (query := queries.take(timeout=0.05)) is not None:
                    mapper.on_query(query)

        server = threading.Thread(target=answer, daemon=True)
        server.start()
        heard: dict[str, list[GridDelta]] = {"grid_delta": [], "grid_coalesced_delta": []}

        def on_delta(inbound: Inbound) -> None:
            heard[inbound.topic].append(codec.decode(inbound.payload, GridDelta))

        listener.subscribe(keys.grid_delta_key("r1"), "grid_delta", on_delta)
        listener.subscribe(keys.grid_coalesced_delta_key("r1"), "grid_coalesced_delta", on_delta)
        # Both subscriptions reach the mapper's session before anything is put.
        assert wait_for(lambda: fetch_snapshot(listener, "r1", timeout_s=2.0) is not None, timeout=20.0)
        try:
            # the periods below counted from the stream's start, on the test's own clock
            t0 = mapper.maps["r1"].coalesced_at
            mapper.coalesce(t0)  # nothing changed yet: no delta
            rng = np.random.default_rng(7)
            for seq in range(1, SCANS + 1):
                mapper.on_scan(_scan(seq, rng))
                # One delta in flight at a time: the flow drops rather than blocks (zenoh's
                # DROP), and a burst on a loaded machine can overrun the link's queue.
                assert wait_for(lambda n=seq: len(heard["grid_delta"]) == n, timeout=20.0)
            mapper.coalesce(t0 + 0.4)
            assert wait_for(
                lambda: len(heard["grid_delta"]) == SCANS and bool(heard["grid_coalesced_delta"]),
                timeout=20.0,
            )
            scans, (merged,) = list(heard["grid_delta"]), list(heard["grid_coalesced_delta"])
            mapper.coalesce(t0 + 0.8)  # nothing changed since: no delta ...
            mapper.on_scan(_scan(SCANS + 1, rng))
            mapper.coalesce(t0 + 1.2)  # ... so the next one is seq 2, in order after it
            # Nothing changes for COALESCED_HEARTBEAT_S: an empty delta says so (seq 3).
            mapper.coalesce(t0 + 1.2 + COALESCED_HEARTBEAT_S - 0.1)
            mapper.coalesce(t0 + 1.2 + COALESCED_HEARTBEAT_S)
            assert wait_for(lambda: len(heard["grid_coalesced_delta"]) == 3, timeout=20.0)
            assert [d.seq for d in heard["grid_coalesced_delta"]] == [1, 2, 3]
            assert len(heard["grid_coalesced_delta"][2].values) == 0
            assert [d.seq for d in scans] == list(range(1, SCANS + 1))
            assert (
                merged.seq == 1 and merged.map_id == mapper.map_id and merged.stamp_ns == scans[-1].stamp_ns
            )
            # The coalesced delta is every scan delta applied in turn, cell for cell.
            from_scans, from_merged = HistogramGrid(), HistogramGrid()
            for d in scans:
                from_scans.apply_delta(d.cells, d.values)
            from_merged.apply_delta(merged.cells, merged.values)
            assert from_merged.same_as(from_scans)
            assert len(merged.values) < sum(len(d.values) for d in scans)  # cells seen twice, sent once
            # Each snapshot is numbered as its stream.
            coalesced = fetch_snapshot(listener, "r1", timeout_s=10.0, coalesced=True)
            per_scan = fetch_snapshot(listener, "r1", timeout_s=10.0)
            assert coalesced is not None and per_scan is not None
            assert (coalesced.seq, per_scan.seq) == (3, SCANS + 1)
            assert coalesced.grid().same_as(mapper.maps["r1"].grid) and per_scan.grid().same_as(
                coalesced.grid()
            )
        finally:
            stop.set()
            server.join(timeout=5)
