"""A split deployment on one machine, network namespaces standing in for the hosts.

Each robot's computer is a network namespace of its own (a
:class:`~himm_services.tools.chaos.network.RobotNetwork`: a veth link to this namespace)
running ``himm up --role robot``'s services: its router, sonar and drive gateways, mapper
and planner. The fleet's machine is this namespace, the
other end of every robot's link: its router (listening on every address, so each robot
reaches it over its own link) and the archive. Each robot's router connects to the
fleet's with zenoh's router-to-router routing, over mutual TLS with the folders
``himm secure split`` makes. Cutting a robot's link (``network.down()``) is the robot
losing the fleet. Used by the whole-stack tests and ``himm bench fleet``; needs root.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from himm_services.security import machines
from himm_services.tools.chaos.network import RobotNetwork
from himm_services.tools.stack import StackConfig
from himm_services.tools.up import Supervisor, free_port


@dataclass
class RobotHost:
    """One robot's computer: its namespace, its stack's config and supervisor."""

    robot: str
    network: RobotNetwork
    config: StackConfig
    supervisor: Supervisor


@dataclass
class SplitStack:
    """The fleet's router and archive here, each robot's services in its namespace.

    Attributes:
        root: a fresh folder for the security folders, data and logs.
        robots: how many robots (r1..rN), one namespace each.
        course: the simulated course every robot drives (each alone on it).
        first_index: the first robot's :class:`RobotNetwork` index (its subnet 10.213.N.0/30);
            concurrent users of this machine pick different ones.
        api_token: the archive's REST write token.
        fleet_env, robot_env: extra HIMM_* settings per service (``StackConfig.extra_env``).
        restart: restart a service that dies (as ``himm up`` does).
    """

    root: Path
    robots: int = 1
    course: str = "fig4"
    seed: int = 0
    first_index: int = 200
    api_token: str = "split-token-0123"
    fleet_env: Mapping[str, dict[str, str]] = field(default_factory=dict)
    robot_env: Mapping[str, dict[str, str]] = field(default_factory=dict)
    restart: bool = True
    planner: str = "vfh+"

    def __post_init__(self) -> None:
        self.hosts: list[RobotHost] = []
        self.fleet: Supervisor | None = None
        self.fleet_config: StackConfig | None = None

    def start(self) -> SplitStack:
        networks = []
        try:
            for i in range(self.robots):
                networks.append(RobotNetwork(index=self.first_index + i).create())
            self._start(networks)
        except BaseException:
            self.stop()
            for network in networks:
                network.destroy()
            raise
        return self

    def _start(self, networks: list[RobotNetwork]) -> None:
        ids = [f"r{i + 1}" for i in range(self.robots)]
        folders = machines.make(
            self.root / "secrets",
            {robot: [net.robot_ip] for robot, net in zip(ids, networks, strict=True)},
            [net.base_ip for net in networks],
        )
        fleet_port = free_port()
        self.fleet_config = StackConfig(
            role="fleet",
            zenoh_endpoint=f"tcp/0.0.0.0:{fleet_port}",
            http_port=free_port(),
            data_dir=str(self.root / "fleet-data"),
            secrets_dir=str(folders["fleet"]),
            api_token=self.api_token,
            extra_env=dict(self.fleet_env),
        )
        self.fleet = Supervisor(
            self.fleet_config,
            services=self.fleet_config.services,
            log_dir=self.root / "logs" / "fleet",
            restart=self.restart,
        )
        self.fleet.start()
        for robot, net in zip(ids, networks, strict=True):
            config = StackConfig(
                role="robot",
                robot_names=(robot,),
                course=self.course,
                seed=self.seed,
                planner=self.planner,
                zenoh_endpoint=f"tcp/{net.robot_ip}:{free_port()}",
                fleet_endpoint=f"tcp/{net.base_ip}:{fleet_port}",
                data_dir=str(self.root / f"{robot}-data"),
                secrets_dir=str(folders[robot]),
                extra_env=dict(self.robot_env),
            )
            supervisor = Supervisor(
                config,
                services=config.services,
                log_dir=self.root / "logs" / robot,
                restart=self.restart,
                wrap=dict.fromkeys(config.services, net.prefix()),
            )
            self.hosts.append(RobotHost(robot, net, config, supervisor))
            supervisor.start()

    @property
    def api(self) -> str:
        """The archive's base URL."""
        assert self.fleet_config is not None
        return f"http://{self.fleet_config.http_host}:{self.fleet_config.http_port}"

    def poll(self) -> None:
        """Restart what died (when ``restart``), on every machine."""
        for supervisor in self.supervisors():
            supervisor.poll()

    def supervisors(self) -> list[Supervisor]:
        return [h.supervisor for h in self.hosts] + ([self.fleet] if self.fleet is not None else [])

    def stop(self) -> None:
        """Stop every process (robots first), then remove the namespaces."""
        for host in self.hosts:
            host.supervisor.stop()
        if self.fleet is not None:
            self.fleet.stop()
        for host in self.hosts:
            host.network.destroy()
        self.hosts = []
        self.fleet = None

    def __enter__(self) -> SplitStack:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
