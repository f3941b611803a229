"""What every service process shares: logging, clean stop on SIGTERM/SIGINT, status.

A service's ``main(argv)`` loads its settings (a bad one exits with status 2 and the
variable's name), opens the bus and runs its loop until :data:`Runtime.stopping` is
set; then it publishes a last "stopping" status and closes zenoh cleanly.
"""

from __future__ import annotations

import gc
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Sized
from typing import TypeVar

from himm_services.runtime.bus import Counters
from himm_services.runtime.settings import HimmSettings, SettingsError, load_settings

S = TypeVar("S", bound=HimmSettings)
T = TypeVar("T")

#: A cycle slower than this [s] shows up in the reaction latency's tail: it is counted.
SLOW_CYCLE_S = 0.010


class LogLimiter:
    """At most one log line per ``period`` seconds per key; the lines held back are
    counted and the next line says how many (a repeated event stays visible in the
    counters without flooding the log)."""

    def __init__(self, period: float = 10.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.period = period
        self.clock = clock
        self._last: dict[str, float] = {}
        self._held: dict[str, int] = {}

    def allow(self, key: str) -> int | None:
        """None: hold this one back. Otherwise how many were held back since the last."""
        now = self.clock()
        if now - self._last.get(key, -float("inf")) < self.period:
            self._held[key] = self._held.get(key, 0) + 1
            return None
        self._last[key] = now
        return self._held.pop(key, 0)


class Runtime:
    """A stop event wired to SIGTERM and SIGINT, and a rate-limited status clock."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.stopping = threading.Event()
        self.log = logging.getLogger(f"himm.{name}")
        self._next_status = 0.0

    def install_signal_handlers(self) -> None:
        def stop(signum: int, _frame: object) -> None:
            self.log.info("received %s, stopping", signal.Signals(signum).name)
            self.stopping.set()

        signal.signal(signal.SIGTERM, stop)
        signal.signal(signal.SIGINT, stop)

    def timed(
        self, handle: Callable[[T], None], item: T, what: str, counters: Counters, backlog: Sized
    ) -> None:
        """``handle(item)``; a cycle slower than :data:`SLOW_CYCLE_S` is counted as
        ``slow_cycles`` and logged (debug) with how much is still queued in ``backlog``."""
        started = time.perf_counter()
        handle(item)
        took = time.perf_counter() - started
        if took > SLOW_CYCLE_S:
            counters.add("slow_cycles")
            self.log.debug("slow %s cycle: %.1f ms (%d queued)", what, took * 1e3, len(backlog))

    def settled(self) -> None:
        """Call once set up (kernels compiled or loaded, the bus open), before the loop:
        what was made so far lives as long as the process, so it joins what
        :func:`run_service` moved out of the cyclic collector's sight at start."""
        gc.collect()
        gc.freeze()

    def status_due(self, period_s: float) -> bool:
        """True once every ``period_s`` seconds (monotonic clock)."""
        now = time.monotonic()
        if now >= self._next_status:
            self._next_status = now + period_s
            return True
        return False


def setup_logging(level: str) -> None:
    logging.basicConfig(
        level=getattr(logging, level, logging.INFO),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        stream=sys.stderr,
        force=True,
    )


def start(name: str, settings_cls: type[S]) -> tuple[S, Runtime] | None:
    """Load settings and set up logging and signals; None (after a message) on bad settings."""
    try:
        settings = load_settings(settings_cls)
    except SettingsError as exc:
        sys.stderr.write(f"himm service {name}: bad setting: {exc}\n")
        return None
    setup_logging(settings.log_level)
    runtime = Runtime(name)
    runtime.install_signal_handlers()
    return settings, runtime


def run_service(name: str, settings_cls: type[S], body: Callable[[S, Runtime], None]) -> int:
    """Run a service body with its settings; the process's exit status."""
    started = start(name, settings_cls)
    if started is None:
        return 2
    settings, runtime = started
    runtime.log.info("starting (robots %s)", ",".join(settings.robots))
    # Everything imported so far (numba, zenoh, the cores) lives as long as the process:
    # move it out of the collector's sight, so cyclic-GC pauses stay short on the
    # reaction path (they were the tail of the scan -> command latency).
    gc.collect()
    gc.freeze()
    from himm_services.runtime.bus import BusError

    try:
        body(settings, runtime)
    except BusError as exc:  # e.g. the router is not up yet: exit, the supervisor restarts us
        runtime.log.error("%s", exc)
        return 1
    runtime.log.info("stopped")
    return 0
