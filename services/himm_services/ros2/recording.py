"""A recording of the himm bus as ROS 2 sees it: the samples ``himm record --format ros2``
receives, turned into the messages the ROS 2 bridge (:mod:`.service`) publishes, on its
topics, into a :class:`~himm_services.ros2.bag.Ros2McapWriter`.

Per robot R (frames prefixed ``R/`` by default):

=================  =====================================  ==================================
topic              from                                   stamp
=================  =====================================  ==================================
``/R/map``         the grid replica (snapshot + deltas),  the newest reading in the map
                   -1/0/100, at most ``map_hz`` while it  (``last_stamp_ns``)
                   changes, and its last state at the end
``/R/map_live``    the same grid, CV 0..15 as 0..100      as ``/R/map``
``/R/odom``        every odometry message                 the odometry's
``/tf``            ``R/map -> R/odom`` (identity),        the odometry's
                   ``R/odom -> R/base_link``
``/R/sonar``       one sensor_msgs/Range per reading      the reading's firing instant
``/tf_static``     ``R/base_link -> R/sonar_K``: at the   the recording's start
                   start (a robot named), or when a robot
                   is first seen (every robot's so far)
=================  =====================================  ==================================

Every message's log time is the arrival of the himm sample it comes from (maps: when
they were written). A payload that does not decode, or whose robot is not its key's,
is skipped and counted.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from cyclonedds.qos import Qos

from himm.export.raster import raster_of
from himm.mapping.certainty import R_MAX
from himm.mapping.snapshots import SnapshotAssembler
from himm.sensing.ring import SonarRing
from himm.wire import codec, keys
from himm.wire.messages import GridDelta, GridSnapshot, Odometry, SonarScan
from himm_services.ros2 import qos
from himm_services.ros2.bag import Ros2McapWriter
from himm_services.ros2.convert import Builder, RosTypes
from himm_services.ros2.names import Frames
from himm_services.ros2.service import FIELD_OF_VIEW_RAD, MIN_RANGE_M, Ros2Settings
from himm_services.runtime.bus import Inbound
from himm_services.runtime.follow import GridFollower

#: The ring the bridge describes unless told otherwise (its ``ring_radius_m`` default).
DEFAULT_RING = SonarRing(radius=Ros2Settings.model_fields["ring_radius_m"].default)
#: (ROS type, QoS the bridge offers) of each topic kind.
TOPICS: dict[str, tuple[str, Qos]] = {
    "map": ("nav_msgs/msg/OccupancyGrid", qos.MAP),
    "map_live": ("nav_msgs/msg/OccupancyGrid", qos.MAP),
    "odom": ("nav_msgs/msg/Odometry", qos.DEFAULT),
    "sonar": ("sensor_msgs/msg/Range", qos.SENSOR),
    "tf": ("tf2_msgs/msg/TFMessage", qos.TF),
    "tf_static": ("tf2_msgs/msg/TFMessage", qos.TF_STATIC),
}


class Ros2Recording:
    """Turns himm samples into ROS 2 messages in ``writer``.

    Args:
        writer: the bag being written.
        follower: the grid replicas (it asks the mappers again after a gap).
        robot: the robot recorded, or ``"*"`` for every robot seen.
        frame_prefix: put before every frame name; ``{robot}`` is the robot id.
        map_hz: maps are written at most this often while they change [Hz].
        ring: the sonar ring whose mounts go on ``/tf_static``.
        started_ns: the recording's start [ns since the epoch] (``/tf_static``'s stamp).
    """

    def __init__(
        self,
        writer: Ros2McapWriter,
        follower: GridFollower,
        robot: str = keys.ALL_ROBOTS,
        frame_prefix: str = "{robot}/",
        map_hz: float = 1.0,
        ring: SonarRing = DEFAULT_RING,
        started_ns: int | None = None,
    ) -> None:
        self.writer = writer
        self.follower = follower
        self.assemblers: dict[str, SnapshotAssembler] = {}  # the recorder's snapshot chunks
        self.types = RosTypes(writer.distro)
        self.frame_prefix = frame_prefix
        self.map_period_s = 1.0 / map_hz
        self.ring = ring
        self.started_ns = time.time_ns() if started_ns is None else started_ns
        self.builders: dict[str, Builder] = {}
        self.written: Counter[str] = Counter()
        self.bytes = 0
        self.skipped: Counter[str] = Counter()
        self._map_sent: dict[str, tuple[float, tuple[str | None, int]]] = {}
        self._robot = robot
        if robot != keys.ALL_ROBOTS:
            self._builder(robot, self.started_ns)

    # -- writing
    def _write(self, robot: str | None, kind: str, message: Any, log_time_ns: int) -> None:
        type_name, profile = TOPICS[kind]
        topic = f"/{robot}/{kind}" if robot is not None else f"/{kind}"
        self.bytes += self.writer.write(topic, type_name, profile, message, log_time_ns)
        self.written[topic] += 1

    def _builder(self, robot: str, log_time_ns: int) -> Builder:
        builder = self.builders.get(robot)
        if builder is None:
            builder = self.builders[robot] = Builder(self.types, Frames(robot, self.frame_prefix))
            # /tf_static keeps one message: every robot's mounts in it, as tf2's static
            # broadcaster republishes all it has.
            transforms = [
                t for b in self.builders.values() for t in b.sensor_transforms(self.ring, self.started_ns)
            ]
            self._write(None, "tf_static", self.types.TFMessage(transforms=transforms), log_time_ns)
        return builder

    # -- samples
    def take(self, inbound: Inbound, log_time_ns: int) -> None:
        """Turn one himm sample (as the recorder received it) into ROS 2 messages."""
        cls = keys.TOPICS[inbound.topic].message if inbound.topic in keys.TOPICS else None
        if cls not in (Odometry, SonarScan, GridDelta, GridSnapshot):
            self.skipped["not_for_ros"] += 1
            return
        try:
            message = codec.decode(inbound.payload, cls)
            key_robot = keys.robot_from_key(inbound.key)
        except (codec.DecodeError, ValueError):
            self.skipped["malformed"] += 1
            return
        robot = message.robot_id  # type: ignore[attr-defined]
        if robot != key_robot or (self._robot != keys.ALL_ROBOTS and robot != self._robot):
            self.skipped["robot_not_its_key"] += 1
            return
        builder = self._builder(robot, log_time_ns)
        if isinstance(message, Odometry):
            self._write(robot, "odom", builder.odometry(message), log_time_ns)
            tf = self.types.TFMessage(transforms=builder.odometry_transforms(message))
            self._write(None, "tf", tf, log_time_ns)
        elif isinstance(message, SonarScan):
            for reading in builder.ranges(message, FIELD_OF_VIEW_RAD, MIN_RANGE_M, R_MAX):
                self._write(robot, "sonar", reading, log_time_ns)
        elif isinstance(message, GridDelta):
            self.follower.on_delta(message)
        else:
            assert isinstance(message, GridSnapshot)
            # A chunk of the recorder's own snapshot; the follower may have synced the
            # replica first, and an older snapshot must not take it back.
            assembler = self.assemblers.setdefault(robot, SnapshotAssembler(robot))
            rejected = assembler.counters.chunks_rejected
            snapshot = assembler.add(message, time.monotonic())
            if assembler.counters.chunks_rejected > rejected:
                self.skipped["snapshot_chunk_rejected"] += 1
            replica = self.follower.replica(robot)
            if snapshot is not None and replica.wants_snapshot:
                replica.offer_snapshot(snapshot)

    def tick(self, log_time_ns: int, now_s: float | None = None, final: bool = False) -> None:
        """Write each robot's maps if they changed and ``1 / map_hz`` has passed (or ``final``)."""
        now = time.monotonic() if now_s is None else now_s
        self.follower.poll()
        for robot, replica in self.follower.replicas.items():
            if replica.grid is None or replica.needs_snapshot or robot not in self.builders:
                continue
            sent_at, version = self._map_sent.get(robot, (-math.inf, (None, -1)))
            current = (replica.map_id, replica.seq)
            if current == version or (not final and now - sent_at < self.map_period_s):
                continue
            raster = raster_of(replica.grid.dense())
            if raster.width == 0 or raster.height == 0:
                continue
            builder = self.builders[robot]
            stamp = replica.last_stamp_ns if replica.last_stamp_ns is not None else log_time_ns
            self._write(robot, "map", builder.occupancy_grid(raster, stamp, live=False), log_time_ns)
            self._write(robot, "map_live", builder.occupancy_grid(raster, stamp, live=True), log_time_ns)
            self._map_sent[robot] = (now, current)

    def flush(self) -> None:
        self.writer.flush()

    def finish(self, log_time_ns: int) -> None:
        """Write the maps' last states (if not written yet) and close the file."""
        try:
            self.tick(log_time_ns, final=True)
        finally:
            self.writer.finish()
