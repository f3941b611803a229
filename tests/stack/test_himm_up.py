"""`himm up` as a user runs it: it comes up, a second stack on its ports is refused, Ctrl-C stops it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import psutil
import pytest
from stack_support import wait_until_online

from conftest import free_port

pytestmark = pytest.mark.slow


def himm(*args: str) -> list[str]:
    return [sys.executable, "-m", "himm_services.cli", *args]


def test_himm_up_serves_refuses_a_second_stack_and_stops_on_ctrl_c(tmp_path: Path) -> None:
    zenoh_port, http_port = free_port(), free_port()
    ports = ["--zenoh-port", str(zenoh_port), "--http-port", str(http_port)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
    stack = subprocess.Popen(
        himm("up", *ports, "--data-dir", str(tmp_path / "a"), "--duration", "120"),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
    try:
        assert wait_until_online(f"http://127.0.0.1:{http_port}", 90), "the archive never saw r1's mapper"
        second = subprocess.run(
            himm("up", *ports, "--data-dir", str(tmp_path / "b")),
            capture_output=True,
            text=True,
            timeout=60,
            env=env,
        )
        assert second.returncode == 2 and "in use" in second.stderr, second.stderr
        children = psutil.Process(stack.pid).children(recursive=True)
        assert len(children) >= 6  # the router and the five services
        stack.send_signal(signal.SIGINT)
        out, _ = stack.communicate(timeout=30)
    finally:
        if stack.poll() is None:
            stack.kill()
    assert stack.returncode == 0, out
    for line in ("stack up: 1 robot(s) on fig4", f"REST API: http://127.0.0.1:{http_port}/docs", "stopped"):
        assert line in out
    assert not any(c.is_running() and c.status() != psutil.STATUS_ZOMBIE for c in children)
