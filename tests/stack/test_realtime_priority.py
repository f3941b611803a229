"""``HIMM_REALTIME_PRIORITY``: a service process puts all of its threads, zenoh's among
them, under SCHED_FIFO before its bus opens; refused (no root, no CAP_SYS_NICE), it says
why and runs under the normal scheduler. Real processes (the router service), read back
from ``/proc``."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from himm_services.tools.stack import REALTIME_SERVICES, StackConfig, service_env

pytestmark = pytest.mark.skipif(
    os.geteuid() != 0,
    reason="setting SCHED_FIFO needs root (CI runs as root); the refusal drops its capability",
)

SCHED_FIFO = 1


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def threads(pid: int) -> dict[int, tuple[int, int]]:
    """Each thread's (policy, real-time priority), from /proc/<pid>/task/<tid>/stat."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            fields = Path(f"/proc/{pid}/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except FileNotFoundError:  # the thread ended meanwhile
            continue
        out[int(tid)] = (int(fields[38]), int(fields[37]))  # fields 41 and 40 of proc(5)
    return out


def listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


@pytest.fixture
def router(tmp_path: Path) -> Iterator[object]:
    started: list[subprocess.Popen[bytes]] = []

    def start(priority: int, without_cap_sys_nice: bool = False) -> tuple[subprocess.Popen[bytes], Path]:
        port = _port()
        env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")} | {
            "HIMM_ZENOH_MODE": "router",
            "HIMM_ZENOH_LISTEN": f"tcp/127.0.0.1:{port}",
            "HIMM_ZENOH_INSECURE": "true",
            "HIMM_REALTIME_PRIORITY": str(priority),
            "PYTHONDONTWRITEBYTECODE": "1",
        }
        log = tmp_path / f"router-{port}.log"
        with log.open("wb") as err:
            # root without CAP_SYS_NICE (util-linux's setpriv), as a container without it runs
            drop = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice", "--"]
            process = subprocess.Popen(
                [
                    *(drop if without_cap_sys_nice else []),
                    sys.executable,
                    "-m",
                    "himm_services.router.service",
                ],
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=err,
                cwd=tmp_path,
            )
        started.append(process)
        deadline = time.monotonic() + 60
        while not listening(port):
            assert process.poll() is None, log.read_text()
            assert time.monotonic() < deadline, "the router never listened"
            time.sleep(0.05)
        return process, log

    yield start
    for process in started:
        process.terminate()
        process.wait(timeout=30)


def test_every_thread_of_the_service_runs_under_sched_fifo_at_the_priority_asked(router) -> None:
    process, log = router(7)
    seen = threads(process.pid)
    assert len(seen) > 3  # the interpreter's and zenoh's
    assert set(seen.values()) == {(SCHED_FIFO, 7)}, seen
    assert "SCHED_FIFO at priority 7" in log.read_text()


def test_without_the_priority_the_service_stays_under_the_normal_scheduler(router) -> None:
    process, _ = router(0)
    assert {policy for policy, _ in threads(process.pid).values()} == {0}


def test_a_refused_priority_is_logged_and_the_service_runs_on_normally(router) -> None:
    process, log = router(7, without_cap_sys_nice=True)
    assert {policy for policy, _ in threads(process.pid).values()} == {0}
    assert "real-time priority 7 refused" in log.read_text()
    assert process.poll() is None


def test_the_stack_asks_it_of_the_reaction_path_only() -> None:
    config = StackConfig(realtime_priority=20, secure=False)
    for service in ("router", "archive", "mapper", "planner", "drive-gateway", "sonar-gateway"):
        asked = service_env(service, config).get("HIMM_REALTIME_PRIORITY")
        assert asked == ("20" if service in REALTIME_SERVICES else None), service
    assert "HIMM_REALTIME_PRIORITY" not in service_env("mapper", StackConfig(secure=False))
