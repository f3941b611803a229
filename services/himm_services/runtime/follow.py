"""Grid replicas kept from the bus, for the processes that watch the maps (monitor, Foxglove
bridge, the ROS 2 bridge).

Deltas are applied on the caller's thread as they are handed in; when a replica wants a
snapshot (at start, after a gap, on a new map id, or when a delta far ahead says it may
have fallen behind) it is fetched from the mapper's queryable and put together from its
chunks on a helper thread (a zenoh get blocks up to its timeout) and offered whole at
the next :meth:`GridFollower.poll`; the deltas that arrive meanwhile wait in the
replica's buffer.
"""

from __future__ import annotations

import threading
import time

from himm.mapping.replica import DeltaOutcome, GridReplica
from himm.mapping.snapshots import Snapshot
from himm.wire.messages import GridDelta
from himm_services.runtime.bus import Bus, Inbox
from himm_services.runtime.snapshot_fetch import fetch_snapshot


class GridFollower:
    """Replicas of the grids of the robots seen so far.

    Args:
        bus: where deltas come from and snapshots are asked for.
        retry_s: interval between snapshot queries while a replica waits for one [s].
    """

    def __init__(self, bus: Bus, retry_s: float = 1.0) -> None:
        self.bus = bus
        self.retry_s = retry_s
        self.replicas: dict[str, GridReplica] = {}
        self._asked: dict[str, float] = {}
        self._snapshots: Inbox[Snapshot] = Inbox(maxlen=8)
        self._fetching: set[str] = set()

    def replica(self, robot: str) -> GridReplica:
        if robot not in self.replicas:
            self.replicas[robot] = GridReplica(robot)
        return self.replicas[robot]

    def on_delta(self, delta: GridDelta) -> DeltaOutcome:
        return self.replica(delta.robot_id).on_delta(delta)

    def poll(self) -> list[str]:
        """Apply the snapshots that arrived, ask for the ones needed; the robots resynced."""
        resynced = []
        while (snapshot := self._snapshots.take(timeout=0)) is not None:
            replica = self.replicas.get(snapshot.robot_id)
            # A late answer to an earlier query must not take a synced map back in time.
            if replica is not None and replica.offer_snapshot(snapshot):
                resynced.append(snapshot.robot_id)
        now = time.monotonic()
        for robot, replica in self.replicas.items():
            if (
                replica.wants_snapshot
                and robot not in self._fetching  # a large map takes a while: one fetch at a time
                and now - self._asked.get(robot, -1e9) > self.retry_s
            ):
                self._asked[robot] = now
                self._fetching.add(robot)
                threading.Thread(target=self._fetch, args=(robot,), daemon=True).start()
        return resynced

    def _fetch(self, robot: str) -> None:
        try:
            snapshot = fetch_snapshot(self.bus, robot)
            if snapshot is not None:
                self._snapshots.offer(snapshot)
        except Exception:  # noqa: BLE001 - no mapper yet, or the session is closing: retried
            self.bus.counters.add("snapshot_query_errors")
        finally:
            self._fetching.discard(robot)
