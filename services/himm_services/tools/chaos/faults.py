"""The faults ``himm chaos`` injects into a running stack, one function each.

Each takes the :class:`Target` (the supervised stack and what it runs on) and returns
when the fault is over: the service restarted, the link back, the disk free again. The
bus attacks come from identities that hold the right to put on the topic: on a secured
bus a forged delta or a flood is a buggy or compromised component, not a stranger.
"""

from __future__ import annotations

import json
import signal
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from himm.wire import codec, keys
from himm.wire.messages import SNAPSHOT_TILE, Goal, GridDelta, GridSnapshot
from himm_services.runtime.bus import Bus
from himm_services.tools.chaos.network import RobotNetwork
from himm_services.tools.stack import StackConfig
from himm_services.tools.up import Supervisor

#: Malformed payloads: empty, a reserved msgpack byte, text, a foreign schema, a bare array.
GARBAGE = (b"", b"\xc1", b"not msgpack at all", b"\x81\xa6schema\xa9himm.nope", b"\x92\x01\x02" * 100)

#: A map id no mapper made.
FOREIGN_MAP = "ffffffffffffffff"


def writers(robot: str) -> dict[str, str]:
    """Every topic of ``robot`` and the identity that may put on it."""
    return {
        keys.sonar_scan_key(robot): "sonar-gateway",
        keys.odom_key(robot): "drive-gateway",
        keys.grid_delta_key(robot): "mapper",
        keys.grid_coalesced_delta_key(robot): "mapper",
        keys.vfh_histogram_key(robot): "planner",
        keys.drive_cmd_key(robot): "planner",
        keys.goal_key(robot): "operator",
        keys.status_key(robot, "mapper"): "mapper",
        keys.sim_truth_key(robot): "drive-gateway",
        keys.drive_state_key(robot): "drive-gateway",
    }


@dataclass
class Target:
    """What the faults act on.

    Attributes:
        supervisor: the stack's processes.
        config: the stack's settings.
        robot: the robot the bus attacks aim at.
        network: the robot side's own network (None: everything on loopback).
        disk: the archive's data folder on a small tmpfs of its own (None: not mounted).
        poll: called while a fault waits (restarts dead services, watches the bus).
    """

    supervisor: Supervisor
    config: StackConfig
    robot: str = "r1"
    network: RobotNetwork | None = None
    disk: Path | None = None
    poll: Callable[[], None] = lambda: None

    @property
    def api(self) -> str:
        return f"http://127.0.0.1:{self.config.http_port}"

    def wait(self, condition: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.poll()
            if condition():
                return True
            time.sleep(0.05)
        return False

    def hold(self, seconds: float) -> None:
        """Let ``seconds`` pass (a fault's own duration), polling meanwhile."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.poll()
            time.sleep(min(0.05, left))

    def bus(self, identity: str) -> Bus:
        return Bus(self.config.client_settings(identity), f"chaos-{identity}")


def http(method: str, url: str, token: str | None = None, body: Any = None) -> tuple[int, bytes]:
    """One HTTP request: (status, body); (0, reason) when nothing answered."""
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        request.add_header("Content-Type", "application/json")
    if token is not None:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return int(response.status), response.read()
    except urllib.error.HTTPError as exc:
        return int(exc.code), exc.read()
    except OSError as exc:
        return 0, str(exc).encode()


# ------------------------------------------------------------------ processes
def kill(target: Target, service: str) -> dict[str, Any]:
    """kill -9 of one service (the supervisor restarts it, as it would a crash)."""
    target.supervisor.kill(service, signal.SIGKILL)
    return {}


# ------------------------------------------------------------------ the bus
def flood(target: Target, messages: int = 20_000) -> dict[str, Any]:
    """Malformed payloads on every topic of the robot, as fast as they go out."""
    topics = writers(target.robot)
    buses = {name: target.bus(name) for name in set(topics.values())}
    for bus in buses.values():
        bus.__enter__()
    try:
        publishers = [buses[name]._session().declare_publisher(key) for key, name in topics.items()]
        sent = 0
        while sent < messages:
            for publisher in publishers:
                publisher.put(GARBAGE[sent % len(GARBAGE)])
                sent += 1
    finally:
        for bus in buses.values():
            bus.close()
    return {"messages": sent, "topics": len(topics)}


def forged_deltas(target: Target) -> dict[str, Any]:
    """Well-formed grid deltas no mapper made, on both delta streams (the planner's and
    the archive's): far ahead, at the end of the seq space, and from another map; the
    replicas must drop them and keep in sync."""
    streams = (
        (keys.grid_snapshot_key(target.robot), keys.grid_delta_key(target.robot)),
        (keys.grid_coalesced_snapshot_key(target.robot), keys.grid_coalesced_delta_key(target.robot)),
    )
    forged = 0
    with target.bus("mapper") as bus:
        for snapshot_key, delta_key in streams:
            # The first chunk says the map and seq to forge against; its first tile a cell.
            snap = next(bus.get(snapshot_key, GridSnapshot, timeout=5.0), None)
            if snap is None:
                return {"forged": forged, "reason": f"no snapshot on {snapshot_key} to forge from"}
            publisher = bus._session().declare_publisher(delta_key)
            cells = (snap.tiles[:1].astype(np.int64) * SNAPSHOT_TILE).astype(np.int32)
            values = np.zeros(len(cells), dtype=np.uint8)
            for delta in (
                GridDelta(target.robot, snap.map_id, snap.seq + 1000, 0, "map", 0.1, cells, values),
                GridDelta(target.robot, snap.map_id, 2**64 - 1, 0, "map", 0.1, cells, values),
                GridDelta(target.robot, FOREIGN_MAP, snap.seq + 1, snap.seq, "map", 0.1, cells, values),
            ):
                publisher.put(codec.encode(delta))
                forged += 1
        time.sleep(0.2)  # let the puts leave before the session closes
    return {"forged": forged}


def absurd_goals(target: Target) -> dict[str, Any]:
    """Goals no robot could mean: one on the bus, one through the REST API."""
    with target.bus("operator") as bus:
        publisher = bus._session().declare_publisher(keys.goal_key(target.robot))
        publisher.put(codec.encode(Goal(target.robot, time.time_ns(), "map", 1e300, 0.0, 0.3)))
        time.sleep(0.2)
    status, body = http(
        "POST",
        f"{target.api}/robots/{target.robot}/goal",
        target.config.token(),
        {"x_m": 1e6, "y_m": 1e6},
    )
    return {"rest_status": status, "rest_reason": _reason(body)}


def _reason(body: bytes) -> str:
    """The reason of an API error (``{"error": {"status", "reason"}}``)."""
    try:
        return str(json.loads(body)["error"]["reason"])[:200]
    except (ValueError, KeyError, TypeError):
        return body[:200].decode(errors="replace")


# ------------------------------------------------------------------ the disk
def full_disk(target: Target, hold_s: float = 3.0) -> dict[str, Any]:
    """Fill the archive's disk until /healthz says 503, hold it full, free it; over when
    /healthz says 200 again (writes resumed by themselves)."""
    assert target.disk is not None
    ballast = target.disk / "chaos-ballast"
    chunk = b"\0" * 2**20
    with ballast.open("wb") as out:
        try:
            while True:
                out.write(chunk)
                out.flush()
        except OSError:
            pass  # full
    refused = target.wait(lambda: http("GET", f"{target.api}/healthz")[0] == 503, 30)
    target.hold(hold_s)  # the fault's own duration: writes fail meanwhile
    try:
        ballast.unlink()
    except FileNotFoundError:
        pass
    recovered = target.wait(lambda: http("GET", f"{target.api}/healthz")[0] == 200, 30)
    return {"healthz_503": refused, "healthz_200_after": recovered}


# ------------------------------------------------------------------ the network
def link_down(target: Target, seconds: float = 3.0) -> dict[str, Any]:
    """Cut the robot's link for ``seconds``."""
    assert target.network is not None
    target.network.down()
    target.hold(seconds)
    target.network.up()
    return {"seconds": seconds}


def packet_loss(target: Target, probability: float = 0.3, seconds: float = 20.0) -> dict[str, Any]:
    """Drop ``probability`` of the packets to and from the robot for ``seconds``."""
    assert target.network is not None
    target.network.loss(probability)
    target.hold(seconds)
    target.network.clear_loss()
    return {"probability": probability, "seconds": seconds}
