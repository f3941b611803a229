"""``himm bench stack``: the distributed stack under load, as real processes.

* ``reaction_ms`` (one robot: over at least 40 s, ~250 samples): from a scan's arrival
  on the bus to the arrival of the drive
  command computed from it (matched by the scan's stamp, which the mapper's delta and
  the planner's command carry), both seen by one probe process: the mapper's and
  planner's work plus two zenoh hops. p50 and p99 over the measurement window.
* ``cpu_share``: CPU time of each service process over the window / wall time
  (1.0 = one core).
* ``probe_cpu_share`` and ``other_cpu_share``: the same for this benchmark's own
  process and for everything else on the machine. The figures are only as good as
  the machine was quiet: a run beside other work shows it here.
* ``max_realtime_robots``: the largest number of simulated robots (tried in
  increasing steps) for which every robot's scans keep their 160 ms period (no
  scan skipped by the sonar gateway, >= 99% of the expected commands) and the
  reaction p99 stays under 20 ms.
* ``central_cores_per_robot`` (per step, and at the largest secured fleet measured):
  the CPU share of the central services (router, mapper, planner, archive) over the
  number of robots: what one more robot costs the stack, the simulated robots' own
  gateways (which would run on the robots) left out.
* ``bus_alone_ms`` (one robot, each repeat beside the stack's run): the same reaction
  through the same router and security mode with the services replaced by relays,
  real processes that only republish (:mod:`~himm_services.tools.bench.relay`): a
  "gateway" puts a scan-sized payload every 160 ms, a "mapper" republishes it at the
  size of a delta, a "planner" that at the size of a command (the median sizes the
  probe saw in the stack's run; the deltas' just after its window, from a session of
  their own, so that the probe adds no subscriber to the reaction path while it
  measures). ``services_share`` = (reaction - bus alone) /
  reaction, of the medians (p50 and p99): the part of the reaction that is the
  services' own work and scheduling.
* **secured and insecure**: the stack runs as ``himm up`` runs it, mutual TLS with
  access control, and again on plain TCP. The one-robot reaction is measured
  ``repeats`` times each, interleaved (secured, insecure, secured, ...) so that a
  machine getting busier hurts both alike; the figures are the medians, and the
  overhead is the ratio secured / insecure of those medians, in the same run.

Everything runs on loopback on free ports; each step starts a fresh stack.
"""

from __future__ import annotations

import gc
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from himm.wire import keys
from himm.wire.messages import DriveCommand, ServiceStatus, SonarScan
from himm_services.runtime.bus import Bus, Inbound, Inbox
from himm_services.tools import progress
from himm_services.tools.bench import machine, relay
from himm_services.tools.bench.cpu import machine_busy_s, process_cpu_s
from himm_services.tools.stack import START_ORDER, StackConfig, service_env
from himm_services.tools.up import Supervisor, free_port

#: The largest real-time fleet must reach ``max_realtime_robots``, or else (the simulated
#: robots' own gateways share the machine) ``central_cores_per_robot`` must stay within its floor.
FLOORS = {
    "reaction_p99_ms_one_robot": 3.0,
    "max_realtime_robots": 50,
    "central_cores_per_robot": 0.01,
    "secured_p50_ratio": 1.10,
    "secured_p99_ratio": 1.25,
}
MODES = ("secured", "insecure")
REALTIME_P99_MS = 20.0
#: Share of the expected commands a real-time fleet must get.
REALTIME_COMMANDS = 0.99
SCAN_PERIOD = relay.SCAN_PERIOD
#: The services on the reaction path and the stack's own (the simulated gateways are not).
CENTRAL = ("router", "mapper", "planner", "archive")
#: After the window, commands for scans seen in it are still taken this long [s].
GRACE_S = 0.5
#: After the window, the deltas' sizes are sampled this long [s] (the stack still running).
SIZE_SAMPLE_S = 3.0
#: Payload sizes [bytes] for the bus-alone run when the stack's run saw none.
DEFAULT_SIZES = {"sonar_scan": 1100, "grid_delta": 300, "drive_cmd": 100}


class _Probe:
    """Scans and commands as they arrive, matched by the scan's stamp (or, for the relays
    of the bus-alone run, by the number their payloads start with)."""

    def __init__(self, config: StackConfig, raw: bool = False) -> None:
        self.inbox: Inbox[Inbound] = Inbox(maxlen=1_000_000)
        self.raw = raw
        self.config = config
        self.sizes: dict[str, list[int]] = {topic: [] for topic in DEFAULT_SIZES}
        self.bus = Bus(config.client_settings(), "bench")
        self.bus.__enter__()
        self.bus.subscribe(keys.sonar_scan_key("*"), "sonar_scan", self.inbox)
        self.bus.subscribe(keys.drive_cmd_key("*"), "drive_cmd", self.inbox)
        if not raw:
            self.bus.subscribe("himm/*/status/sonar-gateway", "status", self.inbox)

    def sample_delta_sizes(self, seconds: float) -> None:
        """Take the sizes of the deltas for ``seconds`` (the bus-alone run's payloads),
        after the measurement and from a session of its own: a subscriber to the deltas
        during it would wake this process as each delta goes to the planner, and the
        router would send it one more copy, neither of which the stack does."""
        sizes: Inbox[Inbound] = Inbox(maxlen=100_000)
        with Bus(self.config.client_settings(), "bench") as bus:
            bus.subscribe(keys.grid_delta_key("*"), "grid_delta", sizes)
            time.sleep(seconds)  # the stack runs on meanwhile: a sampling window, not a wait
        self.sizes["grid_delta"] += [len(inbound.payload) for inbound in sizes.drain(100_000)]

    def collect(self, seconds: float) -> tuple[list[float], dict[str, int], dict[str, int], int]:
        """Reaction latencies [ms], commands and scans per robot, scans skipped, over a window.

        Arrivals are stamped in zenoh's callbacks; a cyclic-GC pass in this process would
        hold them back and show up as latency the stack never had, so the collector is
        off while measuring.
        """
        gc.collect()
        gc.freeze()
        gc.disable()
        try:
            return self._collect(seconds)
        finally:
            gc.enable()

    def _scan_id(self, inbound: Inbound) -> tuple[str, int] | None:
        if self.raw:
            number = relay.number_of(inbound.payload)
            return None if number is None else (relay.ROBOT, number)
        cls: type[SonarScan | DriveCommand] = SonarScan if inbound.topic == "sonar_scan" else DriveCommand
        message = self.bus.decode(inbound, cls)
        return None if message is None else (message.robot_id, message.stamp_ns)

    def _collect(self, seconds: float) -> tuple[list[float], dict[str, int], dict[str, int], int]:
        scans: dict[tuple[str, int], float] = {}
        latencies: list[float] = []
        commands: dict[str, int] = {}
        scan_count: dict[str, int] = {}
        skipped = 0
        deadline = time.monotonic() + seconds
        # Commands for scans seen in the window may come just after it: wait for them a
        # little (scans arriving then are not counted), or a fleet loses one per robot.
        while (now := time.monotonic()) < deadline + GRACE_S:
            inbound = self.inbox.take(timeout=0.05)
            if inbound is None:
                continue
            t = inbound.received_ns / 1e6
            if inbound.topic == "sonar_scan":
                if inbound.received_ns / 1e9 < deadline and (scan := self._scan_id(inbound)) is not None:
                    scans[scan] = t
                    scan_count[scan[0]] = scan_count.get(scan[0], 0) + 1
                    self.sizes["sonar_scan"].append(len(inbound.payload))
            elif inbound.topic == "drive_cmd":
                cmd = self._scan_id(inbound)
                if cmd is not None and (sent := scans.pop(cmd, None)) is not None:
                    latencies.append(t - sent)
                    commands[cmd[0]] = commands.get(cmd[0], 0) + 1
                    self.sizes["drive_cmd"].append(len(inbound.payload))
            elif now < deadline:
                status = self.bus.decode(inbound, ServiceStatus)
                if status is not None:
                    skipped = max(skipped, int(status.counters.get("scans_skipped", 0)))
        return latencies, commands, scan_count, skipped

    def median_sizes(self) -> dict[str, int]:
        """Median payload size [bytes] of each flow seen so far."""
        return {
            topic: round(statistics.median(seen)) if seen else DEFAULT_SIZES[topic]
            for topic, seen in self.sizes.items()
        }

    def close(self) -> None:
        self.bus.close()


def _cpu(supervisor: Supervisor) -> dict[str, tuple[int, float]]:
    """(pid, CPU seconds) of each running service; a restarted one has a new pid."""
    out = {}
    for name, child in supervisor.children.items():
        if child.process is not None and child.process.poll() is None:
            out[name] = (child.process.pid, process_cpu_s(child.process.pid))
    return out


def _own_cpu() -> float:
    """CPU seconds this process (the probe) has used, all its threads."""
    return time.process_time()


def _cpu_share(
    before: dict[str, tuple[int, float]], after: dict[str, tuple[int, float]], elapsed: float
) -> dict[str, float | None]:
    return {
        name: (
            round((after[name][1] - pid_cpu[1]) / elapsed, 3)
            if name in after and after[name][0] == pid_cpu[0]
            else None
        )
        for name, pid_cpu in before.items()
    }


def measure(
    robots: int,
    warmup: float,
    window: float,
    data_dir: str,
    with_archive: bool = True,
    secure: bool = True,
    sizes: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Start a stack with ``robots`` robots (secured or not), measure over ``window``
    seconds, stop it. ``sizes`` gets the median payload sizes the probe saw [bytes]."""
    config = StackConfig(
        course="cluttered",
        robots=robots,
        zenoh_endpoint=f"tcp/127.0.0.1:{free_port()}",
        http_port=free_port(),
        data_dir=data_dir,
        api_token="bench-token",
        secure=secure,
    )
    services = tuple(s for s in START_ORDER if s != "archive" or (with_archive and _has_archive()))
    supervisor = Supervisor(config, services=services)
    supervisor.start()
    probe = _Probe(config)
    try:
        stop = threading.Event()

        def keep() -> None:  # restart anything that dies, as himm up would
            while not stop.wait(0.2):
                supervisor.poll()

        threading.Thread(target=keep, daemon=True).start()
        probe.collect(warmup)
        cpu0, busy0, own0, t0 = _cpu(supervisor), machine_busy_s(), _own_cpu(), time.monotonic()
        latencies, commands, scans, skipped = probe.collect(window)
        cpu1, busy1, own1 = _cpu(supervisor), machine_busy_s(), _own_cpu()
        elapsed = time.monotonic() - t0
        if sizes is not None:
            probe.sample_delta_sizes(SIZE_SAMPLE_S)
        stop.set()
    finally:
        probe.close()
        supervisor.stop()
    expected = robots * window / SCAN_PERIOD
    stack_cpu = sum(after - cpu0[name][1] for name, (_, after) in cpu1.items() if name in cpu0)
    probe_cpu = own1 - own0
    p99 = _percentile(latencies, 99)
    shares = _cpu_share(cpu0, cpu1, elapsed)
    central = [shares.get(name) for name in CENTRAL if name in shares]
    if sizes is not None:
        sizes.update(probe.median_sizes())
    return {
        "robots": robots,
        "mode": "secured" if secure else "insecure",
        "reaction_ms": {
            "p50": _round(_percentile(latencies, 50)),
            "p99": _round(p99),
            "samples": len(latencies),
        },
        "commands_share": round(sum(commands.values()) / expected, 3) if expected else 0.0,
        "scans_skipped": skipped,
        "cpu_share": shares,
        "central_cores_per_robot": (
            round(sum(c for c in central if c is not None) / robots, 4)
            if central and None not in central
            else None
        ),
        "probe_cpu_share": round(probe_cpu / elapsed, 3),
        "other_cpu_share": round(max(0.0, busy1 - busy0 - stack_cpu - probe_cpu) / elapsed, 3),
        "restarts": sum(c.restarts for c in supervisor.children.values()),
        "realtime": (
            p99 is not None
            and p99 < REALTIME_P99_MS
            and skipped == 0
            and sum(commands.values()) >= REALTIME_COMMANDS * expected
        ),
    }


def measure_bus(
    warmup: float, window: float, data_dir: str, sizes: dict[str, int], secure: bool = True
) -> dict[str, Any]:
    """The bus alone: a router as the stack runs it (secured or not) and three relay
    processes (gateway -> mapper -> planner, :mod:`~himm_services.tools.bench.relay`)
    carrying payloads of ``sizes`` [bytes]; the reaction from the probe's view, as in
    :func:`measure`."""
    config = StackConfig(
        course="cluttered",
        robots=1,
        zenoh_endpoint=f"tcp/127.0.0.1:{free_port()}",
        http_port=free_port(),
        data_dir=data_dir,
        api_token="bench-token",
        secure=secure,
    )
    supervisor = Supervisor(config, services=("router",))
    supervisor.start()
    relays: list[subprocess.Popen[bytes]] = []
    probe: _Probe | None = None
    try:
        probe = _Probe(config, raw=True)
        out_size = {"gateway": "sonar_scan", "mapper": "grid_delta", "planner": "drive_cmd"}
        base = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
        for role in ("planner", "mapper", "gateway"):  # the source last: its first scan finds the chain
            env = base | service_env(relay.SERVICE[role], config)
            relays.append(
                subprocess.Popen(
                    [
                        sys.executable,
                        "-m",
                        "himm_services.tools.bench.relay",
                        role,
                        str(sizes[out_size[role]]),
                    ],
                    env=env,
                    stdout=subprocess.DEVNULL,
                    start_new_session=True,
                )
            )
        probe.collect(warmup)
        cpu0, t0 = _relay_cpu(relays), time.monotonic()
        latencies, commands, _, _ = probe.collect(window)
        cpu1, elapsed = _relay_cpu(relays), time.monotonic() - t0
    finally:
        if probe is not None:
            probe.close()
        for process in relays:
            process.terminate()
        for process in relays:
            try:
                process.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5.0)
        supervisor.stop()
    return {
        "mode": "secured" if secure else "insecure",
        "bus_alone_ms": {
            "p50": _round(_percentile(latencies, 50)),
            "p99": _round(_percentile(latencies, 99)),
            "samples": len(latencies),
        },
        "commands_share": round(sum(commands.values()) * SCAN_PERIOD / window, 3),
        "payload_bytes": dict(sizes),
        # what moving the bytes costs a Python process on this bus (1.0 = one core)
        "relay_cpu_share": {
            role: round((cpu1[i] - cpu0[i]) / elapsed, 4)
            for i, role in enumerate(("planner", "mapper", "gateway"))
        },
    }


def _relay_cpu(relays: list[subprocess.Popen[bytes]]) -> list[float]:
    """CPU seconds of each relay process so far."""
    return [process_cpu_s(process.pid) for process in relays]


def _has_archive() -> bool:
    try:
        import himm_services.archive.service  # noqa: F401
    except ImportError:
        return False
    return True


def _percentile(values: list[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    index = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[index]


def _round(value: float | None) -> float | None:
    return None if value is None else round(value, 2)


def run(
    steps: tuple[int, ...] = (1, 10, 20, 30, 40, 50),
    warmup: float = 6.0,
    window: float = 15.0,
    repeats: int = 5,
) -> dict[str, Any]:
    """One robot ``repeats`` times per mode, interleaved, each beside a bus-alone run;
    then growing fleets per mode until one is no longer real time."""
    results: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="himm-bench-stack-") as tmp:
        # One robot gives 6 commands a second: measure long enough for ~250 samples,
        # or "p99" is just the single worst event.
        ones: dict[str, list[dict[str, Any]]] = {mode: [] for mode in MODES}
        buses: dict[str, list[dict[str, Any]]] = {mode: [] for mode in MODES}
        one_window = max(window, 40.0)
        one_s = warmup + one_window + GRACE_S
        most_s = len(MODES) * (2 * repeats * one_s + sum(warmup + window + GRACE_S for _ in steps[1:]))
        with progress.bar(most_s, "bench stack (at most)") as bar:
            for i in range(repeats):
                for mode in MODES:
                    secure = mode == "secured"
                    sizes: dict[str, int] = dict(DEFAULT_SIZES)
                    folder = str(Path(tmp) / f"{mode}-1-{i}")
                    ones[mode].append(measure(1, warmup, one_window, folder, secure=secure, sizes=sizes))
                    bar.update(one_s)
                    folder = str(Path(tmp) / f"{mode}-bus-{i}")
                    buses[mode].append(measure_bus(warmup, one_window, folder, sizes, secure=secure))
                    ones[mode][-1]["bus_alone"] = buses[mode][-1]
                    bar.update(one_s)
            results += [r for i in range(repeats) for mode in MODES for r in [ones[mode][i]]]
            for mode in MODES:
                for robots in steps[1:]:
                    result = measure(
                        robots, warmup, window, str(Path(tmp) / f"{mode}-{robots}"), secure=mode == "secured"
                    )
                    results.append(result)
                    bar.update(warmup + window + GRACE_S)
                    if not result["realtime"]:
                        break
    summary = {
        mode: _summary(ones[mode], buses[mode], [r for r in results if r["mode"] == mode]) for mode in MODES
    }
    sec, ins = summary["secured"], summary["insecure"]
    figures = {
        "reaction_p50_ms_one_robot": sec["p50"],
        "reaction_p99_ms_one_robot": sec["p99"],
        "bus_alone_p50_ms": sec["bus_p50"],
        "bus_alone_p99_ms": sec["bus_p99"],
        "services_share_p50": sec["services_share_p50"],
        "services_share_p99": sec["services_share_p99"],
        "max_realtime_robots": sec["max_realtime_robots"],
        "central_cores_per_robot": sec["central_cores_per_robot"],
        "central_cores_per_robot_at": sec["central_cores_per_robot_at"],
        "insecure_reaction_p50_ms_one_robot": ins["p50"],
        "insecure_reaction_p99_ms_one_robot": ins["p99"],
        "insecure_bus_alone_p50_ms": ins["bus_p50"],
        "insecure_bus_alone_p99_ms": ins["bus_p99"],
        "insecure_services_share_p50": ins["services_share_p50"],
        "insecure_services_share_p99": ins["services_share_p99"],
        "insecure_max_realtime_robots": ins["max_realtime_robots"],
        "insecure_central_cores_per_robot": ins["central_cores_per_robot"],
        "secured_p50_ratio": _ratio(sec["p50"], ins["p50"]),
        "secured_p99_ratio": _ratio(sec["p99"], ins["p99"]),
    }
    return {
        "benchmark": "stack",
        "course": "cluttered",
        "window_s": window,
        "repeats": repeats,
        **figures,
        "cpu_share_one_robot": ones["secured"][0]["cpu_share"],
        "steps": results,
        "floors": FLOORS,
        "meets_floors": _meets(figures),
        "machine": machine(),
    }


def _summary(
    ones: list[dict[str, Any]], buses: list[dict[str, Any]], mine: list[dict[str, Any]]
) -> dict[str, Any]:
    def median(runs: list[dict[str, Any]], field: str, q: str) -> float | None:
        values = [r[field][q] for r in runs if r[field][q] is not None]
        return _round(statistics.median(values)) if values else None

    p50, p99 = median(ones, "reaction_ms", "p50"), median(ones, "reaction_ms", "p99")
    bus_p50, bus_p99 = median(buses, "bus_alone_ms", "p50"), median(buses, "bus_alone_ms", "p99")
    realtime = [r["robots"] for r in mine if r["realtime"]]
    # What one more robot costs: the largest fleet measured, where the fixed costs weigh least.
    fleets = [r for r in mine if r.get("central_cores_per_robot") is not None]
    largest = max(fleets, key=lambda r: r["robots"]) if fleets else None
    return {
        "p50": p50,
        "p99": p99,
        "bus_p50": bus_p50,
        "bus_p99": bus_p99,
        "services_share_p50": _share(p50, bus_p50),
        "services_share_p99": _share(p99, bus_p99),
        "max_realtime_robots": max(realtime) if realtime else 0,
        "central_cores_per_robot": largest["central_cores_per_robot"] if largest else None,
        "central_cores_per_robot_at": largest["robots"] if largest else None,
    }


def _share(reaction: float | None, bus: float | None) -> float | None:
    """(reaction - bus alone) / reaction: the services' own part of the reaction."""
    return None if reaction is None or bus is None or not reaction else round((reaction - bus) / reaction, 3)


def _ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or not b else round(a / b, 3)


def _meets(f: dict[str, Any]) -> bool:
    def within(key: str) -> bool:
        return f[key] is not None and f[key] <= FLOORS[key]

    # 50 robots in real time, or (the simulated robots' gateways take the rest of the
    # machine) the central services within their floor per robot.
    fleet = f["max_realtime_robots"] >= FLOORS["max_realtime_robots"] or within("central_cores_per_robot")
    return (
        within("reaction_p99_ms_one_robot")
        and fleet
        and within("secured_p50_ratio")
        and within("secured_p99_ratio")
    )


def readme_section(result: dict[str, Any]) -> str:
    """The README's stack-benchmark table for a result of :func:`run`."""
    from himm_services.tools.readme import markdown_table

    rows = []
    for step in result["steps"]:
        cpu = step["cpu_share"]
        bus = step.get("bus_alone", {}).get("bus_alone_ms")
        central = step.get("central_cores_per_robot")
        rows.append(
            [
                step["mode"],
                step["robots"],
                step["reaction_ms"]["p50"],
                step["reaction_ms"]["p99"],
                f"{bus['p50']} / {bus['p99']}" if bus else "",
                f"{step['commands_share']:.0%}",
                step["scans_skipped"],
                ", ".join(f"{name} {share:.2f}" for name, share in cpu.items() if share is not None),
                "" if central is None else f"{central:.4f}",
                f"{step['probe_cpu_share']:.2f} / {step['other_cpu_share']:.2f}",
                "yes" if step["realtime"] else "no",
            ]
        )
    floors = result["floors"]
    return (
        markdown_table(
            [
                "bus",
                "robots",
                "reaction p50 [ms]",
                "reaction p99 [ms]",
                "bus alone p50 / p99 [ms]",
                "commands per scan",
                "scans skipped",
                "CPU share per service (1.0 = one core)",
                "central cores per robot",
                "probe / rest of the machine",
                "real time",
            ],
            rows,
        )
        + "\nReaction: from a scan's arrival at a probe to the arrival of the drive command computed "
        "from it, i.e. the mapper's and the planner's work and three zenoh transfers (sonar gateway -> "
        "mapper -> planner -> probe), each through the router. "
        "Bus alone: the same three transfers through the same router and security, right after each "
        "one-robot run, with the services replaced by relay processes that only republish payloads of "
        "the sizes the probe saw (scan, delta, command); the services' share is (reaction - bus "
        "alone) / reaction. Central cores per robot: router, mapper, planner and archive together, "
        "over the robots (the simulated robots' gateways are left out: they stand in for the robots). "
        f"On `{result['course']}`, {result['window_s']:.0f} s per step (40 s with one robot), "
        f"{result['machine']['cpus']} CPUs; the probe's CPU and the rest of the machine's are in cores. "
        f"One robot {result['repeats']} times per bus, interleaved: medians secured p50 "
        f"{result['reaction_p50_ms_one_robot']} / p99 {result['reaction_p99_ms_one_robot']} ms (bus "
        f"alone {result['bus_alone_p50_ms']} / {result['bus_alone_p99_ms']} ms, services' share "
        f"{_percent(result['services_share_p50'])} / {_percent(result['services_share_p99'])}), insecure "
        f"{result['insecure_reaction_p50_ms_one_robot']} / "
        f"{result['insecure_reaction_p99_ms_one_robot']} ms (bus alone "
        f"{result['insecure_bus_alone_p50_ms']} / {result['insecure_bus_alone_p99_ms']} ms): "
        f"secured / insecure {result['secured_p50_ratio']} (p50), {result['secured_p99_ratio']} (p99). "
        f"Largest real-time fleet: secured {result['max_realtime_robots']}, insecure "
        f"{result['insecure_max_realtime_robots']}; central cores per robot (secured, "
        f"{result['central_cores_per_robot_at']} robots): {result['central_cores_per_robot']}. "
        f"Floors (secured): p99 <= {floors['reaction_p99_ms_one_robot']:.0f} ms with one robot; >= "
        f"{floors['max_realtime_robots']} robots in real time (p99 < {REALTIME_P99_MS:.0f} ms, >= "
        f"{REALTIME_COMMANDS:.0%} of the commands) or at most {floors['central_cores_per_robot']} "
        f"central cores per robot; at most "
        f"{floors['secured_p50_ratio']}x / {floors['secured_p99_ratio']}x the insecure p50 / p99; "
        f"met: {result['meets_floors']}.\n"
    )


def _percent(share: float | None) -> str:
    return "?" if share is None else f"{share:.0%}"
