"""``himm bench scale``: what the mapper, the archive and the API cost as the map grows.

For each extent E (default 10, 100 and 1000 m) a synthetic map E x E m is built, fully
known (10 cm cells: 100 M cells and about 24 000 64 x 64-cell tiles at 1000 m; 3 % of the
cells hold a CV above 0, the rest are known free), through the grid's own
:meth:`~himm.mapping.grid.HistogramGrid.apply_delta`, a strip of tiles at a time. Then,
on that map, with the real code paths:

* ``scan_us`` and ``delta_us``: one 24-reading scan applied (``grid.apply``) and its
  delta built (:func:`himm.mapping.replica.delta_since`), as the mapper service does per
  scan: the course-like route of :mod:`.workload` (the same scans at every extent, in
  the middle of the map, applied once before the timed passes so no tile is created
  while timing); the median over passes of the mean per scan, in the thread's CPU time,
  the passes taking turns over the extents; ``delta_ratio`` is the median of the
  per-pass ratios of the largest extent's delta cost to the smallest's;
* ``first_version_s``: the archive core writing the map's first version whole
  (:class:`~himm_services.archive.replicas.ArchiveCore` on a SQLite repository, the
  map handed to its replica directly instead of through a snapshot);
* ``version_one_tile_ms``: then, per step, one delta of one cell through
  ``ArchiveCore.on_delta`` and the version it makes written (``due_versions``): wall
  time, the fsync included; ``version_rows_added`` is the tile rows each such version
  added (1 is the point);
* ``region_ms``: ``/cells`` of a 10 x 10 m region of the current version read from
  storage and encoded (``MapCache.region`` + ``images.region_json``, no tile cache);
  ``version_load_s``: the whole version decoded, for comparison (what a region used to cost);
* ``snapshot_s``, ``snapshot_bytes``, ``snapshot_messages``, ``replicate_s``: from
  ``himm_services.tools.bench.snapshots.measure_snapshot(extent_m)`` where that module
  exists (null otherwise, with a note).

Floors: the delta cost at the largest extent within 1.5 x of the smallest's; a version
with one changed tile of the largest map written in <= 50 ms; the largest map
replicated to a fresh replica in <= 10 s (when the snapshot figures are there).
"""

from __future__ import annotations

import importlib
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from himm.mapping.grid import HistogramGrid
from himm.mapping.kernels import TILE
from himm.mapping.replica import ReplicaState, delta_since
from himm.wire.messages import GridDelta
from himm_services.tools import progress
from himm_services.tools.bench import machine
from himm_services.tools.bench.workload import sonar_readings

EXTENTS_M = (10.0, 100.0, 1000.0)
FLOORS = {"delta_ratio_max": 1.5, "version_one_tile_ms_max": 50.0, "replicate_s_max": 10.0}
#: Share of a synthetic map's cells with a CV above 0 (the rest are known free).
OCCUPIED_SHARE = 0.03
ROBOT = "bench"
MAP_ID = "scale"
#: Centre of the synthetic maps [m]: the workload route's middle.
CENTRE = (7.0, 4.5)

_clock = time.thread_time


def synthetic_grid(extent_m: float, seed: int = 1) -> HistogramGrid:
    """A fully known ``extent_m`` x ``extent_m`` map centred on :data:`CENTRE`, built with
    ``apply_delta`` a strip of tiles (64 rows of cells) at a time; checkpointed after."""
    rng = np.random.default_rng(seed)
    grid0 = HistogramGrid()
    s = grid0.cell_size
    n = round(extent_m / s)
    ix0 = int(np.floor((CENTRE[0] - extent_m / 2) / s))
    iy0 = int(np.floor((CENTRE[1] - extent_m / 2) / s))
    side = -(-n // TILE) + 2
    grid = HistogramGrid(initial_tiles=side * side)
    xs = np.arange(ix0, ix0 + n, dtype=np.int64)
    for lo in range(0, n, TILE):
        rows = np.arange(iy0 + lo, iy0 + min(n, lo + TILE), dtype=np.int64)
        xy = np.empty((rows.size * n, 2), dtype=np.int64)
        xy[:, 0] = np.tile(xs, rows.size)
        xy[:, 1] = np.repeat(rows, n)
        values = np.zeros(xy.shape[0], dtype=np.int64)
        hot = rng.random(xy.shape[0]) < OCCUPIED_SHARE
        values[hot] = rng.integers(1, 16, int(hot.sum()))
        grid.apply_delta(xy, values)
    grid.checkpoint()
    return grid


class ScanPasses:
    """The mapper's per-scan work on one grid: the route's scans applied and their deltas
    built, one timed pass at a time (so passes on several grids can be interleaved)."""

    def __init__(self, grid: HistogramGrid, scans: int) -> None:
        x, y, t, r = sonar_readings(24 * scans)
        self.grid: HistogramGrid | None = grid
        self.batches = [
            (x[i : i + 24], y[i : i + 24], t[i : i + 24], r[i : i + 24]) for i in range(0, 24 * scans, 24)
        ]
        self.point = grid.checkpoint()
        self.seq = 0
        self.apply_us: list[float] = []
        self.delta_us: list[float] = []
        for scan in self.batches:  # the tiles the route needs exist before timing
            grid.apply(*scan)
            self.seq += 1
            _, self.point = delta_since(grid, self.point, ROBOT, MAP_ID, self.seq, self.seq)

    def run(self) -> None:
        """One timed pass: the mean CPU time per scan of the apply and of the delta [us]."""
        grid = self.grid
        assert grid is not None
        spent_apply = spent_delta = 0.0
        for scan in self.batches:
            t0 = _clock()
            grid.apply(*scan)
            t1 = _clock()
            self.seq += 1
            _, self.point = delta_since(grid, self.point, ROBOT, MAP_ID, self.seq, self.seq)
            t2 = _clock()
            spent_apply += t1 - t0
            spent_delta += t2 - t1
        self.apply_us.append(spent_apply / len(self.batches) * 1e6)
        self.delta_us.append(spent_delta / len(self.batches) * 1e6)


def archive_costs(grid: HistogramGrid, directory: Path, steps: int) -> dict[str, Any]:
    """The archive's figures on ``grid``: first version, versions with one changed tile,
    region reads (see the module docstring)."""
    from himm_services.archive import images
    from himm_services.archive.api.rendering import MapCache
    from himm_services.archive.replicas import ArchiveCore, ReplicaRegistry, archive_map_id
    from himm_services.archive.storage import SQLiteRepository
    from himm_services.runtime.bus import Counters

    repo = SQLiteRepository(directory / "archive.sqlite3")
    reader = SQLiteRepository(directory / "archive.sqlite3", tile_cache_mb=0)
    try:
        counters = Counters()
        core = ArchiveCore(ReplicaRegistry(), repo, counters, version_interval_s=1.0)
        entry = core._entry(ROBOT)
        replica = entry.replica  # handed the map directly: a snapshot is another bench's
        replica.grid, replica.map_id, replica.seq = grid, MAP_ID, 1
        replica.state, replica.last_stamp_ns = ReplicaState.SYNCED, 1
        t0 = time.perf_counter()
        core.due_versions(0.0)
        first_s = time.perf_counter() - t0
        map_id = archive_map_id(ROBOT, MAP_ID)
        bounds = grid.bounds()
        assert bounds is not None
        rng = np.random.default_rng(3)
        writes, added = [], []
        for step in range(1, steps + 1):
            rows_before = _tile_rows(repo)
            cell = [
                bounds.ix0 + int(rng.integers(bounds.width)),
                bounds.iy0 + int(rng.integers(bounds.height)),
            ]
            value = (grid.cv(*cell) + 1) % 16
            delta = GridDelta(
                robot_id=ROBOT,
                map_id=MAP_ID,
                seq=replica.seq + 1,
                stamp_ns=step,
                frame_id="map",
                cell_size_m=grid.cell_size,
                cells=np.array([cell], dtype=np.int32),
                values=np.array([value], dtype=np.uint8),
            )
            core.on_delta(delta, 10.0 * step)
            t0 = time.perf_counter()
            core.due_versions(10.0 * step)
            writes.append((time.perf_counter() - t0) * 1e3)
            added.append(_tile_rows(repo) - rows_before)
        record = repo.get_map(map_id)
        assert record is not None and counters.get("versions_written") == steps + 1
        cache = MapCache(reader, cache_mb=64)
        region_ms = []
        side = round(10.0 / grid.cell_size)
        for _ in range(7):
            ix = bounds.ix0 + int(rng.integers(max(1, bounds.width - side)))
            iy = bounds.iy0 + int(rng.integers(max(1, bounds.height - side)))
            box = type(bounds)(ix, iy, min(ix + side, bounds.ix1), min(iy + side, bounds.iy1))
            t0 = time.perf_counter()
            region = cache.region(map_id, record.current_version, box)
            images.region_json(region, {"map_id": map_id})
            region_ms.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        loaded = reader.load_raster(map_id, record.current_version)
        load_s = time.perf_counter() - t0
        assert loaded is not None and loaded[1].known_count() == loaded[0].known_cells
        return {
            "first_version_s": round(first_s, 3),
            "version_one_tile_ms": round(statistics.median(writes), 2),
            "version_one_tile_ms_max": round(max(writes), 2),
            "version_rows_added": max(added),
            "region_ms": round(statistics.median(region_ms), 2),
            "version_load_s": round(load_s, 3),
            "version_tiles": loaded[0].tiles,
        }
    finally:
        reader.close()
        repo.close()


def _tile_rows(repo: Any) -> int:
    return int(repo._writer.execute("SELECT count(*) FROM tiles").fetchone()[0])


SNAPSHOT_KEYS = ("snapshot_s", "snapshot_bytes", "snapshot_messages", "replicate_s")


def snapshot_measure() -> Callable[[float], dict[str, float]] | None:
    """``measure_snapshot`` of :mod:`himm_services.tools.bench.snapshots`, if it exists."""
    try:
        module = importlib.import_module("himm_services.tools.bench.snapshots")
    except ImportError:
        return None
    measure: Callable[[float], dict[str, float]] | None = getattr(module, "measure_snapshot", None)
    return measure


def run(
    extents: Sequence[float] = EXTENTS_M, scans: int = 1000, passes: int = 5, steps: int = 5
) -> dict[str, Any]:
    """Every figure at every extent (see the module docstring), with the floors. The
    timed scan passes take turns over the extents (pass 1 on each, pass 2 on each, ...),
    so a shared machine's load falls on all of them alike."""
    measure = snapshot_measure()
    rows: list[dict[str, Any]] = []
    runners: list[ScanPasses] = []
    for extent in progress.track(sorted(extents), len(extents), "maps built", "map"):
        t0 = time.perf_counter()
        grid = synthetic_grid(extent)
        build_s = time.perf_counter() - t0
        rows.append(
            {
                "extent_m": extent,
                "cells": int(round(extent / grid.cell_size) ** 2),
                "tiles": grid.tile_count,
                "build_s": round(build_s, 2),
            }
        )
        runners.append(ScanPasses(grid, scans))
    for _ in progress.track(range(passes), passes, "scan passes", "pass"):
        for runner in runners:
            runner.run()
    ratios = [b / a for a, b in zip(runners[0].delta_us, runners[-1].delta_us, strict=True) if a > 0]
    for row, runner in zip(rows, runners, strict=True):
        row["scan_us"] = round(statistics.median(runner.apply_us), 2)
        row["delta_us"] = round(statistics.median(runner.delta_us), 2)
        assert runner.grid is not None
        with tempfile.TemporaryDirectory(prefix="himm-bench-scale-") as tmp:
            row.update(archive_costs(runner.grid, Path(tmp), steps))
        runner.grid = None  # its memory back before the next map's archive figures
        snap = measure(row["extent_m"]) if measure is not None else {}
        for key in SNAPSHOT_KEYS:
            row[key] = snap.get(key)
    return _result(rows, measure is not None, scans, passes, steps, ratios)


def _result(
    rows: list[dict[str, Any]], snapshots: bool, scans: int, passes: int, steps: int, ratios: list[float]
) -> dict[str, Any]:
    small, large = rows[0], rows[-1]
    delta_ratio = statistics.median(ratios) if ratios else None
    replicate = large.get("replicate_s")
    met = {
        "delta_ratio": delta_ratio is not None and delta_ratio <= FLOORS["delta_ratio_max"],
        "version_one_tile": large["version_one_tile_ms"] <= FLOORS["version_one_tile_ms_max"],
        "replicate": None if replicate is None else bool(replicate <= FLOORS["replicate_s_max"]),
    }
    notes = []
    if not snapshots:
        notes.append(
            "snapshot figures null: himm_services.tools.bench.snapshots (measure_snapshot) "
            "is not on this branch"
        )
    return {
        "rows": rows,
        "delta_ratio": round(delta_ratio, 3) if delta_ratio is not None else None,
        "floors": {**FLOORS, "at_extent_m": large["extent_m"], "against_extent_m": small["extent_m"]},
        "floors_met": met,
        "all_floors_met": all(v is not False for v in met.values()),
        "scans": scans,
        "passes": passes,
        "version_steps": steps,
        "notes": notes,
        "machine": machine(load_average_1m=round(os.getloadavg()[0], 2)),
    }


def readme_section(result: dict[str, Any]) -> str:
    """The README's scale table for a result of :func:`run`."""
    from himm_services.tools.readme import markdown_table

    def cell(value: Any, fmt: str = "{}") -> str:
        return "n/a" if value is None else fmt.format(value)

    header = [
        "map explored",
        "tiles",
        "scan (apply)",
        "delta per scan",
        "version, 1 tile changed",
        "first version",
        "/cells 10 x 10 m",
        "whole version load",
        "snapshot",
        "replicate",
    ]
    rows = [
        [
            f"{r['extent_m']:g} x {r['extent_m']:g} m",
            r["tiles"],
            f"{r['scan_us']:.1f} us",
            f"{r['delta_us']:.1f} us",
            f"{r['version_one_tile_ms']:.1f} ms ({r['version_rows_added']} row)",
            f"{r['first_version_s']:.2f} s",
            f"{r['region_ms']:.1f} ms",
            f"{r['version_load_s']:.2f} s",
            cell(r.get("snapshot_s"), "{:.2f} s"),
            cell(r.get("replicate_s"), "{:.2f} s"),
        ]
        for r in result["rows"]
    ]
    met, floors = result["floors_met"], result["floors"]
    m = result["machine"]
    lines = [
        markdown_table(header, rows),
        f"Floors at {floors['at_extent_m']:g} m: delta per scan within {floors['delta_ratio_max']}x of "
        f"{floors['against_extent_m']:g} m's (measured {result['delta_ratio']}x): {met['delta_ratio']}; "
        f"a version with one changed tile in <= {floors['version_one_tile_ms_max']:g} ms: "
        f"{met['version_one_tile']}; replicated in <= {floors['replicate_s_max']:g} s: "
        f"{cell(met['replicate'])}.",
        "",
        f"`himm bench scale` on {m['cpus']} CPUs (load average {m['load_average_1m']}), "
        f"Python {m['python']}, numba {m['numba']}.",
    ]
    lines += [f"Note: {n}." for n in result["notes"]]
    return "\n".join(lines) + "\n"
