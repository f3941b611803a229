"""``himm up``: the whole stack as local processes, supervised.

Starts every service of :mod:`himm_services.tools.stack` as its own OS process (zenoh on
loopback through ``himm service router``), prefixes and forwards their logs, restarts
a service that dies (logging the restart, with a growing back-off), and on Ctrl-C or
SIGTERM stops them all cleanly: SIGTERM in reverse start order, SIGKILL for any that
has not exited after a grace period.
"""

from __future__ import annotations

import collections
import io
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from himm_services.tools import local_stack
from himm_services.tools.stack import (
    START_ORDER,
    SecurityMissing,
    StackConfig,
    prepare_security,
    service_env,
)


@dataclass
class Child:
    name: str
    env: dict[str, str]
    process: subprocess.Popen[str] | None = None
    restarts: int = 0
    next_start: float = 0.0
    lines: collections.deque[str] = field(default_factory=lambda: collections.deque(maxlen=2000))
    started_at: float = 0.0
    pump: threading.Thread | None = None


class Supervisor:
    """Runs the stack's processes; usable from ``himm up`` and from tests.

    Args:
        config: the stack to run.
        services: which services (default: all, in start order).
        echo: where prefixed log lines go (None: kept in memory only).
        restart: restart services that exit.
        prepare: make (or renew) the stack's security material first (off: only
            describe the stack, as the compose check does).
        wrap: a command prefix per service, e.g. ``ip netns exec robot`` for the
            robot-side services (:class:`~himm_services.tools.chaos.network.RobotNetwork`).
    """

    def __init__(
        self,
        config: StackConfig,
        services: tuple[str, ...] = START_ORDER,
        echo: Callable[[str], None] | None = None,
        restart: bool = True,
        log_dir: Path | None = None,
        prepare: bool = True,
        wrap: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        self.config = config
        self.echo = echo
        self.restart = restart
        self.log_dir = log_dir
        self.wrap = dict(wrap or {})
        if log_dir is not None:
            log_dir.mkdir(parents=True, exist_ok=True)  # or every service's log pump dies at start
        self._lock = threading.Lock()
        self.events: list[str] = []
        if prepare:
            prepare_security(config)  # certificates, ACL and token first: the services read them
        base = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
        self.children = {name: Child(name, base | service_env(name, config)) for name in services}
        self.stopping = False

    # -------------------------------------------------------------- lifecycle
    def start(self) -> None:
        for child in self.children.values():
            self._spawn(child)
            if child.name == "router":
                wait_for_endpoint(self.config.zenoh_endpoint)  # clients in client mode fail fast

    def _spawn(self, child: Child) -> None:
        child.process = subprocess.Popen(
            [
                *self.wrap.get(child.name, ()),
                sys.executable,
                "-m",
                "himm_services.cli",
                "service",
                child.name,
            ],
            env=child.env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
            start_new_session=True,
            preexec_fn=_background if _background_child(child) else _die_with_parent,
        )
        child.started_at = time.monotonic()
        child.pump = threading.Thread(target=self._pump, args=(child, child.process), daemon=True)
        child.pump.start()

    def _pump(self, child: Child, process: subprocess.Popen[str]) -> None:
        assert process.stdout is not None
        log = (self.log_dir / f"{child.name}.log").open("a") if self.log_dir else None
        for line in process.stdout:
            line = line.rstrip("\n")
            child.lines.append(line)
            if log is not None:
                log.write(line + "\n")
                log.flush()
            if self.echo is not None:
                with self._lock:  # one line at a time from many pump threads
                    self.echo(f"{child.name:>13} | {line}")
        process.stdout.close()
        if log is not None:
            log.close()

    def note(self, text: str) -> None:
        with self._lock:
            self.events.append(text)
            if self.echo is not None:
                self.echo(f"{'himm up':>13} | {text}")

    def poll(self) -> None:
        """Restart any service that has exited (call periodically)."""
        now = time.monotonic()
        for child in self.children.values():
            process = child.process
            if self.stopping or process is None or process.poll() is None:
                continue
            if not self.restart:
                continue
            if child.next_start == 0.0:
                # Back off if it keeps dying right after starting.
                quick = now - child.started_at < 5.0
                delay = min(5.0, 0.25 * (2 ** min(child.restarts, 5))) if quick else 0.25
                child.next_start = now + delay
                self.note(
                    f"{child.name} exited with status {process.returncode}; restarting in {delay:.2f} s"
                )
            elif now >= child.next_start:
                child.next_start = 0.0
                child.restarts += 1
                self._spawn(child)
                self.note(f"restarted {child.name} (restart #{child.restarts})")

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        """Send ``sig`` to one service (tests use it to crash a service)."""
        process = self.children[name].process
        if process is not None and process.poll() is None:
            os.killpg(process.pid, sig)

    def stop(self, grace: float = 5.0) -> None:
        """SIGTERM everything in reverse start order, then SIGKILL what is left."""
        self.stopping = True
        running = [
            c
            for c in reversed(list(self.children.values()))
            if c.process is not None and c.process.poll() is None
        ]
        for child in running:
            try:
                os.killpg(child.process.pid, signal.SIGTERM)  # type: ignore[union-attr]
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace
        for child in running:
            assert child.process is not None
            try:
                child.process.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                self.note(f"{child.name} did not stop within {grace:.0f} s; killing it")
                os.killpg(child.process.pid, signal.SIGKILL)
                child.process.wait(timeout=5)
        for child in self.children.values():
            if child.pump is not None:
                child.pump.join(timeout=2.0)  # it closes the pipe when the output ends

    def __enter__(self) -> Supervisor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


def _die_with_parent() -> None:
    """In the child, before exec: get SIGTERM if the supervisor dies (Linux), so a
    killed ``himm up`` never leaves services running without it."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _background_child(child: Child) -> bool:
    """Off the reaction path: the simulator backends (they stand in for hardware that would
    run elsewhere) and the archive (versions, pictures, REST: seconds matter there, not
    milliseconds)."""
    simulated = (
        child.name in ("sonar-gateway", "drive-gateway") and child.env.get("HIMM_BACKEND", "sim") == "sim"
    )
    return simulated or child.name == "archive"


def _background() -> None:
    """Simulated hardware and the archive run at a lower priority (nice 5) than the services
    on the reaction path (router, mapper, planner), which then win the cores on wake-up."""
    _die_with_parent()
    os.nice(5)


def busy_ports(config: StackConfig) -> list[str]:
    """The stack's listening addresses that something else already holds.

    A second stack on a taken zenoh port would not fail: its router dies, and its
    services join the first stack's bus, two simulators driving one robot id.
    """
    import socket

    host, _, port = config.zenoh_endpoint.split("/", 1)[1].rpartition(":")
    busy = []
    addresses = [("zenoh", (host.strip("[]"), int(port)))]
    if "archive" in config.services:
        addresses.append(("REST", (config.http_host, config.http_port)))
    for what, address in addresses:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as servers do: TIME_WAIT is free
            try:
                s.bind(address)
            except OSError:
                busy.append(f"{what} port {address[1]} on {address[0]}")
    return busy


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on ``host`` that nothing listens on right now."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def wait_for_endpoint(endpoint: str, timeout: float = 15.0) -> bool:
    """Wait until a ``tcp/`` or ``tls/host:port`` endpoint accepts TCP connections."""
    import socket

    host, _, port = endpoint.split("/", 1)[1].rpartition(":")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=0.5):
                return True
        except OSError:
            time.sleep(0.05)
    return False


def start_notes(config: StackConfig) -> list[str]:
    """What ``himm up`` tells its user at start: where things are and how to connect."""
    if config.role == "robot":
        return robot_notes(config)
    if config.secure:
        bus = (
            f"zenoh at {config.bus_endpoint} (mutual TLS, access control; "
            f"certificates in {config.security_dir})"
        )
        connect = f"--connect {config.client_endpoint} --identity {config.identity_dir('monitor')}"
    else:
        bus = f"zenoh at {config.bus_endpoint}, INSECURE: no TLS, no access control (closed lab network only)"
        connect = f"--connect {config.client_endpoint}"
    token_from = (
        f"--token, kept in {config.token_file}" if config.api_token is not None else str(config.token_file)
    )
    what = (
        "the fleet's router and archive (robots connect with himm up --role robot --fleet "
        f"tls/THIS-HOST:{config.zenoh_endpoint.rpartition(':')[2]})"
        if config.role == "fleet"
        else f"{len(config.robot_ids)} robot(s) on {config.course}"
    )
    return [
        f"stack up: {what}; {bus}",
        f"console: http://{config.http_host}:{config.http_port}/ (in a browser)",
        f"REST API: http://{config.http_host}:{config.http_port}/docs (maps: /maps, robots: /robots)",
        f"REST write token (from {token_from}): {config.token()}",
        "watch: himm monitor --robot r1 (on this machine it finds the stack itself)",
        f"or, naming the router: himm monitor --robot r1 {connect}",
        "Foxglove: himm foxglove",
        "stop: Ctrl-C",
    ]


def robot_notes(config: StackConfig) -> list[str]:
    """What ``himm up --role robot`` tells its user."""
    fleet = config.fleet_bus_endpoint or "no fleet (--fleet): this robot alone"
    return [
        f"robot up: {', '.join(config.robot_ids)} on {config.course}; router at {config.bus_endpoint}, "
        f"meshed to the fleet's router at {fleet}",
        "it maps and avoids obstacles with its own services: without the fleet's link it keeps going",
        f"watch here: himm monitor --robot {config.robot_ids[0]} (or on the fleet's machine)",
        "stop: Ctrl-C",
    ]


def up(config: StackConfig, duration: float | None = None) -> int:
    """Run the stack until Ctrl-C / SIGTERM (or ``duration`` seconds); the exit status."""
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    busy = busy_ports(config)
    if busy:
        sys.stderr.write(
            f"himm up: {' and '.join(busy)} in use (another stack, or zenohd?); "
            "choose others with --zenoh-port / --http-port\n"
        )
        return 2
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if isinstance(sys.stdout, io.TextIOWrapper):
        sys.stdout.reconfigure(line_buffering=True)
    Path(config.data_dir).mkdir(parents=True, exist_ok=True)

    def echo(line: str) -> None:
        sys.stdout.write(line + "\n")

    try:
        supervisor = Supervisor(config, services=config.services, echo=echo)
    except SecurityMissing as exc:
        sys.stderr.write(f"himm up: {exc}\n")
        return 2
    supervisor.start()
    state = local_stack.write(local_stack.LocalStack.of(config, os.getpid()))
    for line in start_notes(config):
        supervisor.note(line)
    supervisor.note(f"the tools find this stack through {state}")
    deadline = None if duration is None else time.monotonic() + duration
    try:
        while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
            supervisor.poll()
            stop.wait(0.1)
    finally:
        local_stack.remove(os.getpid(), state)
        supervisor.note("stopping")
        supervisor.stop()
        supervisor.note("stopped")
    return 0
