"""``himm bench fleet``: what the fleet's machine costs per robot in a split deployment.

Each robot's services run on "its computer" (a network namespace of its own, see
:mod:`himm_services.tools.split_stack`: router, gateways, mapper, planner), the fleet's
router and archive in this namespace, the routers meshed over mutual TLS. For each
fleet size the robots drive the cluttered course (each alone on it); once every robot
is online in the archive, the CPU time of the fleet's router and archive is taken over
the window:

* ``fleet_router_cpu_share``, ``archive_cpu_share``: CPU seconds / wall seconds (1.0 =
  one core), and the same divided by the number of robots (``*_per_robot``);
* ``per_robot_slope``: the least-squares slope of each against the number of robots
  (what one more robot costs, without the fixed part), over the sizes measured;
* ``robot_router_cpu_share``: a robot's own router, the mean over robots (for scale:
  what the mesh costs on the robot's side), and ``fleet_router_per_robot_vs_robot_router``,
  the fleet router's share per robot over it, both measured in the same window;
* ``deltas_per_s``: grid deltas the archive applied per second (the traffic the fleet's
  router carried: zenoh routes to the fleet only what the fleet subscribes to, the
  coalesced grid deltas (one a robot a period while its map changes), robot states,
  statuses and liveliness, not the robots' scans, per-scan deltas or commands);
* ``other_cpu_share``: everything else on the machine (the robots' services share its
  cores here; on real robots they would not);
* ``fleet_cores_per_robot``: the two slopes together, what one more robot costs the
  fleet's machine in cores, against :data:`FLOOR_CORES_PER_ROBOT` (``meets_floor``).

Needs root (network namespaces). Fleet sizes are limited by this machine: every robot
is five processes on the same cores.
"""

from __future__ import annotations

import re
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import psutil

from himm_services.mapper.service import COALESCED_PERIOD_S
from himm_services.tools import progress
from himm_services.tools.bench import machine
from himm_services.tools.bench.cpu import machine_busy_s, process_cpu_s
from himm_services.tools.chaos.network import unavailable
from himm_services.tools.split_stack import SplitStack
from himm_services.tools.up import Supervisor

COURSE = "cluttered"
#: The namespaces' subnets start here (10.213.N.0/30), away from the tests' own.
FIRST_INDEX = 150


#: What one more robot may cost the fleet's machine at most [cores] (the performance
#: issue's floor for the central services when the simulated robots fill the machine).
FLOOR_CORES_PER_ROBOT = 0.01


def _cpu(supervisor: Supervisor, name: str) -> tuple[int, float] | None:
    child = supervisor.children[name]
    if child.process is None or child.process.poll() is not None:
        return None
    try:
        return child.process.pid, process_cpu_s(child.process.pid)
    except psutil.NoSuchProcess:
        return None


def _metric(client: httpx.Client, name: str) -> float:
    match = re.search(rf"^{re.escape(name)}(?:\{{[^}}]*\}})? (\S+)$", client.get("/metrics").text, re.M)
    return float(match.group(1)) if match else 0.0


def _all_online(client: httpx.Client, robots: int) -> bool:
    try:
        listed = client.get("/robots").json()["robots"]
    except (httpx.HTTPError, ValueError, KeyError):
        return False
    return sum(1 for r in listed if r["online"]) >= robots


def _deltas_flowing(client: httpx.Client, robots: int, probe_s: float = 3.0) -> bool:
    """Whether the archive takes at least half the robots' coalesced grid deltas (one a
    period each while the robots drive) over ``probe_s`` [s]."""
    before = _metric(client, "himm_archive_deltas_applied_total")
    time.sleep(probe_s)
    after = _metric(client, "himm_archive_deltas_applied_total")
    return after - before >= 0.5 * robots * probe_s / COALESCED_PERIOD_S


def measure(robots: int, window: float, root: Path, startup_timeout: float = 180.0) -> dict[str, Any]:
    """One fleet size: start the split stack, wait for every robot, measure, stop."""
    stack = SplitStack(root, robots=robots, course=COURSE, first_index=FIRST_INDEX, api_token="bench-token")
    with stack, httpx.Client(base_url=stack.api, timeout=10) as client:
        assert stack.fleet is not None
        deadline = time.monotonic() + startup_timeout
        while not _all_online(client, robots):
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"{robots} robot(s) not all online in the archive after {startup_timeout:.0f} s"
                )
            stack.poll()
            time.sleep(0.5)
        # Online is a status; a mapper still compiling its kernels (a cold numba cache)
        # sends no deltas yet. The window starts once every robot's deltas arrive.
        while not _deltas_flowing(client, robots):
            if time.monotonic() > deadline:
                raise RuntimeError(
                    f"{robots} robot(s)' grid deltas not reaching the archive after {startup_timeout:.0f} s"
                )
            stack.poll()
        names = ("router", "archive")
        routers = [h.supervisor for h in stack.hosts]
        fleet0 = {n: _cpu(stack.fleet, n) for n in names}
        robot0 = [_cpu(s, "router") for s in routers]
        deltas0, busy0, t0 = (
            _metric(client, "himm_archive_deltas_applied_total"),
            machine_busy_s(),
            time.monotonic(),
        )
        end = t0 + window
        while time.monotonic() < end:
            stack.poll()
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))
        fleet1 = {n: _cpu(stack.fleet, n) for n in names}
        robot1 = [_cpu(s, "router") for s in routers]
        deltas1, busy1, elapsed = (
            _metric(client, "himm_archive_deltas_applied_total"),
            machine_busy_s(),
            time.monotonic() - t0,
        )
        restarts = sum(c.restarts for s in stack.supervisors() for c in s.children.values())

    def share(a: tuple[int, float] | None, b: tuple[int, float] | None) -> float | None:
        return round((b[1] - a[1]) / elapsed, 4) if a and b and a[0] == b[0] else None  # None: it restarted

    fleet = {n: share(fleet0[n], fleet1[n]) for n in names}
    own = [s for a, b in zip(robot0, robot1, strict=True) if (s := share(a, b)) is not None]
    measured = sum(v for v in fleet.values() if v is not None)
    return {
        "robots": robots,
        "window_s": round(elapsed, 1),
        "fleet_router_cpu_share": fleet["router"],
        "archive_cpu_share": fleet["archive"],
        "fleet_router_cpu_per_robot": _per(fleet["router"], robots),
        "archive_cpu_per_robot": _per(fleet["archive"], robots),
        "robot_router_cpu_share": (robot_router := round(sum(own) / len(own), 4) if own else None),
        "fleet_router_per_robot_vs_robot_router": (
            round(fleet["router"] / robots / robot_router, 2) if fleet["router"] and robot_router else None
        ),
        "deltas_per_s": round((deltas1 - deltas0) / elapsed, 1),
        "other_cpu_share": round(max(0.0, busy1 - busy0 - measured * elapsed) / elapsed, 3),
        "restarts": restarts,
    }


def _per(value: float | None, robots: int) -> float | None:
    return None if value is None else round(value / robots, 4)


def _slope(points: list[tuple[int, float]]) -> float | None:
    """Least-squares slope of y against x (None with fewer than two sizes)."""
    if len({x for x, _ in points}) < 2:
        return None
    n = len(points)
    mx = sum(x for x, _ in points) / n
    my = sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    return round(sum((x - mx) * (y - my) for x, y in points) / sxx, 4)


def run(robots: tuple[int, ...] = (1, 5, 10), window: float = 15.0) -> dict[str, Any]:
    """Every fleet size in turn, a fresh split stack each; the JSON document."""
    reason = unavailable()
    if reason is not None:
        raise RuntimeError(f"himm bench fleet needs network namespaces: {reason}")
    steps = []
    with tempfile.TemporaryDirectory(prefix="himm-bench-fleet-") as tmp:
        for i, n in enumerate(progress.track(robots, len(robots), "fleet sizes", "size")):
            steps.append(measure(n, window, Path(tmp) / f"step{i}"))
    slopes = {
        key: _slope([(s["robots"], s[key]) for s in steps if s[key] is not None])
        for key in ("fleet_router_cpu_share", "archive_cpu_share")
    }
    per_robot = fleet_cores_per_robot(slopes)
    return {
        "bench": "fleet",
        "course": COURSE,
        "machine": machine(),
        "steps": steps,
        "per_robot_slope": slopes,
        "fleet_cores_per_robot": per_robot,
        "floor_cores_per_robot": FLOOR_CORES_PER_ROBOT,
        "meets_floor": per_robot is not None and per_robot <= FLOOR_CORES_PER_ROBOT,
    }


def fleet_cores_per_robot(slopes: dict[str, float | None]) -> float | None:
    """What one more robot costs the fleet's machine [cores]: its router's and the
    archive's slopes together (None if either could not be measured)."""
    router, archive = slopes["fleet_router_cpu_share"], slopes["archive_cpu_share"]
    return None if router is None or archive is None else round(router + archive, 4)


def readme_section(result: dict[str, Any]) -> str:
    """The README's fleet table (``--update-readme``)."""
    from himm_services.tools.readme import markdown_table

    def pct(value: float | None) -> str:
        return "-" if value is None else f"{100 * value:.1f}%"

    def pct2(value: float | None) -> str:
        return "-" if value is None else f"{100 * value:.2f}%"

    rows = [
        [
            s["robots"],
            pct(s["fleet_router_cpu_share"]),
            pct(s["fleet_router_cpu_per_robot"]),
            pct(s["archive_cpu_share"]),
            pct(s["archive_cpu_per_robot"]),
            pct(s["robot_router_cpu_share"]),
            s["deltas_per_s"],
            pct(s["other_cpu_share"]),
        ]
        for s in result["steps"]
    ]
    table = markdown_table(
        [
            "robots",
            "fleet router CPU",
            "per robot",
            "archive CPU",
            "per robot",
            "a robot's router CPU",
            "grid deltas/s into the archive",
            "rest of the machine",
        ],
        rows,
    )
    slope = result["per_robot_slope"]
    per_robot = fleet_cores_per_robot(slope)
    note = (
        f"One more robot costs the fleet's router {pct2(slope['fleet_router_cpu_share'])} and the archive "
        f"{pct2(slope['archive_cpu_share'])} of a core (least-squares slope over these sizes): "
        f"{per_robot} cores per robot on the fleet's side (floor {FLOOR_CORES_PER_ROBOT}: "
        f"{'met' if per_robot <= FLOOR_CORES_PER_ROBOT else 'not met'}). "
        if per_robot is not None
        else ""
    )
    return (
        table + "\n" + note + "CPU share: CPU seconds per wall second (100% = one core; each process's "
        "CPU-time clock, to the nanosecond), over "
        f"{result['steps'][0]['window_s']} s windows while the robots drive the {result['course']} course "
        "(or stand at its goal, still scanning; the archive takes each robot's coalesced grid deltas, "
        f"one every {COALESCED_PERIOD_S:g} s while its map changes). The rest of the "
        f"machine is the robots' own services, on this machine's {result['machine']['cpus']} cores here, "
        "and whatever else ran beside the bench.\n"
    )
