"""A split deployment's security folders: one for the fleet's machine, one per robot's computer.

``himm up --role fleet`` runs the fleet's router and archive, ``himm up --role robot``
a robot's router, gateways, mapper and planner; the robot's router connects to the
fleet's (zenoh's own router-to-router routing). One CA signs every certificate; its
key stays in the fleet's folder, so only the fleet's machine issues::

    <dir>/fleet/        ca.pem ca.key; router/ (CN router, the fleet's host names);
                        archive/ operator/ monitor/; api-token; acl.json5: those,
                        and each robot's router as a peer (role robot-router, scoped
                        to its robot)
    <dir>/robot-<id>/   ca.pem only; router/ (CN router.<id>, the robot's host names);
                        sonar-gateway/ drive-gateway/ mapper/ planner/ (scoped to the
                        robot) monitor/; acl.json5: those, and the fleet's router as a
                        peer (role fleet-router); router.json5 connects to the fleet

Copy ``<dir>/robot-<id>`` to that robot's computer (``scp -r``, a USB stick): it holds
no key that could issue more certificates, and its certificates are refused by the
fleet's router except the robot's router's, which may write that robot's keys only.
Making the folders again renews what expires and keeps the CA; copy them again then.
"""

from __future__ import annotations

from pathlib import Path

from himm.wire import keys
from himm_services.security.acl import FLEET_SERVICES, ROBOT_SERVICES, Identity
from himm_services.security.store import ROUTER, SecurityStore

#: The fleet's router's certificate CN.
FLEET_ROUTER = ROUTER
#: The router's name inside a compose file's network (deploy/compose.*.yml): in every
#: router's certificate, so the containers beside it can check it.
COMPOSE_HOST = "zenohd"


def robot_router(robot: str) -> str:
    """The CN of robot ``robot``'s router's certificate."""
    return f"{ROUTER}.{keys.validate_robot_id(robot)}"


def fleet_folder(root: Path) -> Path:
    return Path(root) / "fleet"


def robot_folder(root: Path, robot: str) -> Path:
    return Path(root) / f"robot-{keys.validate_robot_id(robot)}"


def fleet_identities() -> list[Identity]:
    """The fleet machine's processes: the archive, an operator, a read-only monitor."""
    return [Identity(name, name) for name in FLEET_SERVICES] + [Identity("monitor", "monitor")]


def robot_identities(robot: str) -> list[Identity]:
    """A robot computer's processes, scoped to that robot, and a read-only monitor."""
    return [Identity(name, name, (robot,)) for name in ROBOT_SERVICES] + [Identity("monitor", "monitor")]


def make(
    root: Path,
    robots: dict[str, list[str]],
    fleet_hosts: list[str],
    fleet_port: int = 7447,
) -> dict[str, Path]:
    """Make (or renew) the folders: the fleet's and one per robot.

    Args:
        root: where the folders go.
        robots: robot id -> the names or addresses its computer's router is reached by
            (besides localhost; may be empty: its own services connect on loopback).
        fleet_hosts: the names or addresses the robots reach the fleet's router by (the
            first is where each robot's router.json5 connects).
        fleet_port: the fleet router's TLS port.

    Returns: "fleet" and each robot id -> its folder.
    """
    if not fleet_hosts:
        raise ValueError("at least one host name or address of the fleet's router")
    for robot in robots:
        keys.validate_robot_id(robot)
    fleet = SecurityStore(fleet_folder(root))
    peers = [Identity(robot_router(r), "robot-router", (r,)) for r in sorted(robots)]
    fleet.ensure(fleet_identities(), [*fleet_hosts, COMPOSE_HOST], peers=peers)
    ca = fleet.ca()
    host = fleet_hosts[0]
    connect = [f"tls/{'[' + host + ']' if ':' in host else host}:{fleet_port}"]
    folders = {"fleet": fleet.root}
    for robot, hosts in sorted(robots.items()):
        store = SecurityStore(robot_folder(root, robot))
        store.ensure(
            robot_identities(robot),
            [*hosts, COMPOSE_HOST],
            router_name=robot_router(robot),
            ca=ca,
            peers=[Identity(FLEET_ROUTER, "fleet-router")],
            connect=connect,
            token=False,
        )
        folders[robot] = store.root
    return folders
