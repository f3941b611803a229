"""``himm service mapper``: the HIMM mapper, a thin process around :class:`HistogramGrid`.

Subscribes to the sonar scans of the robots it serves and applies every reading as it
arrives (in firing order, from the sensor pose the gateway measured at its firing
instant), on zenoh's network thread as the scan arrives (no hand-off to another
thread on the reaction path). Each grid has two delta streams
(:mod:`himm.mapping.streams`), numbered within this process's ``map_id`` (a restarted
mapper starts a new map, so replicas resync):

* after each scan, a :class:`GridDelta` on ``himm/{robot}/grid/delta`` (the planner's);
* every ``coalesced_period_s``, if the grid changed, one delta of every cell changed
  since the last on ``himm/{robot}/grid/coalesced/delta`` (the archive's), put from the
  service's own loop, off the reaction path; an empty one every ``COALESCED_HEARTBEAT_S``
  (5 s) while the grid does not change.

It answers snapshot queries on ``himm/{robot}/grid/snapshot`` and
``himm/{robot}/grid/coalesced/snapshot`` (each numbered as its stream) and declares a
liveliness token per robot. A snapshot is answered as a sequence of replies, one
:class:`GridSnapshot` chunk of at most 224 tiles (< 1 MiB) each, so a map of any size
can be fetched.
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass

import numpy as np
import zenoh
from pydantic import Field

from himm.mapping.certainty import HimmParams
from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import snapshot_chunks
from himm.mapping.streams import DeltaStream
from himm.wire import keys
from himm.wire.messages import GridDelta, GridSnapshot, SonarScan
from himm_services.runtime.bus import Bus, Flow, Inbound, Inbox, TypedPublisher, reply_many
from himm_services.runtime.process import Runtime, run_service
from himm_services.runtime.settings import HimmSettings

#: Default period of the coalesced delta stream [s]: the archive's map is at most this
#: old; 2.5 Hz keeps the console's live view (fed from the archive) above its 2 Hz floor.
COALESCED_PERIOD_S = 0.4
#: While a grid does not change, its coalesced stream still sends an (empty) delta this
#: often [s]: a replica then sees within this time that it missed the last one, without
#: asking for a whole snapshot (the archive asks a robot quiet for 30 s).
COALESCED_HEARTBEAT_S = 5.0


class MapperSettings(HimmSettings):
    cell_size_m: float = Field(0.10, gt=0, description="histogram-grid cell size [m]")
    gro: bool = Field(True, description="the Growth Rate Operator on increments")
    coalesced_period_s: float = Field(
        COALESCED_PERIOD_S,
        gt=0,
        le=60,
        description="period of the coalesced grid deltas (the archive's) [s]",
    )


@dataclass
class RobotMap:
    robot: str
    grid: HistogramGrid
    #: A delta after every scan, and its publisher.
    scan_stream: DeltaStream
    publisher: TypedPublisher[GridDelta]
    #: At most one delta a period, and its publisher.
    coalesced: DeltaStream
    coalesced_publisher: TypedPublisher[GridDelta]
    coalesced_at: float = -math.inf  # when the last coalesced delta was put (monotonic [s])


#: Snapshot queryable topic -> which of a robot's streams it is numbered as.
SNAPSHOT_STREAMS = {"grid_snapshot": "scan_stream", "grid_coalesced_snapshot": "coalesced"}


class Mapper:
    """The mapper's state and handlers; :func:`serve` runs it on a bus."""

    def __init__(self, settings: MapperSettings, bus: Bus) -> None:
        self.settings = settings
        self.bus = bus
        self.map_id = uuid.uuid4().hex[:16]
        #: Held while a scan is applied or a snapshot taken (scans come on zenoh's thread).
        self.lock = threading.Lock()
        self._snapshot_ids = 0
        params = HimmParams(cell_size=settings.cell_size_m, gro=settings.gro)
        self.maps: dict[str, RobotMap] = {}
        for robot in settings.robots:
            grid = HistogramGrid(params)
            self.maps[robot] = RobotMap(
                robot,
                grid,
                DeltaStream(grid, robot, self.map_id),
                bus.publisher(keys.grid_delta_key(robot), GridDelta, Flow.MAP),
                DeltaStream(grid, robot, self.map_id),
                bus.publisher(keys.grid_coalesced_delta_key(robot), GridDelta, Flow.COALESCED),
                coalesced_at=time.monotonic(),
            )

    def on_scan(self, inbound: Inbound) -> None:
        scan = self.bus.decode(inbound, SonarScan)
        if scan is None:
            return
        state = self.maps.get(scan.robot_id)
        if state is None or keys.robot_from_key(inbound.key) != scan.robot_id:
            self.bus.counters.add("scans_not_served")
            return
        result = state.grid.apply(scan.x_m, scan.y_m, scan.theta_rad, scan.range_m)
        self.bus.counters.add("readings_applied", result.applied)
        self.bus.counters.add("readings_rejected", result.rejected)
        state.publisher.put(state.scan_stream.next_delta(scan.stamp_ns))

    def coalesce(self, now: float) -> None:
        """Put each robot's coalesced delta, if its grid changed since the last one or
        the last is ``COALESCED_HEARTBEAT_S`` old (then empty); ``now`` monotonic [s]."""
        due: list[tuple[TypedPublisher[GridDelta], GridDelta]] = []
        with self.lock:
            for state in self.maps.values():
                if state.coalesced.pending() or now - state.coalesced_at >= COALESCED_HEARTBEAT_S:
                    state.coalesced_at = now
                    due.append(
                        (state.coalesced_publisher, state.coalesced.next_delta(state.scan_stream.stamp_ns))
                    )
        for publisher, delta in due:  # in seq order: only this thread puts them
            publisher.put(delta)

    def snapshot(self, robot: str, topic: str = "grid_snapshot") -> list[GridSnapshot]:
        """The chunks of ``robot``'s snapshot now, numbered as the stream of the snapshot
        ``topic`` (a key of :data:`SNAPSHOT_STREAMS`), under a fresh snapshot id."""
        state = self.maps[robot]
        stream: DeltaStream = getattr(state, SNAPSHOT_STREAMS[topic])
        with self.lock:
            self._snapshot_ids += 1
            snapshot_id = self._snapshot_ids
            snapshot = stream.snapshot()
        return snapshot_chunks(snapshot, snapshot_id)

    def on_query(self, query: zenoh.Query) -> None:
        asked = zenoh.KeyExpr(str(query.key_expr))
        answers: list[tuple[str, GridSnapshot]] = []
        for robot in self.maps:
            for topic in SNAPSHOT_STREAMS:
                key = keys.TOPICS[topic].template.format(robot=robot)
                if asked.intersects(zenoh.KeyExpr(key)):
                    chunks = self.snapshot(robot, topic)
                    self.bus.counters.add("snapshots_served")
                    self.bus.counters.add("snapshot_chunks_served", len(chunks))
                    answers.extend((key, chunk) for chunk in chunks)
        reply_many(query, answers)


def warm_up(settings: MapperSettings) -> None:
    """Scans on a throwaway grid that grows (tiles added, its journal and index enlarged),
    a delta and a snapshot, so that every compiled kernel is compiled or loaded from
    numba's cache now, not in the middle of the first real scans."""
    grid = HistogramGrid(HimmParams(cell_size=settings.cell_size_m, gro=settings.gro))
    stream = DeltaStream(grid, "warm-up", "warm-up")
    for step in range(400):  # new tiles, then the same ones each epoch until the journal compacts
        origins = np.arange(0.0, 60.0, 6.0) + min(step, 8) * 60.0
        n = origins.size
        readings = [origins, origins * 0.5, np.linspace(0.0, 6.0, n), np.full(n, 1.0 + (step % 2))]
        for array in readings:
            array.flags.writeable = False  # as decoded from the bus: read-only views
        grid.apply(*readings)
        if stream.pending():
            stream.next_delta(0)
    snapshot_chunks(stream.snapshot(), 1)


def serve(settings: MapperSettings, runtime: Runtime) -> None:
    warm_up(settings)
    with Bus(settings, "mapper") as bus:
        mapper = Mapper(settings, bus)
        queries: Inbox[zenoh.Query] = Inbox(maxlen=256)
        no_backlog: list[object] = []

        def on_scan(inbound: Inbound) -> None:  # on zenoh's network thread
            with mapper.lock:
                runtime.timed(mapper.on_scan, inbound, "scan", bus.counters, no_backlog)

        for robot in settings.robots:
            bus.subscribe(keys.sonar_scan_key(robot), "sonar_scan", on_scan)
            bus.liveliness_token(robot)
        bus.queryable(keys.grid_snapshot_key("*"), queries)  # type: ignore[arg-type]
        bus.queryable(keys.grid_coalesced_snapshot_key("*"), queries)  # type: ignore[arg-type]
        status = {r: bus.status_publisher(r) for r in settings.robots}
        runtime.log.info("mapping as map %s", mapper.map_id)
        runtime.settled()
        next_coalesced = time.monotonic() + settings.coalesced_period_s
        while not runtime.stopping.is_set():
            query = queries.take(timeout=max(0.0, min(0.05, next_coalesced - time.monotonic())))
            if query is not None:
                mapper.on_query(query)
            if (now := time.monotonic()) >= next_coalesced:
                # after a long query, the next period from now, not a burst to catch up
                next_coalesced = max(next_coalesced + settings.coalesced_period_s, now)
                mapper.coalesce(now)
            if runtime.status_due(settings.status_period_s):
                for robot, publish in status.items():
                    publish("ok", f"map {mapper.map_id}, {mapper.maps[robot].scan_stream.seq} deltas")


def main(argv: list[str] | None = None) -> int:
    return run_service("mapper", MapperSettings, serve)


if __name__ == "__main__":
    raise SystemExit(main())
