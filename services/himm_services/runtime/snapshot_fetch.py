"""Fetching a robot's grid snapshot from its mapper: one query, many chunk replies.

The mapper answers a get on ``himm/{robot}/grid/snapshot`` (or, numbered as the
coalesced delta stream, ``himm/{robot}/grid/coalesced/snapshot``) with the chunks of one
snapshot (:class:`~himm.wire.messages.GridSnapshot`, each < 1 MiB); a
:class:`~himm.mapping.snapshots.SnapshotAssembler` checks them and puts them back
together. Blocking (up to the query's timeout): call it on a helper thread, never on a
zenoh callback or a service's own loop. What went wrong is counted on the bus:
``snapshot_chunks_rejected_<reason>``, ``snapshots_incomplete`` (a query ended before
its snapshot was whole).
"""

from __future__ import annotations

import time

from himm.mapping.snapshots import DEFAULT_MAX_TILES, Snapshot, SnapshotAssembler
from himm.wire import keys
from himm.wire.messages import GridSnapshot
from himm_services.runtime.bus import Bus

#: Longest a snapshot query may take [s]: a 1 km square map fully known at 10 cm cells
#: is ~100 MB (~110 chunks), a few seconds on a LAN; a slow link needs more.
SNAPSHOT_TIMEOUT_S = 30.0


def fetch_snapshot(
    bus: Bus,
    robot: str,
    *,
    timeout_s: float = SNAPSHOT_TIMEOUT_S,
    max_tiles: int = DEFAULT_MAX_TILES,
    coalesced: bool = False,
) -> Snapshot | None:
    """The first snapshot of ``robot`` that arrives whole, or None (none answered, or
    none was complete and consistent when the query ended); numbered as the coalesced
    delta stream if ``coalesced``, else as the scan stream."""
    assembler = SnapshotAssembler(robot, max_tiles=max_tiles)
    key = keys.grid_coalesced_snapshot_key(robot) if coalesced else keys.grid_snapshot_key(robot)
    found = None
    try:
        for chunk in bus.get(key, GridSnapshot, timeout=timeout_s):
            found = assembler.add(chunk, time.monotonic())
            if found is not None:
                break
    finally:
        count_assembly(bus, assembler)
    return found


def count_assembly(bus: Bus, assembler: SnapshotAssembler) -> None:
    """Add what ``assembler`` refused or left unfinished to the bus's counters."""
    for reason, n in assembler.counters.rejected.items():
        bus.counters.add(f"snapshot_chunks_rejected_{reason}", n)
    assembler.abandon_all()  # counted among the abandoned
    incomplete = assembler.counters.snapshots_abandoned
    if incomplete:
        bus.counters.add("snapshots_incomplete", incomplete)
