"""``himm bench mapper``: throughput of the compiled HIMM kernel against its speed limit.

Figures (all on the course-like workload of :mod:`himm_services.tools.bench.workload`,
10 cm cells, one core):

* ``batch_readings_per_s``: readings per second applied in large batches;
* ``loop_readings_per_s``: the same readings through the minimal numba loop of
  :mod:`himm_services.tools.bench.walk` (the same walk and rule on one dense array,
  nothing else): the speed limit of the walk on this machine;
* ``batch_vs_loop``: batch rate / loop rate, the median over interleaved pairs of runs
  (kernel, loop, kernel, loop, ...), so both see the same load;
* ``scan_readings_per_s``: readings per second applying one 24-reading scan per call,
  the way the mapper service applies a scan as it arrives (each scan its own arrays, cut
  before the clock starts; the heap made so far frozen, as the service freezes it once
  set up), and ``scan_vs_loop`` it over
  the loop's batch rate (the per-call cost is what is lost);
* ``reference_readings_per_s``: the plain-Python reference on the same readings;
* ``speedup_vs_reference``: batch rate / reference rate, measured in the same run;
* ``compile_s``: time to first result in a fresh process with a cold and a warm
  numba cache.

Times are the benchmark thread's CPU time (``time.thread_time``): on a shared machine the
time spent waiting for a core does not count, what the others' load does to the caches
still does. Rates are the median of the runs (the best is reported too); absolute rates
on a shared machine are noisy, the ratios much less so. ``loop_grid_identical`` and
``reference_grid_identical`` say the kernel's grid equals the loop's and the
reference's, cell for cell.
"""

from __future__ import annotations

import gc
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

import numpy as np

from himm.mapping.certainty import HimmParams
from himm.mapping.grid import CellBounds, HistogramGrid
from himm.mapping.reference import ReferenceGrid
from himm_services.tools import progress
from himm_services.tools.bench import machine
from himm_services.tools.bench.walk import DenseWalk
from himm_services.tools.bench.workload import sonar_readings

FLOORS = {
    "batch_readings_per_s": 8e6,
    "batch_vs_loop": 0.70,
    "scan_readings_per_s": 6e6,
    "speedup_vs_reference": 30.0,
}

#: The clock of the rates [s]: this thread's CPU time.
_clock = time.thread_time

_FIRST_RESULT = (
    "import time; t0 = time.perf_counter(); "
    "from himm.mapping.grid import HistogramGrid; g = HistogramGrid(); "
    "g.apply([0.05], [0.05], [0.0], [1.0]); g.changes_since(0); "
    "print(time.perf_counter() - t0)"
)


def _rates(run: Any, n: int, repeat: int) -> tuple[float, float]:
    """(median, best) of n / seconds over ``repeat`` calls of ``run()``."""
    rates = []
    for _ in range(repeat):
        t0 = _clock()
        run()
        rates.append(n / (_clock() - t0))
    return statistics.median(rates), max(rates)


def _time_to_first_result(cache_dir: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    done = subprocess.run(
        [sys.executable, "-c", _FIRST_RESULT], env=env, capture_output=True, text=True, check=True
    )
    return float(done.stdout.strip().splitlines()[-1])


def _interleaved(kernel: Any, loop: Any, reset: Any, n: int, pairs: int) -> tuple[list[float], ...]:
    """Rates [readings/s] of ``kernel()`` and ``loop()`` run in turn ``pairs`` times
    (``reset()`` before each loop, untimed), and the ratio kernel / loop of each pair."""
    kernel_rates, loop_rates, ratios = [], [], []
    for _ in range(pairs):
        t0 = _clock()
        kernel()
        t_kernel = _clock() - t0
        reset()
        t0 = _clock()
        loop()
        t_loop = _clock() - t0
        kernel_rates.append(n / t_kernel)
        loop_rates.append(n / t_loop)
        ratios.append(t_loop / t_kernel)
    return kernel_rates, loop_rates, ratios


def run(
    readings: int = 1_000_000, scan_readings: int = 240_000, reference_readings: int = 24_000, repeat: int = 5
) -> dict[str, Any]:
    """Measure and return the figures as a JSON-ready dict.

    Args:
        readings: readings of the batch workload.
        scan_readings: readings applied one 24-reading scan per call.
        reference_readings: readings through the plain-Python reference.
        repeat: runs per figure (the kernel and the loop: ``3 * repeat`` interleaved pairs).
    """
    with progress.bar(5, "bench mapper", unit="step") as bar:
        x, y, theta, r = sonar_readings(readings)
        HistogramGrid().apply(x[:48], y[:48], theta[:48], r[:48])  # compile (or load the cache)
        walk = DenseWalk(x, y, HimmParams())
        walk.apply(x[:48], y[:48], theta[:48], r[:48])

        bar.update(1)

        def loop() -> None:
            walk.apply(x, y, theta, r)

        def kernel() -> None:
            HistogramGrid().apply(x, y, theta, r)

        kernel_rates, loop_rates, ratios = _interleaved(
            kernel, loop, lambda: walk.states.fill(0), readings, 3 * repeat
        )
        walk.states.fill(0)
        loop()
        grid = HistogramGrid()
        grid.apply(x, y, theta, r)
        box = CellBounds(walk.ix0, walk.iy0, walk.ix0 + walk.width, walk.iy0 + walk.height)
        dense = grid.dense(box)
        states = np.where(dense.known, dense.cv.astype(np.int64) + 1, 0)
        loop_identical = bool(np.array_equal(states, walk.states))
        bar.update(1)

        # Cut before the clock starts: the mapper gets each scan as arrays of its own (four
        # slices a call, ~0.6 us of ~4, would time this loop rather than the call).
        scans = [
            (x[lo : lo + 24], y[lo : lo + 24], theta[lo : lo + 24], r[lo : lo + 24])
            for lo in range(0, scan_readings, 24)
        ]

        def per_scan() -> None:
            grid = HistogramGrid()
            for sx, sy, st, sr in scans:
                grid.apply(sx, sy, st, sr)

        # As the mapper service runs its scans: with what was made at start moved out of
        # the cyclic collector's sight (Runtime.settled), so that a collection during the
        # loop does not walk numba's ~10^5 objects (a full one takes ~50 ms here).
        gc.collect()
        gc.freeze()
        try:
            scan, scan_best = _rates(per_scan, scan_readings, repeat)
        finally:
            gc.unfreeze()
        bar.update(1)

        sub = slice(0, reference_readings)
        reference, reference_best = _rates(
            lambda: ReferenceGrid().apply(x[sub], y[sub], theta[sub], r[sub]),
            reference_readings,
            max(1, repeat // 2),
        )
        compiled, ref = HistogramGrid(), ReferenceGrid()
        compiled.apply(x[sub], y[sub], theta[sub], r[sub])
        ref.apply(x[sub], y[sub], theta[sub], r[sub])
        xy, cv = compiled.known_cells()
        identical = dict(ref.cells) == {(int(a), int(b)): int(c) for (a, b), c in zip(xy, cv, strict=True)}
        bar.update(1)

        with tempfile.TemporaryDirectory(prefix="himm-numba-") as cache_dir:
            cold = _time_to_first_result(cache_dir)
            warm = _time_to_first_result(cache_dir)
        bar.update(1)

    batch = statistics.median(kernel_rates)
    loop_rate = statistics.median(loop_rates)
    figures = {
        "batch_readings_per_s": round(batch),
        "batch_readings_per_s_best": round(max(kernel_rates)),
        "loop_readings_per_s": round(loop_rate),
        "loop_readings_per_s_best": round(max(loop_rates)),
        "batch_vs_loop": round(statistics.median(ratios), 3),
        "batch_vs_loop_best": round(max(kernel_rates) / max(loop_rates), 3),
        "scan_readings_per_s": round(scan),
        "scan_readings_per_s_best": round(scan_best),
        "scan_vs_loop": round(scan / loop_rate, 3),
        "reference_readings_per_s": round(reference),
        "reference_readings_per_s_best": round(reference_best),
        "speedup_vs_reference": round(batch / reference, 1),
    }
    return {
        "benchmark": "mapper",
        "workload": {
            "readings": readings,
            "scan_readings": scan_readings,
            "reference_readings": reference_readings,
            "cell_size_m": 0.10,
            "no_echo_share": round(float(np.isinf(r).mean()), 3),
            "mean_echo_range_m": round(float(r[np.isfinite(r)].mean()), 3),
            "repeat": repeat,
            "loop_pairs": len(ratios),
            "clock": "thread CPU time",
        },
        **figures,
        "loop_grid_identical": loop_identical,
        "reference_grid_identical": identical,
        "compile_s": {"cold_cache": round(cold, 3), "warm_cache": round(warm, 3)},
        "floors": FLOORS,
        "meets_floors": all(figures[k] >= v for k, v in FLOORS.items()) and identical and loop_identical,
        "machine": machine(load_average_1m=round(os.getloadavg()[0], 2)),
    }


def readme_section(result: dict[str, Any]) -> str:
    """The README's mapper-benchmark table for a result of :func:`run`."""
    from himm_services.tools.readme import markdown_table

    floors = result["floors"]
    rows = [
        [
            "compiled, large batches",
            f"{result['batch_readings_per_s'] / 1e6:.2f} M/s",
            f">= {floors['batch_readings_per_s'] / 1e6:.0f} M/s",
        ],
        [
            "minimal numba loop, same walk and rule on a dense array (the limit)",
            f"{result['loop_readings_per_s'] / 1e6:.2f} M/s",
            "",
        ],
        [
            "large batches / minimal loop (same run, interleaved)",
            f"{result['batch_vs_loop']:.0%}",
            f">= {floors['batch_vs_loop']:.0%}",
        ],
        [
            "compiled, one 24-reading scan per call",
            f"{result['scan_readings_per_s'] / 1e6:.2f} M/s ({result['scan_vs_loop']:.0%} of the loop)",
            f">= {floors['scan_readings_per_s'] / 1e6:.0f} M/s",
        ],
        ["plain-Python reference", f"{result['reference_readings_per_s'] / 1e3:.0f} k/s", ""],
        [
            "speed-up over the reference",
            f"{result['speedup_vs_reference']}x",
            f">= {floors['speedup_vs_reference']:.0f}x",
        ],
        [
            "compile, cold / warm cache",
            f"{result['compile_s']['cold_cache']} s / {result['compile_s']['warm_cache']} s",
            "",
        ],
    ]
    m = result["machine"]
    return (
        markdown_table(["HIMM mapper (10 cm cells, one core)", "measured", "floor"], rows)
        + f"\n`himm bench mapper` on {m['cpus']} CPUs (load average {m['load_average_1m']}), "
        f"Python {m['python']}, numba {m['numba']}; grids identical to the loop's: "
        f"{result['loop_grid_identical']}, to the reference's: {result['reference_grid_identical']}. "
        f"Floors met: {result['meets_floors']}.\n"
    )
