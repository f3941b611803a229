"""The stack in one place: which services run, with which settings.

``himm up`` starts exactly these processes on this machine; ``docker-compose.yml``
runs the same services with the same commands and settings in containers (only the
router differs: zenohd from the eclipse/zenoh image there, ``himm service router``
here). ``tests/stack/test_compose.py`` checks that the two agree. A split deployment
(``role``: ``robot`` on each robot's computer, ``fleet`` on the fleet's machine, the
robot's router meshed to the fleet's) runs :data:`ROLE_SERVICES`, as
deploy/compose.robot.yml and deploy/compose.fleet.yml do.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from himm.simulation.course_files import load_course
from himm_services.runtime.settings import HimmSettings

#: service name -> module whose ``main()`` runs it (``himm service NAME``).
SERVICE_MODULES = {
    "router": "himm_services.router.service",
    "sonar-gateway": "himm_services.sonar_gateway.service",
    "mapper": "himm_services.mapper.service",
    "planner": "himm_services.planner.service",
    "drive-gateway": "himm_services.drive_gateway.service",
    "archive": "himm_services.archive.service",
    "ros2": "himm_services.ros2.service",
}

#: The order ``himm up`` starts them in (and stops them in reverse).
START_ORDER = ("router", "archive", "mapper", "planner", "drive-gateway", "sonar-gateway")

#: A split deployment (``himm up --role robot|fleet``): what runs on a robot's own
#: computer (it maps and avoids with nothing but its sensors) and on the fleet's machine.
#: Each has its own router; the robot's connects to the fleet's.
ROLE_SERVICES = {
    "robot": ("router", "mapper", "planner", "drive-gateway", "sonar-gateway"),
    "fleet": ("router", "archive"),
}


#: service name -> "module:Class" of the settings it reads.
SETTINGS_CLASSES = {
    "router": "himm_services.runtime.settings:HimmSettings",
    "sonar-gateway": "himm_services.sonar_gateway.service:SonarSettings",
    "mapper": "himm_services.mapper.service:MapperSettings",
    "planner": "himm_services.planner.service:PlannerSettings",
    "drive-gateway": "himm_services.drive_gateway.service:DriveSettings",
    "archive": "himm_services.archive.settings:ArchiveSettings",
    "ros2": "himm_services.ros2.service:Ros2Settings",
}


def settings_class(service: str) -> type:
    """The settings class a service reads (for docs and the compose check)."""
    module, _, name = SETTINGS_CLASSES[service].partition(":")
    return getattr(importlib.import_module(module), name)


@dataclass(frozen=True)
class StackConfig:
    """What a stack run is about.

    Attributes:
        course: the simulated course (name, random:SEED or YAML path).
        robots: how many simulated robots (ids r1, r2, ...).
        seed: simulation seed.
        zenoh_endpoint: where the router listens and the services connect.
        http_host, http_port: the archive's REST API.
        data_dir: the archive's storage folder; the bus's certificates, its access
            control and the REST token live in ``<data_dir>/security``.
        api_token: the bearer token for the archive's write endpoints (None: the one
            generated in the security folder).
        planner: a local planner's name in :mod:`himm.planning.registry`.
        secure: mutual TLS and access control on the bus (False: plain TCP, every
            session may do anything: a closed lab network only).
        secrets_dir: where the security folder is (default ``<data_dir>/security``).
        ros2: also run ``himm service ros2`` (the stack seen from ROS 2 over DDS).
        backend: the gateways' backend: ``sim`` (the course, simulated) or ``ros2`` (a
            ROS 2 robot on DDS; the planner then waits for a goal).
        role: ``all`` (everything on this machine), or one side of a split deployment:
            ``robot`` (:data:`ROLE_SERVICES`; its router connects to ``fleet_endpoint``)
            or ``fleet``; their security folders come from ``himm secure split``.
        fleet_endpoint: the fleet's router, where a robot's router connects (``tcp/`` or
            ``tls/HOST:PORT``; made ``tls/`` when secure).
        robot_names: the robots' ids when not r1..rN (a robot's computer serves its own).
    """

    course: str = "fig4"
    robots: int = 1
    seed: int = 0
    zenoh_endpoint: str = "tcp/127.0.0.1:7447"
    http_host: str = "127.0.0.1"
    http_port: int = 8080
    data_dir: str = "var/archive"
    api_token: str | None = None
    planner: str = "vfh+"
    secure: bool = True
    secrets_dir: str | None = None
    extra_env: dict[str, dict[str, str]] = field(default_factory=dict)
    ros2: bool = False
    backend: Literal["sim", "ros2"] = "sim"
    role: Literal["all", "robot", "fleet"] = "all"
    fleet_endpoint: str | None = None
    robot_names: tuple[str, ...] = ()

    @property
    def services(self) -> tuple[str, ...]:
        """The services this stack runs, in start order."""
        own = ROLE_SERVICES.get(self.role, START_ORDER)
        return (*own, "ros2") if self.ros2 else own

    @property
    def robot_ids(self) -> list[str]:
        return list(self.robot_names) or [f"r{i + 1}" for i in range(self.robots)]

    @property
    def security_dir(self) -> Path:
        """Where the certificates, the ACL and the REST token are (``<data_dir>/security``)."""
        return Path(self.secrets_dir) if self.secrets_dir is not None else Path(self.data_dir) / "security"

    @property
    def bus_endpoint(self) -> str:
        """The router's endpoint as sessions connect to it: ``tls/...`` when secure."""
        host_port = self.zenoh_endpoint.split("/", 1)[1]
        return f"{'tls' if self.secure else 'tcp'}/{host_port}"

    @property
    def client_endpoint(self) -> str:
        """Where this machine's services connect: the router's endpoint, on loopback when
        it listens on every address (no certificate names 0.0.0.0)."""
        if self.router_host not in WILDCARDS:
            return self.bus_endpoint
        port = self.zenoh_endpoint.rpartition(":")[2]
        return f"{'tls' if self.secure else 'tcp'}/127.0.0.1:{port}"

    @property
    def fleet_bus_endpoint(self) -> str | None:
        """The fleet's router as a robot's router connects to it (``tls/`` when secure)."""
        if self.fleet_endpoint is None:
            return None
        host_port = self.fleet_endpoint.split("/", 1)[-1]
        return f"{'tls' if self.secure else 'tcp'}/{host_port}"

    @property
    def router_host(self) -> str:
        """The host (name or address) in the router's endpoint."""
        return self.zenoh_endpoint.split("/", 1)[1].rpartition(":")[0].strip("[]")

    def identity_dir(self, name: str) -> Path:
        """The identity folder a process of this stack uses (``--identity``)."""
        return self.security_dir / name

    @property
    def token_file(self) -> Path:
        """The generated REST write token's file (used unless ``api_token`` is given)."""
        return self.security_dir / "api-token"

    def client_settings(self, identity: str = "monitor") -> HimmSettings:
        """A client of this stack's router, as ``identity`` when the stack is secure."""
        folder = self.identity_dir(identity) if self.secure else None
        return HimmSettings(zenoh_mode="client", zenoh_connect=[self.client_endpoint], zenoh_identity=folder)

    def token(self) -> str:
        """The REST write token: the one given, or the generated one."""
        if self.api_token is not None:
            return self.api_token
        return self.token_file.read_text(encoding="utf-8").strip()


#: Listening on every address: no one name to put in a certificate.
WILDCARDS = ("0.0.0.0", "::", "")


def prepare_security(config: StackConfig, hosts: list[str] | None = None) -> None:
    """Make (or reuse, renewing what expires) the stack's certificates, ACL and token; a
    token given in ``config`` replaces the one kept.

    The router's certificate names the host it listens on (besides localhost and ``hosts``),
    so that sessions on other machines can check it."""
    from himm_services.security.acl import stack_identities
    from himm_services.security.store import SecurityStore

    store = SecurityStore(config.security_dir)
    if config.role != "all":
        check_split_security(config)
        return
    if config.secure:
        names = [*(hosts or ()), *([config.router_host] if config.router_host not in WILDCARDS else [])]
        store.ensure(stack_identities(config.robot_ids), names)
    if config.api_token is not None:
        store.keep_token(config.api_token)  # the token file holds the token in use
    elif not config.secure:
        store.ensure_token()


class SecurityMissing(RuntimeError):
    """A split role's security folder lacks what its processes need (its message says
    how to make it)."""


def check_split_security(config: StackConfig) -> None:
    """A robot's or the fleet's folder is made by ``himm secure split`` on the fleet's
    machine (one CA for both; a robot's folder holds no CA key), never here: say so
    when something is missing. Only the REST token is kept here, as ``himm up`` keeps it."""
    from himm_services.security.store import SecurityStore

    store = SecurityStore(config.security_dir)
    if config.secure:
        needed = [*config.services, "monitor"]
        missing = [n for n in needed if not (config.identity_dir(n) / "cert.pem").is_file()]
        missing += [] if store.acl_file.is_file() else ["acl.json5"]
        # peers.json: the other side's router in the ACL (a one-machine folder has none)
        missing += [] if store.peers_file.is_file() else ["peers.json"]
        if missing:
            side = "fleet" if config.role == "fleet" else "robot-ID"
            raise SecurityMissing(
                f"{config.security_dir} has no {', '.join(missing)}: make the folders on the fleet's "
                "machine with himm secure split --dir DIR --fleet-host HOST --robot ID[:HOST] and "
                f"copy DIR/{side} here (--secrets DIR/{side})"
            )
    if config.api_token is not None:
        store.keep_token(config.api_token)
    elif config.role == "fleet":
        store.ensure_token()


#: Where docker-compose.yml mounts the security folder (made by ``himm secure init``).
COMPOSE_SECRETS = "/secrets"

#: The stack docker-compose.yml describes (values written there as ${VAR:-default}
#: take the default here).
COMPOSE_CONFIG = StackConfig(
    zenoh_endpoint="tcp/zenohd:7447",
    http_host="0.0.0.0",
    http_port=8080,
    data_dir="/data",
    secrets_dir=COMPOSE_SECRETS,
)


#: The split deployment's compose files (deploy/compose.robot.yml on a robot's computer,
#: deploy/compose.fleet.yml on the fleet's machine), their folders from ``himm secure split``.
ROBOT_COMPOSE_CONFIG = replace(COMPOSE_CONFIG, role="robot")
FLEET_COMPOSE_CONFIG = replace(COMPOSE_CONFIG, role="fleet")


def service_env(service: str, config: StackConfig) -> dict[str, str]:
    """The HIMM_* settings a service gets in this stack."""
    robots = ",".join(config.robot_ids)
    if service == "router":
        env = {"HIMM_ZENOH_MODE": "router", "HIMM_ZENOH_LISTEN": config.bus_endpoint}
        fleet = config.fleet_bus_endpoint
        if config.role == "robot" and fleet is not None:
            env["HIMM_ZENOH_CONNECT"] = fleet  # zenoh's router-to-router routing to the fleet
    else:
        env = {
            "HIMM_ZENOH_MODE": "client",
            "HIMM_ZENOH_CONNECT": config.client_endpoint,
            "HIMM_ROBOTS": robots,
        }
    secrets = str(config.security_dir)
    if config.secure:
        env["HIMM_ZENOH_IDENTITY"] = f"{secrets}/{service}"
        if service == "router":
            env["HIMM_ZENOH_ACL"] = f"{secrets}/acl.json5"
    else:
        env["HIMM_ZENOH_INSECURE"] = "true"
    if service in ("sonar-gateway", "drive-gateway") and config.backend == "ros2":
        env["HIMM_BACKEND"] = "ros2"
    elif service in ("sonar-gateway", "drive-gateway"):
        env |= {"HIMM_BACKEND": "sim", "HIMM_COURSE": config.course, "HIMM_SEED": str(config.seed)}
    if service == "planner" and config.backend == "sim":
        goal = load_course(config.course).goal
        env |= {
            "HIMM_PLANNER": config.planner,
            "HIMM_GOAL_X_M": repr(float(goal[0])),
            "HIMM_GOAL_Y_M": repr(float(goal[1])),
        }
    if service == "archive":
        env |= {
            "HIMM_DATA_DIR": config.data_dir,
            "HIMM_HTTP_HOST": config.http_host,
            "HIMM_HTTP_PORT": str(config.http_port),
            **(
                {"HIMM_API_TOKEN": config.api_token}
                if config.api_token is not None
                else {"HIMM_API_TOKEN_FILE": str(config.token_file)}
            ),
        }
        env.pop("HIMM_ROBOTS")  # the archive follows every robot on the bus
    env |= config.extra_env.get(service, {})
    return env


def command(service: str) -> list[str]:
    """The command line of a service, as in docker-compose.yml."""
    return ["himm", "service", service]
