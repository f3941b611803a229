"""``himm secure init|identity``: the bus's certificates and access control for deployments.

``himm up`` makes its own on first run; these commands make the same folder for
``docker-compose.yml`` (or any deployment) and add identities to it, e.g. a robot's own
gateways or another operator; ``split`` makes the folders of a split deployment (the
fleet's machine and each robot's computer, :mod:`himm_services.security.machines`).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from himm_services.cli.common import Subcommands


def add_parsers(commands: Subcommands) -> None:
    secure = commands.add_parser("secure", help="make the bus's certificates, access control and REST token")
    kinds = secure.add_subparsers(dest="secure", metavar="ACTION", required=True)
    init = kinds.add_parser(
        "init", help="a security folder for a deployment: CA, router and service certificates, ACL, token"
    )
    init.add_argument(
        "--dir", type=Path, default=Path("deploy/secrets"), help="folder (default deploy/secrets)"
    )
    init.add_argument(
        "--robots", default="r1", help="comma-separated robot ids the gateways serve (default r1)"
    )
    init.add_argument(
        "--host",
        action="append",
        default=[],
        help="a name or address clients reach the router by (repeatable; default: zenohd and localhost)",
    )
    init.add_argument(
        "--owner",
        type=int,
        default=None,
        help="give the folder to this user id (the image's himm user is 10001), so the "
        "containers can read their 0600 files (needs root)",
    )
    init.set_defaults(handler=_init)
    ident = kinds.add_parser(
        "identity", help="issue one more identity and rewrite the router's access control"
    )
    ident.add_argument("name", help="the identity's name (its certificate's CN), e.g. sonar-gateway.r7")
    ident.add_argument("--role", required=True, help="what it may write: see `himm secure roles`")
    ident.add_argument("--robot", action="append", default=[], help="scope to this robot (repeatable)")
    ident.add_argument(
        "--dir", type=Path, default=Path("deploy/secrets"), help="folder (default deploy/secrets)"
    )
    ident.set_defaults(handler=_identity)
    split = kinds.add_parser(
        "split",
        help="the folders of a split deployment (himm up --role fleet|robot): DIR/fleet and DIR/robot-ID "
        "per robot, one CA",
    )
    split.add_argument(
        "--dir", type=Path, default=Path("deploy/secrets"), help="where the folders go (deploy/secrets)"
    )
    split.add_argument(
        "--fleet-host",
        action="append",
        required=True,
        help="a name or address the robots reach the fleet's router by (repeatable; the first is "
        "where the robots' router.json5 connects)",
    )
    split.add_argument(
        "--robot",
        action="append",
        required=True,
        metavar="ID[:HOST]",
        help="a robot and, optionally, a name or address of its computer (repeatable)",
    )
    split.add_argument("--fleet-port", type=int, default=7447, help="the fleet router's port (7447)")
    split.add_argument("--owner", type=int, default=None, help="as for init: give the folders to this uid")
    split.set_defaults(handler=_split)
    roles = kinds.add_parser("roles", help="list the roles and what each may write")
    roles.set_defaults(handler=_roles)


def _init(args: argparse.Namespace) -> int:
    from himm_services.security.acl import stack_identities
    from himm_services.security.store import SecurityStore

    robots = [r.strip() for r in args.robots.split(",") if r.strip()]
    try:
        identities = stack_identities(robots)
    except ValueError as exc:
        sys.stderr.write(f"himm secure init: {exc}\n")
        return 2
    store = SecurityStore(args.dir)
    store.ensure(identities, hosts=args.host or ["zenohd"])
    if args.owner is not None and _chown(args.dir, args.owner) != 0:
        return 2
    sys.stdout.write(
        f"security folder {args.dir}: CA, router (router.json5 for zenohd), "
        f"{', '.join(i.name for i in identities)}, acl.json5, api-token\n"
        f"monitor: himm monitor --connect tls/HOST:7447 --identity {store.identity_dir('monitor')}\n"
    )
    return 0


def _split(args: argparse.Namespace) -> int:
    from himm_services.security import machines

    robots: dict[str, list[str]] = {}
    for item in args.robot:
        robot, _, host = item.partition(":")
        robots.setdefault(robot.strip(), []).extend([host.strip()] if host.strip() else [])
    try:
        folders = machines.make(args.dir, robots, args.fleet_host, args.fleet_port)
    except ValueError as exc:
        sys.stderr.write(f"himm secure split: {exc}\n")
        return 2
    if args.owner is not None and _chown(args.dir, args.owner) != 0:
        return 2
    fleet = folders.pop("fleet")
    sys.stdout.write(
        f"fleet's machine: {fleet} (the CA's key stays here)\n  himm up --role fleet --secrets {fleet}\n"
    )
    endpoint = f"tls/{args.fleet_host[0]}:{args.fleet_port}"
    for robot, folder in folders.items():
        sys.stdout.write(
            f"robot {robot}: copy {folder} to its computer, then there:\n"
            f"  himm up --role robot --robot-id {robot} --fleet {endpoint} --secrets {folder}\n"
        )
    return 0


def _chown(root: Path, owner: int) -> int:
    try:
        for path in [root, *root.rglob("*")]:
            os.chown(path, owner, -1)
    except PermissionError:
        sys.stderr.write(f"himm secure: cannot give {root} to user {owner}: needs root\n")
        return 2
    return 0


def _identity(args: argparse.Namespace) -> int:
    from himm_services.security.acl import Identity
    from himm_services.security.store import SecurityStore

    try:
        identity = Identity(args.name, args.role, tuple(args.robot))
    except ValueError as exc:
        sys.stderr.write(f"himm secure identity: {exc}\n")
        return 2
    store = SecurityStore(args.dir)
    if not (args.dir / "ca.pem").exists():
        sys.stderr.write(f"himm secure identity: no CA in {args.dir}; run himm secure init first\n")
        return 2
    store.ensure([identity])
    sys.stdout.write(
        f"identity {identity.name} ({identity.role}) in {store.identity_dir(identity.name)}; "
        "restart the router: it reads its access control at start\n"
    )
    return 0


def _roles(args: argparse.Namespace) -> int:
    from himm_services.security.acl import ROLES

    for name, role in ROLES.items():
        writes = [*role.puts, *(f"{q} (answers)" for q in role.queryables)]
        writes += [f"what {', '.join(role.relays)} write (a router meshed to another)"] if role.relays else []
        own = f"; status and liveliness of {role.service}" if role.service else ""
        sys.stdout.write(f"{name:<14} {', '.join(writes) or 'nothing (read-only)'}{own}\n")
    return 0
