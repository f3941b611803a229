"""The services' one way onto zenoh: a session from settings, typed publishers with
per-flow QoS, and subscribers whose callbacks only hand samples to the service.

Threading rule: zenoh's callbacks run on zenoh's own network thread (``indirect=False``:
zenoh-python's default would hand every sample to a Python thread of its own per
subscriber first, one more thread wake-up per message and a hundred threads in a
fleet's planner). So a callback must not block: it either hands the sample on with
``Inbox.offer`` (the service's own thread takes from its inbox, decodes, runs the core
and publishes) or, on the reaction path, runs a short non-blocking handler right there
(see :meth:`Bus.subscribe`; the mapper's scans, the planner's inputs), which saves the
hand-off to another thread. Malformed payloads are dropped and counted per topic
(``malformed_<topic>``), never raised.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from enum import Enum
from typing import Generic, NamedTuple, TypeVar

import zenoh

from himm.wire import codec, keys
from himm.wire.messages import Message, ServiceStatus
from himm_services.runtime.settings import HimmSettings

log = logging.getLogger("himm.bus")

T = TypeVar("T")
M = TypeVar("M", bound=Message)


class Flow(Enum):
    """Quality of service per kind of flow."""

    COMMAND = "command"  # drive commands: real-time priority, express, drop stale ones
    SENSOR = "sensor"  # sonar scans: high priority, express, drop rather than block
    POSE = "pose"  # odometry, simulator truth: high priority, batched (not express), drop
    MAP = "map"  # grid deltas, histograms: data priority, express (on the reaction path), drop
    COALESCED = "coalesced"  # coalesced grid deltas: data priority, batched (not express), drop
    CONTROL = "control"  # goals: must not be lost, block briefly rather than drop
    STATUS = "status"  # status: background


_QOS = {
    Flow.COMMAND: (zenoh.Priority.REAL_TIME, True, zenoh.CongestionControl.DROP),
    Flow.SENSOR: (zenoh.Priority.DATA_HIGH, True, zenoh.CongestionControl.DROP),
    # 25 Hz per robot, all robots at once from a fleet's drive gateway: batched, they
    # cross each link (and the router) in a few frames instead of one frame each.
    Flow.POSE: (zenoh.Priority.DATA_HIGH, False, zenoh.CongestionControl.DROP),
    Flow.MAP: (zenoh.Priority.DATA, True, zenoh.CongestionControl.DROP),
    # One per robot a period, for the archive: a fleet's robots' deltas may share frames.
    Flow.COALESCED: (zenoh.Priority.DATA, False, zenoh.CongestionControl.DROP),
    Flow.CONTROL: (zenoh.Priority.INTERACTIVE_HIGH, True, zenoh.CongestionControl.BLOCK),
    Flow.STATUS: (zenoh.Priority.BACKGROUND, False, zenoh.CongestionControl.DROP),
}


#: Largest payload a subscriber or a query hands on [bytes]: a grid delta of
#: ``GridDelta.MAX_ITEMS`` cells is ~9 MB, a snapshot chunk < 1 MiB; anything bigger is
#: dropped unread, counted.
MAX_PAYLOAD_BYTES = 16 * 1024 * 1024
#: Bytes an inbox holds at most (besides its count): a flood of large messages cannot
#: take the memory a flood of many small ones cannot.
MAX_INBOX_BYTES = 64 * 1024 * 1024


#: Query replies are not consolidated: a snapshot's chunks share one key.
NO_CONSOLIDATION = zenoh.ConsolidationMode.NONE


def _size(item: object) -> int:
    payload = getattr(item, "payload", None)
    return len(payload) if isinstance(payload, bytes | bytearray) else 0


class Inbox(Generic[T]):
    """Bounded hand-off from zenoh's threads to the service's thread.

    ``offer`` never blocks: when full (``maxlen`` items, or ``max_bytes`` of payloads),
    the oldest items are dropped (and counted), which is what a sensor or map flow
    wants: the newest data matters.
    """

    def __init__(self, maxlen: int = 1024, max_bytes: int = MAX_INBOX_BYTES) -> None:
        self._items: deque[T] = deque()
        self._maxlen = maxlen
        self._max_bytes = max_bytes
        self._bytes = 0
        self._ready = threading.Condition()
        self.dropped = 0
        self.closed = False

    def offer(self, item: T) -> None:
        size = _size(item)
        with self._ready:
            while self._items and (len(self._items) >= self._maxlen or self._bytes + size > self._max_bytes):
                self._bytes -= _size(self._items.popleft())
                self.dropped += 1
            self._items.append(item)
            self._bytes += size
            self._ready.notify()

    @property
    def bytes(self) -> int:
        """Payload bytes held now."""
        return self._bytes

    def take(self, timeout: float | None = None) -> T | None:
        """The oldest item, waiting up to ``timeout`` seconds; None on timeout or close."""
        with self._ready:
            if not self._items and not self.closed:
                self._ready.wait(timeout)
            if not self._items:
                return None
            item = self._items.popleft()
            self._bytes -= _size(item)
            return item

    def drain(self, limit: int) -> list[T]:
        """Up to ``limit`` of the oldest items, without waiting: for a consumer that wakes
        on a period of its own rather than once per item (a wake-up per message costs more
        than the message when they arrive one by one, as a fleet's robots' do)."""
        with self._ready:
            n = min(limit, len(self._items))
            items = [self._items.popleft() for _ in range(n)]
            self._bytes -= sum(_size(item) for item in items)
            return items

    def close(self) -> None:
        with self._ready:
            self.closed = True
            self._ready.notify_all()

    def __len__(self) -> int:
        return len(self._items)


class Inbound(NamedTuple):
    """A sample as it arrived: the topic tag it was subscribed under, its key and bytes.

    A named tuple: one is made per message received, and a tuple is quicker to make than
    a frozen dataclass."""

    topic: str
    key: str
    payload: bytes
    received_ns: int


class BusError(RuntimeError):
    """The zenoh session cannot be opened (no router or peer at the endpoints, a bad config)."""


class Counters:
    """Thread-safe named counters, published in the service status."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, int] = {}

    def add(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._values[name] = self._values.get(name, 0) + n

    def set(self, name: str, value: int) -> None:
        with self._lock:
            self._values[name] = value

    def get(self, name: str) -> int:
        with self._lock:
            return self._values.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._values)


def _encoding(cls: type[Message]) -> zenoh.Encoding:
    """``application/msgpack;himm.<schema>/<version>``: the payload's schema, visible to any zenoh tool."""
    return zenoh.Encoding(codec.ENCODING).with_schema(codec.encoding_with_schema(cls))


IDENTITY_FILES = ("ca.pem", "cert.pem", "key.pem")
_SECURE_SCHEMES = ("tls/", "quic/")
#: Keys a thinned subscriber remembers (see :meth:`Bus.subscribe`).
_MAX_THINNED_KEYS = 4096
#: How often a session retries a lost or refused link [ms]. zenoh's defaults (1 s, doubling
#: to 4 s) leave a service off the bus up to 4 s after its router is back; a router restart
#: must cost the stack about a second, not a backoff step.
CONNECT_RETRY = {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}
_warned_insecure = False


def zenoh_config(settings: HimmSettings) -> zenoh.Config:
    """A zenoh config from the settings (a config file first, the settings override it).

    With ``zenoh_identity`` every link is mutual TLS as that identity (the folder's
    ca.pem, cert.pem, key.pem) and only ``tls/`` or ``quic/`` endpoints are accepted; a
    router also loads ``zenoh_acl``. Without an identity a session that listens (a router
    or a peer) is refused unless ``zenoh_insecure`` says so explicitly (a warning then).
    """
    conf = zenoh.Config.from_file(str(settings.zenoh_config)) if settings.zenoh_config else zenoh.Config()
    conf.insert_json5("mode", json.dumps(settings.zenoh_mode))
    if settings.zenoh_connect:
        conf.insert_json5("connect/endpoints", json.dumps(settings.zenoh_connect))
    if settings.zenoh_listen:
        conf.insert_json5("listen/endpoints", json.dumps(settings.zenoh_listen))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(settings.zenoh_multicast))
    if not settings.zenoh_config:  # a config file of the user's keeps its own retry periods
        conf.insert_json5("connect/retry", json.dumps(CONNECT_RETRY))
    if settings.zenoh_identity is not None:
        _mutual_tls(conf, settings)
    else:
        _without_tls(settings)
    if settings.zenoh_acl is not None:
        try:
            acl = settings.zenoh_acl.read_text(encoding="utf-8")
        except OSError as exc:
            raise BusError(f"HIMM_ZENOH_ACL={settings.zenoh_acl}: cannot read it ({exc.strerror})") from None
        conf.insert_json5("access_control", acl)
    return conf


def _mutual_tls(conf: zenoh.Config, settings: HimmSettings) -> None:
    folder = settings.zenoh_identity
    assert folder is not None
    missing = [name for name in IDENTITY_FILES if not (folder / name).is_file()]
    if missing:
        raise BusError(f"HIMM_ZENOH_IDENTITY={folder}: no {', '.join(missing)} there (an identity folder)")
    plain = [e for e in settings.zenoh_connect + settings.zenoh_listen if not e.startswith(_SECURE_SCHEMES)]
    if plain:
        raise BusError(f"with HIMM_ZENOH_IDENTITY the endpoints are tls/HOST:PORT, not {', '.join(plain)}")
    tls = {
        "root_ca_certificate": str(folder / "ca.pem"),
        "enable_mtls": True,
        "connect_certificate": str(folder / "cert.pem"),
        "connect_private_key": str(folder / "key.pem"),
        "close_link_on_expiration": True,
    }
    if settings.zenoh_mode != "client":
        tls |= {"listen_certificate": str(folder / "cert.pem"), "listen_private_key": str(folder / "key.pem")}
    conf.insert_json5("transport/link/tls", json.dumps(tls))
    conf.insert_json5("transport/link/protocols", json.dumps(["tls", "quic"]))


def _without_tls(settings: HimmSettings) -> None:
    global _warned_insecure
    if settings.zenoh_mode != "client" and not settings.zenoh_insecure:
        raise BusError(
            f"refusing to listen ({settings.zenoh_mode} mode) without TLS and access control: set "
            "HIMM_ZENOH_IDENTITY to an identity folder, or HIMM_ZENOH_INSECURE=true on a closed lab "
            "network only"
        )
    if not _warned_insecure:
        _warned_insecure = True
        log.warning(
            "the bus has no TLS here: unencrypted and unauthenticated (set HIMM_ZENOH_IDENTITY); "
            "fine on a closed lab network only"
        )


class TypedPublisher(Generic[M]):
    """Publishes messages of one schema on one key with its flow's QoS."""

    def __init__(self, publisher: zenoh.Publisher, cls: type[M], counters: Counters, topic: str) -> None:
        self._publisher = publisher
        self._cls = cls
        self._counters = counters
        self._topic = topic

    def put(self, message: M) -> None:
        if not isinstance(message, self._cls):
            raise TypeError(f"{self._topic} carries {self._cls.__name__}, not {type(message).__name__}")
        self._publisher.put(codec.encode(message))
        self._counters.add(f"published_{self._topic}")


class Latest:
    """The newest sample of a subscription that zenoh keeps (see :meth:`Bus.latest`)."""

    def __init__(self, subscriber: zenoh.Subscriber, topic: str, counters: Counters) -> None:
        self._subscriber = subscriber
        self._topic = topic
        self._counters = counters

    def take(self) -> Inbound | None:
        """The sample that arrived since the last take (the newest, if several did), or
        None; one over ``MAX_PAYLOAD_BYTES`` is dropped unread (``oversized_<topic>``).
        Its ``received_ns`` is the time of this take (monotonic [ns]): it arrived between
        the last take and this one."""
        sample = self._subscriber.try_recv()
        if sample is None:
            return None
        payload = sample.payload
        if len(payload) > MAX_PAYLOAD_BYTES:
            self._counters.add(f"oversized_{self._topic}")
            return None
        return Inbound(self._topic, str(sample.key_expr), payload.to_bytes(), time.monotonic_ns())


class Bus:
    """One service's zenoh session and entities. Use as a context manager.

    Args:
        settings: the service's settings (zenoh mode, endpoints, ...).
        service: the service name, for status and liveliness keys.
        counters: where received/malformed/published counts go.
        open_timeout_s: how long opening waits for the router's answer [s] (None: zenoh's
            own, 10 s); the tools give up sooner, to say so at once.
    """

    def __init__(
        self,
        settings: HimmSettings,
        service: str,
        counters: Counters | None = None,
        open_timeout_s: float | None = None,
    ) -> None:
        self.settings = settings
        self.open_timeout_s = open_timeout_s
        self.service = keys.validate_service(service)
        self.counters = counters if counters is not None else Counters()
        self.session: zenoh.Session | None = None
        self._entities: list[object] = []
        self._statuses: list[tuple[Callable[[str, str], None], list[str]]] = []
        self._last_malformed_log = 0.0

    def __enter__(self) -> Bus:
        config = zenoh_config(self.settings)
        if self.open_timeout_s is not None:
            config.insert_json5("transport/unicast/open_timeout", str(round(1000 * self.open_timeout_s)))
        try:
            self.session = zenoh.open(config)
        except zenoh.ZError as exc:
            s = self.settings
            where = ", ".join(s.zenoh_connect) or "no endpoint (HIMM_ZENOH_CONNECT)"
            reason = str(exc).split(" at /")[0]  # zenoh appends the Rust source location
            raise BusError(
                f"cannot open a zenoh session ({s.zenoh_mode} mode, connect {where}): {reason}"
            ) from exc
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Say "stopping" on every status key that has not said it yet, then undeclare all."""
        pending = [publish for publish, last in self._statuses if last[0] != "stopping"]
        for publish in pending:
            try:
                publish("stopping", "")
            except Exception:  # noqa: BLE001 - shutting down; the session close cleans up
                log.debug("status publish failed", exc_info=True)
        if pending:
            time.sleep(0.05)  # let the last status leave before the session closes
        self._statuses.clear()
        for entity in reversed(self._entities):
            undeclare = getattr(entity, "undeclare", None)
            if undeclare is not None:
                try:
                    undeclare()
                except Exception:  # noqa: BLE001 - shutting down; the session close cleans up
                    log.debug("undeclare failed", exc_info=True)
        self._entities.clear()
        if self.session is not None:
            self.session.close()
            self.session = None

    def _session(self) -> zenoh.Session:
        if self.session is None:
            raise RuntimeError("the bus is not open")
        return self.session

    def publisher(self, key: str, cls: type[M], flow: Flow, topic: str | None = None) -> TypedPublisher[M]:
        pub = self.payload_publisher(key, cls, flow)
        return TypedPublisher(pub, cls, self.counters, topic or cls.SCHEMA.removeprefix("himm."))

    def payload_publisher(self, key: str, cls: type[Message], flow: Flow) -> zenoh.Publisher:
        """A publisher of already-encoded ``cls`` payloads (bytes) on ``key``, e.g. to replay them."""
        priority, express, congestion = _QOS[flow]
        pub = self._session().declare_publisher(
            key, encoding=_encoding(cls), priority=priority, express=express, congestion_control=congestion
        )
        self._entities.append(pub)
        return pub

    def subscribe(
        self,
        key: str,
        topic: str,
        inbox: Inbox[Inbound] | Callable[[Inbound], None],
        min_interval_s: float = 0.0,
    ) -> None:
        """Hand every sample on ``key`` to ``inbox`` tagged ``topic``; one over
        ``MAX_PAYLOAD_BYTES`` is dropped before it is copied (``oversized_<topic>``).

        ``inbox`` may instead be a handler, called with each :class:`Inbound` on zenoh's
        network thread: it must be short and must not block (no queries, no waiting; a
        put on a dropping flow is fine) and must lock what it shares with other threads.
        An exception it raises is counted (``handler_errors_<topic>``) and logged, at
        most once a second.

        With ``min_interval_s`` > 0, at most one sample per concrete key is taken in that
        time [s]; the others are dropped before they are copied (``thinned_<topic>``):
        for a watcher that needs a robot's pose at a few hertz, not its 50 Hz odometry.
        """
        counters = self.counters
        last: dict[str, int] = {}
        interval_ns = round(min_interval_s * 1e9)

        def on_sample(sample: zenoh.Sample) -> None:
            payload = sample.payload  # each attribute read makes a new Python object
            if len(payload) > MAX_PAYLOAD_BYTES:
                counters.add(f"oversized_{topic}")
                return
            now = time.monotonic_ns()
            sample_key = str(sample.key_expr)
            if interval_ns:
                if now - last.get(sample_key, -interval_ns) < interval_ns:
                    counters.add(f"thinned_{topic}")
                    return
                if len(last) >= _MAX_THINNED_KEYS:  # forged keys cost a bounded table
                    last.clear()
                last[sample_key] = now
            deliver(Inbound(topic, sample_key, payload.to_bytes(), now))

        deliver = inbox.offer if isinstance(inbox, Inbox) else self._guarded(inbox, topic)
        self._entities.append(
            self._session().declare_subscriber(key, zenoh.handlers.Callback(on_sample, indirect=False))
        )

    def latest(self, key: str, topic: str) -> Latest:
        """The newest sample on ``key``, kept by zenoh itself (a ring of one, replaced as
        samples arrive, no Python callback), taken when the service wants it
        (:meth:`Latest.take`): for a flow read once a cycle, such as the planner's 25 Hz
        odometry in a 6.25 Hz planning cycle, the samples in between cost no Python."""
        subscriber = self._session().declare_subscriber(key, zenoh.handlers.RingChannel(1))
        self._entities.append(subscriber)
        return Latest(subscriber, topic, self.counters)

    def _guarded(self, handler: Callable[[Inbound], None], topic: str) -> Callable[[Inbound], None]:
        """``handler``, its exceptions counted and logged (at most once a second) instead
        of escaping into zenoh's thread."""
        counters = self.counters
        last_log = [0.0]

        def guarded(inbound: Inbound) -> None:
            try:
                handler(inbound)
            except Exception:  # noqa: BLE001 - one bad message must not stop the subscriber
                counters.add(f"handler_errors_{topic}")
                now = time.monotonic()
                if now - last_log[0] > 1.0:
                    last_log[0] = now
                    log.exception("handling a message on %s failed", inbound.key)

        return guarded

    def queryable(self, key: str, inbox: Inbox[object]) -> None:
        """Hand every query on ``key`` to ``inbox``; the service replies with :func:`reply`."""
        self._entities.append(
            self._session().declare_queryable(key, zenoh.handlers.Callback(inbox.offer, indirect=False))
        )

    def liveliness_token(self, robot: str) -> None:
        """Declare this service alive for ``robot`` (or "*" for all) until the bus closes."""
        token = self._session().liveliness().declare_token(keys.alive_key(robot, self.service))
        self._entities.append(token)

    def alive(self, selector: str, timeout: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens matching ``selector`` declared now, e.g.
        ``himm/*/alive/*`` (sorted; waits for the replies up to ``timeout`` [s])."""
        replies = self._session().liveliness().get(selector, timeout=timeout)
        return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)

    def get(self, selector: str, cls: type[M], timeout: float = 1.0) -> Iterator[M]:
        """Query ``selector`` and yield the valid replies (invalid ones are counted).

        Every reply is handed on as it arrives (no consolidation): a snapshot is many
        replies on one key, which zenoh's default would reduce to the last one."""
        for reply in self._session().get(selector, timeout=timeout, consolidation=NO_CONSOLIDATION):
            if reply.ok is None:
                self.counters.add("query_errors")
                continue
            if len(reply.ok.payload) > MAX_PAYLOAD_BYTES:
                self.counters.add("oversized_query_reply")
                continue
            message = self.decode(
                Inbound("query_reply", str(reply.ok.key_expr), reply.ok.payload.to_bytes(), 0), cls
            )
            if message is not None:
                yield message

    def decode(self, inbound: Inbound, cls: type[M]) -> M | None:
        """Decode a sample; a malformed one is counted, logged (at most once a second) and None."""
        try:
            message = codec.decode(inbound.payload, cls)
        except codec.DecodeError as exc:
            self.counters.add(f"malformed_{inbound.topic}")
            now = time.monotonic()
            if now - self._last_malformed_log > 1.0:
                self._last_malformed_log = now
                log.warning("dropped a malformed message on %s: %s", inbound.key, exc.reason)
            return None
        self.counters.add(f"received_{inbound.topic}")
        return message

    def status_publisher(self, robot: str) -> Callable[[str, str], None]:
        """A function ``publish(state, detail)`` sending this service's status for ``robot``;
        closing the bus sends "stopping" on it unless the service already did."""
        pub = self.publisher(keys.status_key(robot, self.service), ServiceStatus, Flow.STATUS, "status")
        last = [""]

        def publish(state: str, detail: str = "") -> None:
            last[0] = state
            counters = {k[:64]: v for k, v in sorted(self.counters.snapshot().items())[:64]}
            pub.put(
                ServiceStatus(
                    robot_id=robot,
                    service=self.service,
                    stamp_ns=time.time_ns(),
                    state=state,
                    detail=detail[:256],
                    counters=counters,
                )
            )

        self._statuses.append((publish, last))
        return publish


def reply(query: zenoh.Query, key: str, message: Message) -> None:
    """Answer a query with one message, then finish it."""
    try:
        query.reply(key, codec.encode(message), encoding=_encoding(type(message)))
    finally:
        query.drop()


def reply_many(query: zenoh.Query, answers: Sequence[tuple[str, Message]]) -> None:
    """Answer a query with one reply per (key, message), then finish it."""
    try:
        for key, message in answers:
            query.reply(key, codec.encode(message), encoding=_encoding(type(message)))
    finally:
        query.drop()


@contextmanager
def open_bus(settings: HimmSettings, service: str, counters: Counters | None = None) -> Iterator[Bus]:
    """``with open_bus(settings, "mapper") as bus: ...``"""
    bus = Bus(settings, service, counters)
    with bus:
        yield bus
