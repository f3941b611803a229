"""Prometheus metrics of the archive: HTTP requests (count, latency) and archive counters,
and (:class:`StackCollector`) the counters every service of the stack publishes in its
status, so one scrape of the archive sees the whole stack.

Each app gets its own :class:`prometheus_client.CollectorRegistry`, so several apps
(tests) never clash over the process-wide default registry.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Histogram, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.registry import Collector

from himm_services.archive.fleet import StatusView

#: Archive counters (names in :class:`~himm_services.runtime.bus.Counters`) -> help text.
ARCHIVE_COUNTERS = {
    "resyncs": "snapshots applied to a replica (after a start, a gap or a new map)",
    "snapshot_queries": "snapshot queries sent to mappers",
    "snapshot_queries_unanswered": "snapshot queries no mapper answered",
    "deltas_rejected": "deltas the grid refused (CV out of range, cell beyond the extent)",
    "versions_written": "map versions committed to storage",
    "version_write_errors": "map versions that could not be written",
    "versions_unchanged": "map versions not written: the same cells as the map's current version",
    "versions_not_incremental": "map versions written whole: the current version was not the one "
    "the changed tiles were on",
    "versions_pruned": "map versions deleted by the retention policy",
    "prune_errors": "retention passes over a map that failed (storage errors)",
    "goals_published": "goals published on the bus",
    "worker_errors": "unexpected errors in the archive worker",
}
REPLICA_COUNTERS = {
    "deltas_applied": "grid deltas applied to replicas",
    "gaps": "gaps in delta sequence numbers",
    "map_changes": "deltas of a new map id (a mapper restart)",
    "duplicates": "deltas already applied, dropped",
    "buffer_overflows": "deltas dropped from a replica's buffer while waiting for a snapshot",
    "far_ahead": "deltas far ahead of a replica's seq (an outage longer than its window, or a "
    "forgery): a snapshot is asked for to tell",
    "conflicts": "deltas of a seq already applied with other cells (a forgery): a resync",
}
STORAGE_COUNTERS = {
    "tile_cache_hits": "stored tiles a load found decoded in memory",
    "tile_cache_misses": "stored tiles a load read and decoded",
}
CONTENT_TYPE = CONTENT_TYPE_LATEST


class ArchiveCollector(Collector):
    """Reads the archive's counters at scrape time."""

    def __init__(
        self,
        counters: Callable[[], dict[str, int]],
        totals: Callable[[], dict[str, int]],
        gauges: Callable[[], dict[str, float]],
        storage: Callable[[], dict[str, int]] = dict,
    ) -> None:
        self._counters = counters
        self._totals = totals
        self._gauges = gauges
        self._storage = storage

    def collect(self) -> Iterator[Any]:
        counters = self._counters()
        for name, text in ARCHIVE_COUNTERS.items():
            yield CounterMetricFamily(f"himm_archive_{name}", text, value=counters.get(name, 0))
        malformed = sum(v for k, v in counters.items() if k.startswith("malformed_"))
        yield CounterMetricFamily(
            "himm_archive_malformed_messages", "malformed messages dropped", value=malformed
        )
        totals = self._totals()
        for name, text in REPLICA_COUNTERS.items():
            yield CounterMetricFamily(f"himm_archive_{name}", text, value=totals.get(name, 0))
        storage = self._storage()
        for name, text in STORAGE_COUNTERS.items():
            if name in storage:
                yield CounterMetricFamily(f"himm_archive_{name}", text, value=storage[name])
        for name, value in self._gauges().items():
            yield GaugeMetricFamily(f"himm_archive_{name}", name.replace("_", " "), value=value)


#: A counter's name in the exposition: ``himm_<name>``, with what Prometheus does not
#: allow in a name replaced by "_".
_NOT_IN_NAME = re.compile(r"[^a-zA-Z0-9_]")


def stack_metric_name(counter: str) -> str:
    """The exposition name of a status counter: ``received_odometry`` -> ``himm_received_odometry``."""
    return "himm_" + _NOT_IN_NAME.sub("_", counter)


class StackCollector(Collector):
    """Every service's status counters at scrape time, labelled ``service`` and ``robot``
    (``*`` for a service serving every robot), as gauges: each is the value the service
    last reported. ``himm_service_up`` is 1 while a service reports "ok" and its status is
    fresh (``stale_s``), and ``himm_service_status_age_seconds`` the age of its last status.
    """

    def __init__(
        self,
        statuses: Callable[[], Sequence[StatusView]],
        stale_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._statuses = statuses
        self._stale_s = stale_s
        self._clock = clock  # the clock the statuses' ``received_s`` are on [s]

    def collect(self) -> Iterator[Any]:
        statuses = self._statuses()
        now = self._clock()
        up = GaugeMetricFamily(
            "himm_service_up",
            "1 while the service reports ok and its status is fresh",
            labels=["service", "robot"],
        )
        age = GaugeMetricFamily(
            "himm_service_status_age_seconds", "seconds since its last status", labels=["service", "robot"]
        )
        families: dict[str, GaugeMetricFamily] = {}
        for status in statuses:
            labels = [status.service, status.robot_id]
            seconds = max(0.0, now - status.received_s)
            up.add_metric(labels, 1.0 if status.state == "ok" and seconds <= self._stale_s else 0.0)
            age.add_metric(labels, round(seconds, 3))
            for counter, value in status.counters.items():
                name = stack_metric_name(counter)
                family = families.get(name)
                if family is None:
                    text = f"status counter {counter!r} of each service (the value it last reported)"
                    family = families[name] = GaugeMetricFamily(name, text, labels=["service", "robot"])
                family.add_metric(labels, float(value))
        yield up
        yield age
        yield from families.values()


class HttpMetrics:
    """Request counter and latency histogram, labelled by method, route template and status."""

    def __init__(self, registry: CollectorRegistry) -> None:
        self.registry = registry
        self.requests = Counter(
            "http_requests", "HTTP requests answered", ["method", "route", "status"], registry=registry
        )
        self.latency = Histogram(
            "http_request_duration_seconds",
            "time to answer an HTTP request",
            ["method", "route"],
            buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0),
            registry=registry,
        )

    def render(self) -> bytes:
        return generate_latest(self.registry)


class MetricsMiddleware:
    """Pure ASGI middleware timing every HTTP request."""

    def __init__(self, app: Any, metrics: HttpMetrics) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        status = [500]

        async def send_status(message: dict) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
            await send(message)

        try:
            await self.app(scope, receive, send_status)
        finally:
            route = scope.get("route")
            path = getattr(route, "path", None) or "unmatched"
            method = scope.get("method", "?")
            self.metrics.requests.labels(method, path, str(status[0])).inc()
            self.metrics.latency.labels(method, path).observe(time.perf_counter() - start)
