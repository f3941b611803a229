"""Who may do what on the bus: one identity per process, its rights from its role.

The router's ``access_control`` (zenoh 1.x) is generated from a list of
:class:`Identity`: default deny; every identity of the stack may *read* (subscribe,
query, watch liveliness) under ``himm/**``; what it may *write* (put, declare a
queryable and reply, declare a liveliness token) comes from its role:

=================  ===========================================================
role               writes
=================  ===========================================================
sonar-gateway      ``sonar/scan``
drive-gateway      ``odom``, ``sim/truth``, ``drive/state``
mapper             ``grid/delta``, ``grid/coalesced/delta``; the ``grid/snapshot``
                   and ``grid/coalesced/snapshot`` queryables and replies
planner            ``drive/cmd``, ``vfh/histogram``, ``goal/active``
archive            ``goal`` (its REST writes)
ros2               ``goal`` (goals from ROS 2: RViz's "2D Goal Pose")
operator           ``goal``
replay             recorded sensor and map data (``himm replay``), no commands
monitor            nothing: monitors, recorders, the Foxglove bridge, health
robot-router       what a robot's own services write (sonar and drive gateways,
                   mapper, planner), for those robots only
fleet-router       what the fleet's services write (archive, operator): goals
=================  ===========================================================

plus, for a service, its own ``status/<service>`` and ``alive/<service>``. The two
router roles are for a split deployment (``himm up --role robot|fleet``): each router
sees the other as one session that carries the traffic of the services behind it, so it
gets exactly the union of their rights, a robot's router scoped to its robots (a robot
cannot write another robot's keys or goals, the fleet cannot drive a robot). An identity
scoped to robots writes only those robots' keys (a robot's own gateways); an unscoped
one writes any robot's. Identities are matched by the CN of their client certificate
(``cert_common_names``, mutual TLS). Pure: no file is read or written here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from himm.wire import keys

ALL = keys.ALL_ROBOTS


@dataclass(frozen=True)
class Role:
    """What an identity of this role writes (topic names of :data:`himm.wire.keys.TOPICS`).

    Attributes:
        puts: topics it publishes.
        queryables: topics it answers queries on.
        service: the service name whose status and liveliness it declares (None: none).
        relays: roles whose writes this one carries (a router meshed to another:
            the services behind it).
    """

    puts: tuple[str, ...] = ()
    queryables: tuple[str, ...] = ()
    service: str | None = None
    relays: tuple[str, ...] = ()


#: What the replay identity may publish again: recorded sensor and map data. Drive
#: commands and goals are not among them: replayed onto a live bus they move a robot.
REPLAY_TOPICS = ("sonar_scan", "odometry", "sim_truth", "grid_delta", "vfh_histogram")

ROLES: dict[str, Role] = {
    "sonar-gateway": Role(puts=("sonar_scan",), service="sonar-gateway"),
    "drive-gateway": Role(puts=("odometry", "sim_truth", "drive_state"), service="drive-gateway"),
    "mapper": Role(
        puts=("grid_delta", "grid_coalesced_delta"),
        queryables=("grid_snapshot", "grid_coalesced_snapshot"),
        service="mapper",
    ),
    "planner": Role(puts=("drive_cmd", "vfh_histogram", "goal_active"), service="planner"),
    "archive": Role(puts=("goal",), service="archive"),
    "ros2": Role(puts=("goal",), service="ros2"),
    "operator": Role(puts=("goal",)),
    "replay": Role(puts=REPLAY_TOPICS),
    "monitor": Role(),
}
#: The services on a robot's own computer in a split deployment, and on the fleet's.
ROBOT_SERVICES = ("sonar-gateway", "drive-gateway", "mapper", "planner")
FLEET_SERVICES = ("archive", "operator")
ROLES["robot-router"] = Role(relays=ROBOT_SERVICES)
ROLES["fleet-router"] = Role(relays=FLEET_SERVICES)

#: zenoh's nine message kinds (egress must allow them all, or declared publishers see no
#: matching subscriber and drop their puts at the source).
MESSAGES = (
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
)
READ = ("declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query")


@dataclass(frozen=True)
class Identity:
    """One certificate's holder.

    Attributes:
        name: the certificate's CN, e.g. ``planner`` or ``sonar-gateway.r7``.
        role: a key of :data:`ROLES`.
        robots: the robots whose keys it may write; empty: every robot.
    """

    name: str
    role: str
    robots: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"unknown role {self.role!r}; expected one of {', '.join(ROLES)}")
        if not self.name or any(ch in self.name for ch in " /*$?#\"'"):
            raise ValueError(f"invalid identity name {self.name!r}")
        for robot in self.robots:
            keys.validate_robot_id(robot)

    @property
    def writes(self) -> bool:
        role = ROLES[self.role]
        return bool(role.puts or role.queryables or role.relays)


def _scope(identity: Identity) -> list[str]:
    return list(identity.robots) or [ALL]


def write_rules(identity: Identity) -> list[dict[str, Any]]:
    """The ingress rules that let ``identity`` write what its role writes (a relaying
    role: what each relayed role writes, in the identity's robot scope)."""
    role = ROLES[identity.role]
    rules = _role_rules(identity.name, role, _scope(identity))
    for relayed in role.relays:
        rules += _role_rules(f"{identity.name}-{relayed}", ROLES[relayed], _scope(identity))
    return rules


def _role_rules(prefix: str, role: Role, robots: list[str]) -> list[dict[str, Any]]:
    rules: list[dict[str, Any]] = []

    def rule(suffix: str, messages: list[str], key_exprs: list[str]) -> None:
        rules.append(
            {
                "id": f"{prefix}-{suffix}",
                "flows": ["ingress"],
                "permission": "allow",
                "messages": messages,
                "key_exprs": sorted(set(key_exprs)),
            }
        )

    puts = [keys.TOPICS[t].template.format(robot=r) for t in role.puts for r in robots]
    if role.service is not None:
        puts += [keys.status_key(r, role.service) for r in robots + [ALL]]
    if puts:
        rule("put", ["put"], puts)
    for topic in role.queryables:
        # The queryable is declared once for every robot; the replies are scoped.
        rule(f"{topic}-declare", ["declare_queryable"], [keys.TOPICS[topic].template.format(robot=ALL)])
        rule(f"{topic}-reply", ["reply"], [keys.TOPICS[topic].template.format(robot=r) for r in robots])
    if role.service is not None:
        rule(
            "alive",
            ["liveliness_token"],
            [keys.alive_key(r, role.service) for r in robots + [ALL]],
        )
    return rules


def access_control(identities: list[Identity]) -> dict[str, Any]:
    """The router's ``access_control`` section for these identities (default deny)."""
    if not identities:
        raise ValueError("at least one identity")
    names = [i.name for i in identities]
    if len(set(names)) != len(names):
        raise ValueError("an identity name is listed twice")
    rules: list[dict[str, Any]] = [
        {
            "id": "egress",
            "flows": ["egress"],
            "permission": "allow",
            "messages": list(MESSAGES),
            "key_exprs": [f"{keys.PREFIX}/**"],
        },
        {
            "id": "read",
            "flows": ["ingress"],
            "permission": "allow",
            "messages": list(READ),
            "key_exprs": [f"{keys.PREFIX}/**"],
        },
    ]
    subjects = [{"id": i.name, "cert_common_names": [i.name]} for i in identities]
    policies = [{"id": "everyone", "rules": ["egress", "read"], "subjects": names}]
    for identity in identities:
        own = write_rules(identity)
        rules += own
        if own:
            policies.append(
                {
                    "id": f"{identity.name}-writes",
                    "rules": [r["id"] for r in own],
                    "subjects": [identity.name],
                }
            )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def stack_identities(robots: list[str]) -> list[Identity]:
    """The identities of one machine's stack (``himm up``): one per service, the gateways
    scoped to the stack's robots, plus a read-only monitor, an operator and a replay."""
    scoped = tuple(robots)
    return [
        Identity("sonar-gateway", "sonar-gateway", scoped),
        Identity("drive-gateway", "drive-gateway", scoped),
        Identity("mapper", "mapper", scoped),
        Identity("planner", "planner", scoped),
        Identity("archive", "archive"),
        Identity("ros2", "ros2", scoped),
        Identity("operator", "operator"),
        Identity("monitor", "monitor"),
        Identity("replay", "replay", scoped),
    ]
