"""The split deployment's compose files (deploy/compose.robot.yml, deploy/compose.fleet.yml)
run what ``himm up --role robot|fleet`` runs, with the same settings, on the folders
``himm secure split`` makes. No Docker engine runs here: the files are checked against
the stack's definition (himm_services.tools.stack), as test_compose.py does."""

from __future__ import annotations

import importlib.metadata
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from test_compose import resolve

from himm_services.runtime.settings import environment_names
from himm_services.tools.stack import (
    COMPOSE_SECRETS,
    FLEET_COMPOSE_CONFIG,
    ROBOT_COMPOSE_CONFIG,
    command,
    service_env,
    settings_class,
)

DEPLOY = Path(__file__).resolve().parents[2] / "deploy"
FILES = {
    "robot": (yaml.safe_load((DEPLOY / "compose.robot.yml").read_text()), ROBOT_COMPOSE_CONFIG),
    "fleet": (yaml.safe_load((DEPLOY / "compose.fleet.yml").read_text()), FLEET_COMPOSE_CONFIG),
}


@pytest.mark.parametrize("role", FILES)
def test_each_machine_runs_its_roles_services_with_himm_ups_settings(role: str) -> None:
    compose, config = FILES[role]
    assert set(compose["services"]) == {"zenohd", *(set(config.services) - {"router"})}
    for name in set(config.services) - {"router"}:
        service = compose["services"][name]
        assert service["command"] == command(name)
        env = {key: resolve(value) for key, value in service["environment"].items()}
        assert env == service_env(name, config), name
        assert set(env) <= set(environment_names(settings_class(name)))
        assert "zenohd" in service["depends_on"] and service["build"]["dockerfile"] == "deploy/Dockerfile"
        assert service["build"]["context"] == ".."  # the files sit in deploy/
    router = compose["services"]["zenohd"]
    assert router["image"] == f"eclipse/zenoh:{importlib.metadata.version('eclipse-zenoh')}"
    assert router["command"] == ["-c", f"{COMPOSE_SECRETS}/router.json5"]


def test_only_the_fleets_router_is_published_for_the_robots() -> None:
    assert "7447:7447" in FILES["fleet"][0]["services"]["zenohd"]["ports"]
    assert "ports" not in FILES["robot"][0]["services"]["zenohd"]  # it connects out


def test_the_folders_himm_secure_split_makes_serve_both_files(tmp_path: Path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "himm_services.cli", "secure", "split", "--dir", str(tmp_path)]
        + ["--fleet-host", "fleet.lan", "--robot", "r1", "--robot", "r2:robot2.lan"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    assert "himm up --role robot --robot-id r2 --fleet tls/fleet.lan:7447" in done.stdout
    for role, folder in (("fleet", tmp_path / "fleet"), ("robot", tmp_path / "robot-r1")):
        compose, _ = FILES[role]
        mounted = {
            resolve(v).split(":")[0] for s in compose["services"].values() for v in s.get("volumes", [])
        }
        assert {m.rsplit("/", 1)[-1] for m in mounted if "secrets" in m} == {folder.name}
        config = json.loads((folder / "router.json5").read_text())
        subjects = {s["id"] for s in config["access_control"]["subjects"]}
        for name, service in compose["services"].items():
            if name == "zenohd":
                continue
            identity = service["environment"]["HIMM_ZENOH_IDENTITY"].removeprefix(f"{COMPOSE_SECRETS}/")
            assert identity in subjects and (folder / identity / "cert.pem").exists()
        tls = config["transport"]["link"]["tls"]
        assert tls["connect_certificate"] == f"{COMPOSE_SECRETS}/router/cert.pem"
        if role == "robot":
            assert config["connect"]["endpoints"] == ["tls/fleet.lan:7447"]
            assert "router" in subjects  # the fleet's router, a peer
        else:
            assert {"router.r1", "router.r2"} <= subjects and "connect" not in config
