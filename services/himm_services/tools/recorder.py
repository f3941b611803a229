"""``himm record`` and ``himm replay``: the bus to an MCAP file and back.

``record`` subscribes to the himm topics of one robot or all (``himm/{robot}/...``),
asks each mapper for its grid snapshot (so the recorded deltas continue a known map),
and writes every sample as it arrived to an `MCAP <https://mcap.dev>`_ file: one channel
per zenoh key (the channel's topic is the key), message encoding ``msgpack``, the
payload bytes untouched (malformed ones too: a recording is evidence), ``log_time``
the arrival on the recorder's wall clock [ns since the epoch]. Each channel's schema
is named after the message schema (``himm.sonar_scan``, ...) and holds its JSON Schema
(schema encoding ``jsonschema``, :mod:`himm.wire.jsonschema`: the decoded msgpack map,
bins as base64); channels carry ``himm_topic`` and ``himm_schema_version`` metadata, so
any MCAP reader decodes a file with ``proto/README.md`` alone. Chunks are zstd-compressed.

With ``ros2`` options, ``record`` writes a ROS 2 bag instead
(:mod:`himm_services.ros2.recording`): the topics and types of the ROS 2 bridge, CDR,
``ros2msg`` schemas, profile ``ros2``; it holds no himm samples and is not replayed.

``replay`` publishes a recording's samples on their keys again, paced as recorded
(scaled by ``speed``), with each topic's flow QoS. By default only the scans and
odometry (a fresh mapper rebuilds the run's map from them); drive commands, goals,
deltas, histograms and status only when named.
"""

from __future__ import annotations

import json
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import zenoh
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from himm.wire import codec, keys
from himm.wire.jsonschema import schema_bytes
from himm_services.runtime.bus import MAX_INBOX_BYTES, NO_CONSOLIDATION, Bus, Flow, Inbound, Inbox
from himm_services.runtime.snapshot_fetch import SNAPSHOT_TIMEOUT_S

MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "jsonschema"
ROS2_PROFILE = "ros2"  # the MCAP profile of a ROS 2 bag, which replay refuses
#: What a ROS 2 recording is made from (with the mappers' snapshots): the rest has no
#: ROS 2 topic in the bridge, so it is not even subscribed to.
ROS2_SOURCE_TOPICS = ("odometry", "sonar_scan", "grid_delta")
CHUNK_BYTES = 256 * 1024
FLUSH_S = 1.0  # the recorder closes its chunk at least this often [s]
TICK_S = 0.1  # a ROS 2 recording checks its maps this often [s]
#: The flow each topic travels in (the publishers' QoS in the services).
TOPIC_FLOWS = {
    "sonar_scan": Flow.SENSOR,
    "odometry": Flow.SENSOR,
    "sim_truth": Flow.SENSOR,
    "grid_delta": Flow.MAP,
    "vfh_histogram": Flow.MAP,
    "drive_cmd": Flow.COMMAND,
    "goal": Flow.CONTROL,
    "goal_active": Flow.CONTROL,
    "status": Flow.STATUS,
}
RECORDED_TOPICS = tuple(TOPIC_FLOWS)
#: Besides the topics, a recording holds each mapper's snapshot at its start (its
#: chunks, one sample each: himm.grid_snapshot version 2), so that snapshot + the
#: recorded deltas give the map at any instant of the recording.
SNAPSHOT_TOPIC = "grid_snapshot"
READABLE_TOPICS = (*RECORDED_TOPICS, SNAPSHOT_TOPIC)
#: What replay publishes unless told otherwise: the sensor data a mapper rebuilds the
#: map from. Drive commands and goals only when asked for: replayed onto a live bus
#: they would move a robot; status only when asked: it would vouch for services
#: that are not running.
DEFAULT_REPLAY_TOPICS = ("sonar_scan", "odometry")


class RecordingError(ValueError):
    """A recording cannot be read or replayed as asked (the message says why)."""


@dataclass
class Summary:
    """What a record or replay run did: messages and bytes per topic, over seconds."""

    messages: Counter[str] = field(default_factory=Counter)
    bytes: int = 0
    seconds: float = 0.0
    skipped: Counter[str] = field(default_factory=Counter)

    def as_dict(self) -> dict[str, Any]:
        return {
            "messages": sum(self.messages.values()),
            "per_topic": dict(sorted(self.messages.items())),
            "bytes": self.bytes,
            "seconds": round(self.seconds, 3),
            **({"skipped": dict(sorted(self.skipped.items()))} if self.skipped else {}),
        }


def topic_keys(robot: str, topics: Iterable[str] = RECORDED_TOPICS) -> list[str]:
    """The key expressions that cover ``topics`` of ``robot`` (or ``"*"``: every robot)."""
    keys.validate_robot_id(robot, allow_wildcard=True)
    out = []
    for topic in topics:
        template = keys.TOPICS[topic].template
        out.append(template.format(robot=robot, service=keys.ALL_SERVICES))
    return out


class McapSink:
    """Writes samples to an MCAP stream, one channel per key (declared on first use)."""

    def __init__(self, stream: IO[bytes], started: str) -> None:
        # Small chunks, closed every FLUSH_S: a recorder killed mid-run loses only the
        # chunk it was filling.
        self._writer = Writer(stream, chunk_size=CHUNK_BYTES, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="himm")
        self._writer.add_metadata("himm", {"recorded_at": started, "encoding": codec.ENCODING})
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0

    def _channel(self, key: str) -> int | None:
        channel = self._channels.get(key)
        if channel is not None:
            return channel
        try:
            topic = keys.parse_key(key).topic
        except ValueError:
            return None
        cls = keys.TOPICS[topic].message
        schema = self._schemas.get(cls.SCHEMA)
        if schema is None:
            schema = self._writer.register_schema(
                name=cls.SCHEMA, encoding=SCHEMA_ENCODING, data=schema_bytes(cls)
            )
            self._schemas[cls.SCHEMA] = schema
        channel = self._writer.register_channel(
            topic=key,
            message_encoding=MESSAGE_ENCODING,
            schema_id=schema,
            metadata={"himm_topic": topic, "himm_schema_version": str(cls.VERSION)},
        )
        self._channels[key] = channel
        return channel

    def write(self, key: str, payload: bytes, log_time_ns: int) -> str | None:
        """Write one sample; its topic name, or None for a key that is not a himm topic."""
        channel = self._channel(key)
        if channel is None:
            return None
        self._sequence += 1
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time_ns,
            publish_time=log_time_ns,
            data=payload,
            sequence=self._sequence,
        )
        return keys.parse_key(key).topic

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the file."""
        self._writer.flush()

    def finish(self) -> None:
        self._writer.finish()


@dataclass(frozen=True)
class Ros2Options:
    """How a ROS 2 recording is written: the distribution of its message layouts, the
    frames' prefix (``{robot}`` is the robot id) and the maps' rate while they change [Hz]."""

    distro: str = "jazzy"
    frame_prefix: str = "{robot}/"
    map_hz: float = 1.0


class _MsgpackRecording:
    """The himm samples as they arrived (the default format)."""

    def __init__(self, stream: IO[bytes], started: str, summary: Summary) -> None:
        self.sink = McapSink(stream, started)
        self.summary = summary

    def take(self, inbound: Inbound, log_time_ns: int) -> None:
        written = self.sink.write(inbound.key, inbound.payload, log_time_ns)
        if written is None:
            self.summary.skipped["not_a_himm_key"] += 1
            return
        self.summary.messages[written] += 1
        self.summary.bytes += len(inbound.payload)

    def tick(self, log_time_ns: int) -> None:
        pass

    def flush(self) -> None:
        self.sink.flush()

    def finish(self, log_time_ns: int) -> None:
        self.sink.finish()


class _Ros2Recording:
    """The samples as the ROS 2 bridge would publish them; counts per ROS 2 topic."""

    def __init__(
        self, stream: IO[bytes], started: str, summary: Summary, bus: Bus, robot: str, options: Ros2Options
    ) -> None:
        from himm_services.ros2.bag import Ros2McapWriter
        from himm_services.ros2.recording import Ros2Recording
        from himm_services.runtime.follow import GridFollower

        writer = Ros2McapWriter(stream, options.distro, started)
        self.ros = Ros2Recording(
            writer, GridFollower(bus), robot, options.frame_prefix, options.map_hz, started_ns=time.time_ns()
        )
        self.summary = summary

    def take(self, inbound: Inbound, log_time_ns: int) -> None:
        self.ros.take(inbound, log_time_ns)

    def tick(self, log_time_ns: int) -> None:
        self.ros.tick(log_time_ns)

    def flush(self) -> None:
        self.ros.flush()

    def finish(self, log_time_ns: int) -> None:
        try:
            self.ros.finish(log_time_ns)
        finally:
            self.summary.messages.update(self.ros.written)
            self.summary.bytes = self.ros.bytes
            self.summary.skipped.update(self.ros.skipped)


def record(
    bus: Bus,
    path: Path,
    robot: str = keys.ALL_ROBOTS,
    duration_s: float | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    ros2: Ros2Options | None = None,
) -> Summary:
    """Record ``robot``'s topics from ``bus`` into ``path`` until ``duration_s`` or ``should_stop()``;
    as a ROS 2 bag with ``ros2`` options (the summary then counts ROS 2 topics)."""
    inbox: Inbox[Inbound] = Inbox(maxlen=100_000)
    topics = RECORDED_TOPICS if ros2 is None else ROS2_SOURCE_TOPICS
    for key, topic in zip(topic_keys(robot, topics), topics, strict=True):
        bus.subscribe(key, topic, inbox)
    threading.Thread(target=_ask_snapshots, args=(bus, robot, inbox), daemon=True).start()
    wall_offset = time.time_ns() - time.monotonic_ns()  # arrivals are stamped on the monotonic clock
    summary = Summary()
    started = time.monotonic()
    deadline = started + duration_s if duration_s is not None else float("inf")
    with path.open("wb") as stream:
        started_at = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        sink: _MsgpackRecording | _Ros2Recording = (
            _MsgpackRecording(stream, started_at, summary)
            if ros2 is None
            else _Ros2Recording(stream, started_at, summary, bus, robot, ros2)
        )

        def write(inbound: Inbound) -> None:
            sink.take(inbound, inbound.received_ns + wall_offset)

        try:
            flushed = ticked = time.monotonic()
            while time.monotonic() < deadline and not should_stop():
                inbound = inbox.take(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
                if inbound is not None:
                    write(inbound)
                if time.monotonic() - ticked >= TICK_S:
                    sink.tick(time.time_ns())
                    ticked = time.monotonic()
                if time.monotonic() - flushed >= FLUSH_S:  # a kill then loses one second at most
                    sink.flush()
                    flushed = time.monotonic()
            stopped_ns = time.monotonic_ns()
            while (inbound := inbox.take(timeout=0)) is not None and inbound.received_ns <= stopped_ns:
                write(inbound)  # what had arrived when the recording stopped
        finally:
            sink.finish(time.time_ns())
    if inbox.dropped:
        summary.skipped["inbox_overflow"] += inbox.dropped
    summary.seconds = time.monotonic() - started
    return summary


def _ask_snapshots(bus: Bus, robot: str, inbox: Inbox[Inbound]) -> None:
    """Hand the mappers' snapshot chunks (raw, as answered) to the recording's inbox.

    A large map's snapshot is ~100 chunks of up to 1 MiB: the query waits while the
    inbox holds half its byte budget, so the writer keeps up instead of the inbox
    dropping chunks (zenoh holds the rest of the replies meanwhile).
    """
    session = bus.session
    if session is None:
        return
    try:
        key = keys.grid_snapshot_key(robot)
        for reply in session.get(key, timeout=SNAPSHOT_TIMEOUT_S, consolidation=NO_CONSOLIDATION):
            if reply.ok is not None:
                while inbox.bytes > MAX_INBOX_BYTES // 2 and not inbox.closed:
                    time.sleep(0.01)
                inbox.offer(
                    Inbound(
                        SNAPSHOT_TOPIC,
                        str(reply.ok.key_expr),
                        reply.ok.payload.to_bytes(),
                        time.monotonic_ns(),
                    )
                )
    except Exception:  # noqa: BLE001 - the session may be closing; the recording goes on without
        bus.counters.add("snapshot_query_errors")


@dataclass(frozen=True)
class RecordedSample:
    key: str
    topic: str
    payload: bytes
    log_time_ns: int


def read_recording(
    stream: IO[bytes],
    topics: Iterable[str] = RECORDED_TOPICS,
    on_damage: Callable[[str], None] | None = None,
) -> list[RecordedSample]:
    """The samples of ``topics`` in a himm MCAP recording, in log-time order.

    A file cut short (the recorder killed, the disk full, the robot's power lost) has no
    summary at its end: its records are then read from the start up to the damage, and
    ``on_damage`` is told why. RecordingError if nothing in it can be read.
    """
    wanted = set(topics)
    unknown = wanted - set(READABLE_TOPICS)
    if unknown:
        raise RecordingError(f"unknown topics {sorted(unknown)}; choose from {list(READABLE_TOPICS)}")

    def keep(channel: Channel, message: Message, samples: list[RecordedSample]) -> None:
        topic = channel.metadata.get("himm_topic", "")
        if channel.message_encoding == MESSAGE_ENCODING and topic in wanted:
            samples.append(RecordedSample(channel.topic, topic, bytes(message.data), message.log_time))

    samples: list[RecordedSample] = []
    start = stream.tell()
    try:
        profile = make_reader(stream).get_header().profile
    except Exception:  # noqa: BLE001 - no readable header: the damaged-file path below says why
        profile = ""
    stream.seek(start)
    if profile == ROS2_PROFILE:
        raise RecordingError(
            "a ROS 2 bag (himm record --format ros2) holds no himm samples: play it with "
            "ros2 bag play, open it in Foxglove"
        )
    try:
        for _, channel, message in make_reader(stream).iter_messages(log_time_order=True):
            keep(channel, message, samples)
        return samples
    except Exception as exc:  # the mcap library raises several types for a damaged file
        damage = exc
    samples = []
    stream.seek(start)
    channels: dict[int, Channel] = {}
    records = 0
    reason = f"has no summary at its end ({type(damage).__name__})"
    try:
        for record in StreamReader(stream).records:
            records += 1
            if isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                keep(channels[record.channel_id], record, samples)
    except Exception as exc:  # noqa: BLE001 - the damage itself: keep what came before it
        if records == 0:
            raise RecordingError(f"not a readable MCAP recording: {damage}") from exc
        reason = f"is cut short or damaged ({type(exc).__name__})"
    if on_damage is not None:
        on_damage(f"the recording {reason}: read the {len(samples)} samples before the damage")
    samples.sort(key=lambda s: s.log_time_ns)
    return samples


def replay(
    bus: Bus,
    samples: list[RecordedSample],
    speed: float = 1.0,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> Summary:
    """Publish ``samples`` on their keys, paced as recorded, ``speed`` times as fast."""
    if not speed > 0:
        raise RecordingError(f"speed must be > 0, got {speed}")
    if any(s.topic not in TOPIC_FLOWS for s in samples):
        raise RecordingError("snapshots are answers to queries, not publications: they are not replayed")
    summary = Summary()
    publishers: dict[str, zenoh.Publisher] = {}
    started = clock()
    first = samples[0].log_time_ns if samples else 0
    for sample in samples:
        wait = started + (sample.log_time_ns - first) / 1e9 / speed - clock()
        if wait > 0:
            sleep(wait)
        pub = publishers.get(sample.key)
        if pub is None:
            cls = keys.TOPICS[sample.topic].message
            pub = publishers[sample.key] = bus.payload_publisher(sample.key, cls, TOPIC_FLOWS[sample.topic])
        pub.put(sample.payload)
        summary.messages[sample.topic] += 1
        summary.bytes += len(sample.payload)
    summary.seconds = clock() - started
    return summary


def summary_json(summary: Summary, **extra: Any) -> str:
    return json.dumps({**extra, **summary.as_dict()}, indent=2)
