"""The robot on a network of its own: a network namespace joined to this one by a veth pair.

The robot-side services (sonar and drive gateways) run inside the namespace, as they would
on the robot's own computer; the router and everything else stay in this namespace, as on
a base station. The link between the two can then be cut (``down``/``up``) or made lossy
(iptables ``statistic`` drops inside the robot's namespace, both directions: these kernels
have no netem). Needs root (CAP_NET_ADMIN); :func:`unavailable` says why not, otherwise.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass

import psutil

#: The /30 subnets the links use: 10.213.N.0/30, N the network's index.
SUBNET_PREFIX = "10.213"
#: A robot namespace's name: its maker's process id (mod 100000) and the index.
_NAMESPACE = re.compile(r"himm-robot-(\d+)x(\d+)")


def _run(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(list(argv), capture_output=True, text=True, timeout=30)


def unavailable() -> str | None:
    """Why a robot network cannot be made here (None: it can)."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    for tool in ("ip", "iptables"):
        if shutil.which(tool) is None:
            return f"{tool} is not installed (Debian: iproute2, iptables)"
    probe = f"himm-probe-{os.getpid()}"
    made = _run("ip", "netns", "add", probe)
    if made.returncode != 0:
        return f"cannot create a network namespace: {made.stderr.strip()}"
    try:
        rules = _run("ip", "netns", "exec", probe, "iptables", "-L", "-n")
        if rules.returncode != 0:
            return f"iptables does not work in a namespace: {rules.stderr.strip()}"
    finally:
        _run("ip", "netns", "delete", probe)
    return None


def left_by_dead_runs(index: int) -> list[str]:
    """Robot namespaces of ``index`` whose maker's process no longer runs."""
    listed = _run("ip", "netns", "list")
    stale = []
    for line in listed.stdout.splitlines():
        found = _NAMESPACE.fullmatch(line.split(" ", 1)[0])
        if found is not None and int(found[2]) == index and not _alive(int(found[1])):
            stale.append(found[0])
    return stale


def _alive(pid_tag: int) -> bool:
    """Whether a process whose id is ``pid_tag`` mod 100000 may still run (any such pid)."""
    return any(pid % 100000 == pid_tag for pid in psutil.pids())


class NetworkError(RuntimeError):
    """An ``ip`` or ``iptables`` command failed (its message names the command)."""


@dataclass
class RobotNetwork:
    """A namespace for the robot side and a veth link to this namespace.

    Attributes:
        index: which /30 subnet (0..255), and which names (two links may coexist).
        base_ip: this namespace's end of the link (where the router listens).
        robot_ip: the robot namespace's end.
    """

    index: int

    def __post_init__(self) -> None:
        tag = f"{os.getpid() % 100000}x{self.index}"
        self.namespace = f"himm-robot-{tag}"
        self.base_if, self.robot_if = f"hb{tag}", f"hr{tag}"
        self.base_ip = f"{SUBNET_PREFIX}.{self.index}.1"
        self.robot_ip = f"{SUBNET_PREFIX}.{self.index}.2"
        self.lossy = False

    def _ip(self, *argv: str) -> None:
        done = _run(*argv)
        if done.returncode != 0:
            raise NetworkError(f"{' '.join(argv)}: {done.stderr.strip()}")

    def _in_robot(self, *argv: str) -> None:
        self._ip("ip", "netns", "exec", self.namespace, *argv)

    def create(self) -> RobotNetwork:
        """Make the namespace and the link, both ends up, loopback up inside.

        Namespaces of this index left by killed runs (their maker's process is gone) are
        removed first: their links hold this index's subnet, which would shadow ours."""
        self.destroy()  # a namespace left by a killed run of the same pid and index
        for stale in left_by_dead_runs(self.index):
            _run("ip", "netns", "delete", stale)  # its veth pair goes with it
        self._ip("ip", "netns", "add", self.namespace)
        self._ip("ip", "link", "add", self.base_if, "type", "veth", "peer", "name", self.robot_if)
        self._ip("ip", "link", "set", self.robot_if, "netns", self.namespace)
        self._ip("ip", "addr", "add", f"{self.base_ip}/30", "dev", self.base_if)
        self._ip("ip", "link", "set", self.base_if, "up")
        self._in_robot("ip", "addr", "add", f"{self.robot_ip}/30", "dev", self.robot_if)
        self._in_robot("ip", "link", "set", self.robot_if, "up")
        self._in_robot("ip", "link", "set", "lo", "up")
        return self

    def destroy(self) -> None:
        """Remove the namespace (its processes' sockets and the link go with it)."""
        _run("ip", "link", "delete", self.base_if)
        _run("ip", "netns", "delete", self.namespace)

    def prefix(self) -> list[str]:
        """The command prefix that runs a program inside the robot's namespace."""
        return ["ip", "netns", "exec", self.namespace]

    def down(self) -> None:
        """Cut the link (as a cable pulled or a radio out of range)."""
        self._ip("ip", "link", "set", self.base_if, "down")

    def up(self) -> None:
        """Restore the link."""
        self._ip("ip", "link", "set", self.base_if, "up")

    def loss(self, probability: float) -> None:
        """Drop each packet to and from the robot with ``probability`` (0 < p < 1)."""
        if not 0.0 < probability < 1.0:
            raise ValueError(f"loss probability must be in (0, 1), got {probability}")
        self.clear_loss()
        drop = ["-m", "statistic", "--mode", "random", "--probability", f"{probability:.4f}", "-j", "DROP"]
        self._in_robot("iptables", "-A", "INPUT", "-i", self.robot_if, *drop)
        self._in_robot("iptables", "-A", "OUTPUT", "-o", self.robot_if, *drop)
        self.lossy = True

    def clear_loss(self) -> None:
        """Stop dropping packets."""
        if self.lossy:
            self._in_robot("iptables", "-F", "INPUT")
            self._in_robot("iptables", "-F", "OUTPUT")
        self.lossy = False

    def __enter__(self) -> RobotNetwork:
        return self.create()

    def __exit__(self, *exc: object) -> None:
        self.destroy()
