"""``himm up --role robot|fleet``: what each side runs, where its router listens and
connects, and what it says when its security folder is missing."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from himm_services.security import machines
from himm_services.security.acl import stack_identities
from himm_services.security.store import SecurityStore
from himm_services.tools.stack import SecurityMissing, StackConfig, prepare_security, service_env


def test_the_robot_runs_its_own_router_gateways_mapper_and_planner_and_the_fleet_the_archive() -> None:
    robot = StackConfig(role="robot", robot_names=("r7",), fleet_endpoint="tls/fleet.lan:7447")
    assert robot.services == ("router", "mapper", "planner", "drive-gateway", "sonar-gateway")
    assert robot.robot_ids == ["r7"]
    assert StackConfig(role="fleet").services == ("router", "archive")
    router = service_env("router", robot)
    assert router["HIMM_ZENOH_MODE"] == "router" and router["HIMM_ZENOH_CONNECT"] == "tls/fleet.lan:7447"
    assert service_env("mapper", robot)["HIMM_ROBOTS"] == "r7"
    assert "HIMM_ZENOH_CONNECT" not in service_env("router", StackConfig())  # one machine: no mesh


def test_a_router_on_every_address_is_reached_on_loopback_by_its_own_services() -> None:
    fleet = StackConfig(role="fleet", zenoh_endpoint="tcp/0.0.0.0:7447")
    assert service_env("router", fleet)["HIMM_ZENOH_LISTEN"] == "tls/0.0.0.0:7447"
    assert service_env("archive", fleet)["HIMM_ZENOH_CONNECT"] == "tls/127.0.0.1:7447"
    assert fleet.client_settings().zenoh_connect == ["tls/127.0.0.1:7447"]
    insecure = StackConfig(role="robot", secure=False, fleet_endpoint="tls/10.0.0.1:7447")
    assert service_env("router", insecure)["HIMM_ZENOH_CONNECT"] == "tcp/10.0.0.1:7447"


def test_a_split_role_uses_the_folder_himm_secure_split_made_and_says_how_to_make_it(tmp_path: Path) -> None:
    robot = StackConfig(role="robot", secrets_dir=str(tmp_path / "nothing"))
    with pytest.raises(SecurityMissing, match="himm secure split"):
        prepare_security(robot)
    folders = machines.make(tmp_path / "s", {"r1": []}, ["127.0.0.1"])
    prepare_security(StackConfig(role="robot", secrets_dir=str(folders["r1"])))
    fleet = StackConfig(role="fleet", secrets_dir=str(folders["fleet"]), api_token="tok-123")
    prepare_security(fleet)
    assert fleet.token() == "tok-123" and fleet.token_file.read_text() == "tok-123"
    # the robot's folder has no fleet services: as the fleet's it is refused
    with pytest.raises(SecurityMissing, match="archive"):
        prepare_security(StackConfig(role="fleet", secrets_dir=str(folders["r1"])))
    # a one-machine folder (himm up's, himm secure init's) has no peer router
    SecurityStore(tmp_path / "one").ensure(stack_identities(["r1"]))
    with pytest.raises(SecurityMissing, match="peers.json"):
        prepare_security(StackConfig(role="robot", secrets_dir=str(tmp_path / "one")))


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--role", "fleet", "--robot-id", "r1"], "for --role robot"),
        (["--role", "robot", "--robot-id", "bad id"], "--robot-id"),
        (["--role", "robot", "--secrets", "MISSING"], "himm secure split"),
    ],
)
def test_himm_up_refuses_a_bad_split_at_once(tmp_path: Path, args: list[str], says: str) -> None:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = str(s.getsockname()[1])
    args = [str(tmp_path / "none") if a == "MISSING" else a for a in args]
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "up", *args, "--zenoh-port", port]
        + ["--data-dir", str(tmp_path / "data"), "--duration", "1"],
        capture_output=True,
        text=True,
        timeout=60,
        env={"HIMM_STACK_FILE": str(tmp_path / "stack.json"), "PATH": "/usr/bin:/bin"},
    )
    assert done.returncode == 2 and says in done.stderr, done.stderr
