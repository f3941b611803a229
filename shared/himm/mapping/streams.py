"""Delta streams: the numbered sequences of deltas a grid's replicas are kept from.

A mapper keeps two streams of each grid (see proto/README.md, "Replicating a grid"):

* the **scan stream** (``himm/{robot}/grid/delta``): a delta after every scan, for the
  planner, whose reaction waits on it;
* the **coalesced stream** (``himm/{robot}/grid/coalesced/delta``): at most one delta a
  period (0.4 s by default), holding every cell changed since the stream's previous
  one, for the archive and anything else that wants the map, not each scan. A fleet's
  router and archive then carry and apply 2.5 deltas a robot a second instead of 6.25
  (and, while the grid does not change, an empty delta every few seconds: the mapper's
  heartbeat, so that a replica soon sees a lost last delta).

Both are the same protocol: deltas numbered 1, 2, 3, ... within the mapper's
``map_id``, each with the current values of the cells changed since the stream's
previous delta, and a snapshot carrying the stream's own ``seq``. A snapshot taken
between two deltas of a stream may hold changes the stream's next delta carries too;
a delta sets cells to their values, not by increments, so applying them twice is
harmless and a replica that applies the deltas after its snapshot holds the mapper's
grid as of each one.

Pure: the caller publishes what :meth:`DeltaStream.next_delta` returns.
"""

from __future__ import annotations

from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since
from himm.mapping.snapshots import Snapshot, snapshot_of
from himm.wire.messages import GridDelta

__all__ = ["DeltaStream"]


class DeltaStream:
    """One numbered delta stream of ``grid``, from its state now.

    Attributes:
        seq: the number of the last delta returned (0: none yet).
        stamp_ns: the ``stamp_ns`` of that delta [ns] (0: none yet).
    """

    def __init__(self, grid: HistogramGrid, robot_id: str, map_id: str, frame_id: str = "map") -> None:
        self.grid = grid
        self.robot_id = robot_id
        self.map_id = map_id
        self.frame_id = frame_id
        self.seq = 0
        self.stamp_ns = 0
        self._point = grid.checkpoint()

    def pending(self) -> bool:
        """Whether a cell changed since the stream's last delta (costs the change, not the map)."""
        return len(self.grid.changed_tiles_since(self._point)) > 0

    def next_delta(self, stamp_ns: int) -> GridDelta:
        """The stream's next delta: every cell changed since its previous one (none, if
        nothing changed), stamped ``stamp_ns`` (the newest reading it includes) [ns]."""
        self.seq += 1
        self.stamp_ns = stamp_ns
        delta, self._point = delta_since(
            self.grid, self._point, self.robot_id, self.map_id, self.seq, stamp_ns, self.frame_id
        )
        return delta

    def snapshot(self) -> Snapshot:
        """The grid now, as this stream's snapshot (its ``seq``): the deltas after ``seq``
        keep a replica of it up to date."""
        return snapshot_of(self.grid, self.robot_id, self.map_id, self.seq, self.stamp_ns, self.frame_id)
