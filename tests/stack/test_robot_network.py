"""The robot's network namespace (issue 14's network faults) cleans up after killed runs."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from himm_services.tools.chaos.network import RobotNetwork, left_by_dead_runs, unavailable


def _addresses_on(subnet_ip: str) -> list[str]:
    """Interfaces of this namespace that hold ``subnet_ip``."""
    shown = subprocess.run(["ip", "-br", "addr"], capture_output=True, text=True, check=True).stdout
    return [line.split()[0].split("@")[0] for line in shown.splitlines() if f" {subnet_ip}/" in f" {line}"]


def test_a_namespace_left_by_a_killed_run_is_removed_before_its_subnet_is_reused() -> None:
    reason = unavailable()
    if reason is not None:
        pytest.skip(reason)
    gone = subprocess.Popen(["true"])
    gone.wait()
    # A run killed before it could clean up: its namespace and link, holding index 37's subnet.
    killed = RobotNetwork(index=37)
    tag = f"{gone.pid % 100000}x37"
    killed.namespace, killed.base_if, killed.robot_if = f"himm-robot-{tag}", f"hb{tag}", f"hr{tag}"
    killed.create()
    try:
        assert killed.namespace in left_by_dead_runs(37) and not left_by_dead_runs(36)
        with RobotNetwork(index=37) as network:
            assert left_by_dead_runs(37) == []
            assert _addresses_on(network.base_ip) == [network.base_if]
            with socket.create_server((network.base_ip, 0)) as listener:  # the router's end
                port = listener.getsockname()[1]
                dial = f"import socket; socket.create_connection(({network.base_ip!r}, {port}), 10)"
                reached = subprocess.run([*network.prefix(), sys.executable, "-c", dial], capture_output=True)
                assert reached.returncode == 0, reached.stderr
    finally:
        killed.destroy()
