"""Snapshot transport at scale: a fully known square map, chunked, served and replicated.

:func:`measure_snapshot` builds a synthetic fully known map of ``extent_m`` x
``extent_m`` metres at 10 cm cells (every cell a random CV, from a fixed seed: the
worst case, nothing to leave out), and measures

* ``snapshot_s``: building its chunk sequence as the mapper does for a query
  (:func:`~himm.mapping.snapshots.snapshot_of`, :func:`~himm.mapping.snapshots.snapshot_chunks`
  and the encoding of every chunk) [s];
* ``snapshot_bytes`` and ``snapshot_messages``: the encoded chunks' total size and
  count;
* ``replicate_s``: a fresh replica's fetch over the bus, from its query to its grid
  swapped in (:func:`~himm_services.runtime.snapshot_fetch.fetch_snapshot` and
  :meth:`~himm.mapping.replica.GridReplica.on_snapshot`) [s]. The bus is real: a
  ``himm service router`` process on loopback, secured as ``himm up`` runs it (mutual
  TLS, access control), and a serving process that holds the same map in the mapper
  service's own :class:`~himm_services.mapper.service.Mapper` and answers with its
  ``on_query``. The replica is checked identical to the source; a mismatch raises.

``python -m himm_services.tools.bench.snapshots [EXTENT_M ...]`` prints the figures as
JSON (default: 10, 100 and 1000 m). The issue's floor: a 1000 m map replicates in
<= 10 s (:data:`FLOOR_REPLICATE_S`).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import zenoh

from himm.mapping.certainty import HimmParams
from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import GridReplica
from himm.mapping.snapshots import Snapshot, same_tiles, snapshot_chunks, snapshot_of
from himm.mapping.streams import DeltaStream
from himm.wire import codec, keys
from himm.wire.messages import SNAPSHOT_TILE
from himm_services.mapper.service import Mapper, MapperSettings
from himm_services.runtime.bus import Bus, Inbox
from himm_services.runtime.snapshot_fetch import fetch_snapshot
from himm_services.tools.stack import StackConfig
from himm_services.tools.up import Supervisor, free_port

#: The issue's floor: a fully known 1000 m square map replicates in this long [s].
FLOOR_REPLICATE_S = 10.0
CELL_SIZE_M = 0.1
ROBOT = "r1"
_SEED = 17
_MODULE = "himm_services.tools.bench.snapshots"  # the serving process runs this module


def synthetic_grid(width_m: float, height_m: float, seed: int = _SEED) -> HistogramGrid:
    """A grid whose every cell of ``[0, width_m) x [0, height_m)`` is known with a random
    CV (seeded), built tile by tile (seconds for a 1 km square, not minutes)."""
    nx, ny = math.ceil(width_m / CELL_SIZE_M), math.ceil(height_m / CELL_SIZE_M)
    tx, ty = math.ceil(nx / SNAPSHOT_TILE), math.ceil(ny / SNAPSHOT_TILE)
    grid = HistogramGrid(HimmParams(cell_size=CELL_SIZE_M))
    rng = np.random.default_rng(seed)
    lx = np.arange(SNAPSHOT_TILE)
    for row in range(ty):  # one row of tiles at a time: bounded scratch memory
        tiles = np.stack([np.arange(tx), np.full(tx, row)], axis=1)
        states = rng.integers(1, 17, (tx, SNAPSHOT_TILE, SNAPSHOT_TILE), dtype=np.uint8)
        inside_x = (tiles[:, 0, None] * SNAPSHOT_TILE + lx[None, :]) < nx  # (tx, 64) over lx
        inside_y = (row * SNAPSHOT_TILE + lx) < ny  # (64,) over ly
        states *= (inside_y[None, :, None] & inside_x[:, None, :]).astype(np.uint8)
        grid.put_tiles(tiles, states)
    return grid


def serve(settings: dict[str, Any], width_m: float, height_m: float) -> None:
    """The serving process: the mapper service's Mapper holding the synthetic map, answering
    snapshot queries with its own on_query until it is terminated. Its liveliness token
    (declared once the map is built and the queryable is up) says it is ready."""
    mapper_settings = MapperSettings(**{**settings, "robots": [ROBOT], "cell_size_m": CELL_SIZE_M})
    grid = synthetic_grid(width_m, height_m)
    with Bus(mapper_settings, "mapper") as bus:
        mapper = Mapper(mapper_settings, bus)
        mapper.map_id = "bench"
        state = mapper.maps[ROBOT]
        state.grid = grid
        state.scan_stream = DeltaStream(grid, ROBOT, mapper.map_id)
        state.scan_stream.next_delta(0)  # seq 1 (nothing changed since the map was built)
        queries: Inbox[zenoh.Query] = Inbox(maxlen=16)
        bus.queryable(keys.grid_snapshot_key("*"), queries)  # type: ignore[arg-type]
        bus.liveliness_token(ROBOT)
        while True:
            query = queries.take(timeout=1.0)
            if query is not None:
                mapper.on_query(query)


@dataclass(frozen=True)
class ServedMap:
    """A router and a serving process: the stack's config (clients join with
    ``config.client_settings()``) and the serving process."""

    config: StackConfig
    server: subprocess.Popen[bytes]


@contextmanager
def served_map(width_m: float, height_m: float) -> Iterator[ServedMap]:
    """A secured router on loopback and a serving process holding the synthetic map."""
    with tempfile.TemporaryDirectory(prefix="himm-bench-snapshots-") as data_dir:
        config = StackConfig(
            zenoh_endpoint=f"tcp/127.0.0.1:{free_port()}", data_dir=data_dir, api_token="bench"
        )
        supervisor = Supervisor(config, services=("router",), restart=False)
        supervisor.start()
        settings = json.dumps(config.client_settings("mapper").model_dump(mode="json"))
        command = [sys.executable, "-m", _MODULE, "--serve", settings, str(width_m), str(height_m)]
        server = subprocess.Popen(command, stdin=subprocess.DEVNULL)
        try:
            yield ServedMap(config, server)
        finally:
            server.terminate()
            try:
                server.wait(30)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait(5)
            supervisor.stop()


def replicate(served: ServedMap) -> tuple[GridReplica, float]:
    """A fresh replica of the served map over the bus, and how long it took [s] (from
    its query to its grid swapped in; the session is opened before the clock starts)."""
    with Bus(served.config.client_settings("monitor"), "monitor") as bus:
        replica = GridReplica(ROBOT)
        deadline = time.monotonic() + 300  # the server builds its map first (seconds)
        while not bus.alive(keys.alive_key(ROBOT, "mapper"), timeout=1.0):  # the server is ready
            if served.server.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the serving process never joined the bus ({served.server.returncode})")
        started = time.perf_counter()
        snapshot = fetch_snapshot(bus, ROBOT)
        if snapshot is None:
            raise RuntimeError(f"no whole snapshot came: {bus.counters.snapshot()}")
        replica.on_snapshot(snapshot)
        return replica, time.perf_counter() - started


def _chunk_sequence(grid: HistogramGrid) -> tuple[Snapshot, list[bytes], float]:
    started = time.perf_counter()
    snapshot = snapshot_of(grid, ROBOT, "bench", 1, 0)
    encoded = [codec.encode(chunk) for chunk in snapshot_chunks(snapshot, snapshot_id=1)]
    return snapshot, encoded, time.perf_counter() - started


def measure_snapshot(extent_m: float) -> dict[str, float]:
    """Figures of a fully known ``extent_m`` x ``extent_m`` map (see the module docstring)."""
    grid = synthetic_grid(extent_m, extent_m)
    source, encoded, snapshot_s = _chunk_sequence(grid)
    with served_map(extent_m, extent_m) as served:
        replica, replicate_s = replicate(served)
    assert replica.grid is not None
    copy = snapshot_of(replica.grid, ROBOT, "bench", 1, 0)
    if not same_tiles(copy, source):
        raise RuntimeError(f"the replica of the {extent_m} m map differs from the source")
    return {
        "snapshot_s": round(snapshot_s, 4),
        "snapshot_bytes": float(sum(len(e) for e in encoded)),
        "snapshot_messages": float(len(encoded)),
        "replicate_s": round(replicate_s, 4),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("extents", nargs="*", type=float, default=[10.0, 100.0, 1000.0], help="map sides [m]")
    parser.add_argument(
        "--json", action="store_true", help="print JSON (always; for symmetry with himm bench)"
    )
    parser.add_argument("--serve", metavar="SETTINGS_JSON", help=argparse.SUPPRESS)  # the serving process
    args = parser.parse_args(argv)
    if args.serve is not None:
        width_m, height_m = args.extents
        serve(json.loads(args.serve), width_m, height_m)
        return 0
    results = {f"{extent:g}": measure_snapshot(extent) for extent in args.extents}
    floor = results.get("1000")
    print(
        json.dumps(
            {
                "snapshots": results,
                "floor_replicate_s_1000m": FLOOR_REPLICATE_S,
                "meets_floor": None if floor is None else floor["replicate_s"] <= FLOOR_REPLICATE_S,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
