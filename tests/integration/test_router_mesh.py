"""Two routers meshed over mutual TLS, as a split deployment has them (the fleet's and a
robot's, with the folders ``himm secure split`` makes): traffic crosses in both
directions within each side's rights, and what either router's clients may not write
stays out of the other."""

from __future__ import annotations

import socket
import time
from pathlib import Path

import pytest
import zenoh

from himm.wire import keys
from himm_services.runtime.bus import zenoh_config
from himm_services.runtime.settings import HimmSettings
from himm_services.security import machines


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def mesh(tmp_path: Path):
    folders = machines.make(tmp_path / "secrets", {"r1": [], "r2": []}, ["127.0.0.1"])
    fleet_ep, robot_ep = f"tls/127.0.0.1:{_port()}", f"tls/127.0.0.1:{_port()}"
    sessions: list[zenoh.Session] = []

    def open_(mode: str, folder: Path, name: str, listen: str | None, connect: str | None) -> zenoh.Session:
        settings = HimmSettings(
            zenoh_mode=mode,  # type: ignore[arg-type]
            zenoh_listen=[listen] if listen else [],
            zenoh_connect=[connect] if connect else [],
            zenoh_identity=folder / name,
            zenoh_acl=folder / "acl.json5" if mode == "router" else None,
        )
        session = zenoh.open(zenoh_config(settings))
        sessions.append(session)
        return session

    open_("router", folders["fleet"], "router", fleet_ep, None)
    open_("router", folders["r1"], "router", robot_ep, fleet_ep)  # robot r1's router meshes to the fleet

    def fleet(name: str) -> zenoh.Session:
        return open_("client", folders["fleet"], name, None, fleet_ep)

    def robot(name: str, folder: str = "r1") -> zenoh.Session:
        return open_("client", folders[folder], name, None, robot_ep)

    yield fleet, robot
    for s in reversed(sessions):
        s.close()


def received(listener: zenoh.Session, key: str, writers: list[tuple[zenoh.Session, bytes]]) -> list[bytes]:
    got: list[bytes] = []
    sub = listener.declare_subscriber(key, lambda s: got.append(s.payload.to_bytes()))
    time.sleep(1.0)  # the declaration crosses both routers
    for session, payload in writers:
        session.put(key, payload)
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and not got:
        time.sleep(0.05)
    time.sleep(0.3)
    sub.undeclare()
    return sorted(got)


def test_the_robots_traffic_reaches_the_fleet_for_its_own_robot_only(mesh) -> None:
    fleet, robot = mesh
    archive, mapper, planner = fleet("archive"), robot("mapper"), robot("planner")
    assert received(archive, keys.grid_delta_key("r1"), [(mapper, b"m"), (planner, b"p")]) == [b"m"]
    # r1's router may carry r1's keys only: its mapper's delta for r2 stops at the fleet.
    assert received(archive, keys.grid_delta_key("r2"), [(mapper, b"m")]) == []
    monitor = fleet("monitor")
    replies = []
    queryable = mapper.declare_queryable(
        keys.grid_snapshot_key(keys.ALL_ROBOTS), lambda q: q.reply(str(q.key_expr), b"snapshot")
    )
    time.sleep(1.0)
    deadline = time.monotonic() + 10
    while not replies and time.monotonic() < deadline:
        replies = [
            r.ok.payload.to_bytes() for r in monitor.get(keys.grid_snapshot_key("r1"), timeout=2) if r.ok
        ]
    queryable.undeclare()
    assert replies == [b"snapshot"]


def test_the_fleets_goals_reach_the_robot_and_nothing_the_fleet_may_not_write(mesh) -> None:
    fleet, robot = mesh
    planner, drive = robot("planner"), robot("drive-gateway")
    archive, monitor = fleet("archive"), fleet("monitor")
    assert received(planner, keys.goal_key("r1"), [(archive, b"g"), (monitor, b"x")]) == [b"g"]
    # Nobody on the fleet's side drives the robot: not the archive, not a monitor.
    assert received(drive, keys.drive_cmd_key("r1"), [(archive, b"a"), (monitor, b"m")]) == []


def test_a_robots_certificates_are_refused_by_the_fleets_router_but_its_routers(tmp_path: Path) -> None:
    folders = machines.make(tmp_path / "secrets", {"r1": []}, ["127.0.0.1"])
    endpoint = f"tls/127.0.0.1:{_port()}"
    router = zenoh.open(
        zenoh_config(
            HimmSettings(
                zenoh_mode="router",
                zenoh_listen=[endpoint],
                zenoh_identity=folders["fleet"] / "router",
                zenoh_acl=folders["fleet"] / "acl.json5",
            )
        )
    )
    with router:
        planner = zenoh.open(
            zenoh_config(
                HimmSettings(
                    zenoh_mode="client", zenoh_connect=[endpoint], zenoh_identity=folders["r1"] / "planner"
                )
            )
        )
        archive = zenoh.open(
            zenoh_config(
                HimmSettings(
                    zenoh_mode="client", zenoh_connect=[endpoint], zenoh_identity=folders["fleet"] / "archive"
                )
            )
        )
        with planner, archive:
            # The planner's certificate is good (the same CA) but the fleet's ACL has no such
            # subject: straight to the fleet's router, it may write nothing.
            assert received(archive, keys.drive_cmd_key("r1"), [(planner, b"p")]) == []
