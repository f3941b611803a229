"""Helpers for tests that run the real stack: a supervised set of processes on free
ports, and a probe that watches the bus like a monitor would."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from conftest import free_port
from himm.wire import keys
from himm.wire.messages import DriveCommand, RobotState, ServiceStatus, SimTruth
from himm_services.runtime.settings import HimmSettings
from himm_services.tools.chaos.faults import writers
from himm_services.tools.stack import StackConfig
from himm_services.tools.up import Supervisor
from himm_services.tools.watch import BusWatcher

CORE_SERVICES = ("router", "mapper", "planner", "drive-gateway", "sonar-gateway")


#: Every topic of robot r1 and the identity that may put on it: on a secured bus,
#: garbage and floods come from a buggy or compromised component with the right.
WRITERS = writers("r1")


def wait_until_online(api: str, timeout: float, robot: str = "r1") -> bool:
    """Whether the archive at ``api`` reports ``robot`` online within ``timeout`` seconds."""
    import httpx

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            robots = httpx.get(f"{api}/robots", timeout=2).json()["robots"]
            if any(r["robot_id"] == robot and r["online"] for r in robots):
                return True
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    return False


def post_goal(api: str, token: str, x_m: float, y_m: float, robot: str = "r1") -> httpx.Response:
    """``POST /robots/{robot}/goal`` on the archive's REST API at ``api`` (a goal in the
    map frame [m]), authenticated with ``token``."""
    return httpx.post(
        f"{api}/robots/{robot}/goal",
        json={"x_m": x_m, "y_m": y_m},
        headers={"Authorization": f"Bearer {token}"},
        timeout=10,
    )


@contextmanager
def busy_cores() -> Iterator[None]:
    """Every core kept busy by another process (a loaded machine, as CI machines are)."""
    burners = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(os.cpu_count() or 2)
    ]
    try:
        yield
    finally:
        for burner in burners:
            burner.kill()
            burner.wait()


def stack_config(tmp_path: Path, **overrides: object) -> StackConfig:
    values: dict[str, object] = {
        "zenoh_endpoint": f"tcp/127.0.0.1:{free_port()}",
        "http_port": free_port(),
        "data_dir": str(tmp_path / "archive"),
        "api_token": "test-token-0123",
    }
    values.update(overrides)
    return StackConfig(**values)  # type: ignore[arg-type]


def client_settings(config: StackConfig, identity: str = "monitor") -> HimmSettings:
    """A client of the stack's router (see :meth:`StackConfig.client_settings`)."""
    return config.client_settings(identity)


@dataclass
class Probe:
    """Subscribes to truth, commands, robot states and statuses; keeps them with arrival times.

    Give it the stack's config (it joins as the read-only monitor when the stack is
    secure) or a plain endpoint of an insecure bus."""

    endpoint: str | StackConfig
    truths: list[tuple[float, SimTruth]] = field(default_factory=list)
    commands: list[tuple[float, DriveCommand]] = field(default_factory=list)
    states: list[tuple[float, RobotState]] = field(default_factory=list)
    statuses: dict[tuple[str, str], ServiceStatus] = field(default_factory=dict)

    def __post_init__(self) -> None:
        settings = (
            self.endpoint.client_settings()
            if isinstance(self.endpoint, StackConfig)
            else HimmSettings(zenoh_mode="client", zenoh_connect=[self.endpoint])
        )
        self._watcher = BusWatcher(settings, "probe")
        self.bus = self._watcher.bus
        self._watcher.on(keys.sim_truth_key("*"), "sim_truth", SimTruth, self._on_truth)
        self._watcher.on(keys.drive_cmd_key("*"), "drive_cmd", DriveCommand, self._on_command)
        self._watcher.on(keys.drive_state_key("*"), "drive_state", RobotState, self._on_state)
        self._watcher.on("himm/*/status/*", "status", ServiceStatus, self._on_status)

    def _on_truth(self, now: float, truth: SimTruth) -> None:
        self.truths.append((now, truth))

    def _on_command(self, now: float, command: DriveCommand) -> None:
        self.commands.append((now, command))

    def _on_state(self, now: float, state: RobotState) -> None:
        self.states.append((now, state))

    def _on_status(self, now: float, status: ServiceStatus) -> None:
        self.statuses[(status.robot_id, status.service)] = status

    def latest_truth(self) -> SimTruth | None:
        return self.truths[-1][1] if self.truths else None

    def wait_for(
        self, predicate: Callable[[], bool], timeout: float, supervisor: Supervisor | None = None
    ) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if supervisor is not None:
                supervisor.poll()
            if predicate():
                return True
            time.sleep(0.05)
        return False

    def stopped_at(self, goal: tuple[float, float], within: float = 0.5) -> bool:
        """The robot stands (below 5 cm/s) within ``within`` [m] of ``goal``."""
        t = self.latest_truth()
        return t is not None and math.hypot(t.x_m - goal[0], t.y_m - goal[1]) < within and t.speed_mps < 0.05

    def counter(self, service: str, name: str, robot: str = "r1") -> int:
        status = self.statuses.get((robot, service))
        return int(status.counters.get(name, 0)) if status is not None else 0

    def close(self) -> None:
        self._watcher.close()
