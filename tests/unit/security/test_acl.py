"""The router's access control, generated from identities and roles."""

from __future__ import annotations

import json

import pytest
import zenoh

from himm.wire import keys
from himm_services.security.acl import ROLES, Identity, access_control, stack_identities, write_rules


def writes_of(acl: dict, name: str) -> dict[str, set[str]]:
    """message kind -> key expressions this identity may write."""
    policies = [p for p in acl["policies"] if name in p["subjects"]]
    ids = {r for p in policies for r in p["rules"]}
    out: dict[str, set[str]] = {}
    for rule in acl["rules"]:
        if rule["id"] in ids and rule["flows"] == ["ingress"] and rule["id"] != "read":
            for message in rule["messages"]:
                out.setdefault(message, set()).update(rule["key_exprs"])
    return out


def test_each_service_writes_exactly_its_own_topics() -> None:
    acl = access_control(stack_identities(["r1", "r2"]))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    planner = writes_of(acl, "planner")
    assert keys.drive_cmd_key("r1") in planner["put"] and keys.vfh_histogram_key("r2") in planner["put"]
    assert not any("grid/delta" in k or k.endswith("/goal") for k in planner["put"])  # it sets no goal ...
    assert keys.goal_active_key("r1") in planner["put"]  # ... it says which one it drives to
    mapper = writes_of(acl, "mapper")
    assert keys.grid_delta_key("r1") in mapper["put"] and not any("drive" in k for k in mapper["put"])
    assert keys.grid_coalesced_delta_key("r2") in mapper["put"]
    # as the mapper declares them: both streams' snapshots
    assert mapper["declare_queryable"] == {keys.grid_snapshot_key("*"), keys.grid_coalesced_snapshot_key("*")}
    assert mapper["reply"] == {
        key(robot)
        for key in (keys.grid_snapshot_key, keys.grid_coalesced_snapshot_key)
        for robot in ("r1", "r2")
    }
    assert writes_of(acl, "sonar-gateway")["put"] >= {keys.sonar_scan_key("r1"), keys.sonar_scan_key("r2")}
    assert keys.sim_truth_key("r1") in writes_of(acl, "drive-gateway")["put"]
    assert keys.drive_state_key("r2") in writes_of(acl, "drive-gateway")["put"]
    assert not any("drive/state" in k for k in planner["put"] | mapper["put"])  # the gateway's word only
    assert writes_of(acl, "archive")["put"] >= {keys.goal_key("*")}
    assert writes_of(acl, "operator") == {"put": {keys.goal_key("*")}}
    assert writes_of(acl, "monitor") == {}  # read-only
    assert not any("drive/cmd" in k or "goal" in k for k in writes_of(acl, "replay")["put"])
    # each service vouches only for itself
    assert (
        keys.status_key("r1", "mapper") in mapper["put"]
        and keys.status_key("r1", "planner") not in mapper["put"]
    )
    assert mapper["liveliness_token"] >= {keys.alive_key("r1", "mapper")}


def test_a_robots_own_gateway_writes_only_that_robots_keys() -> None:
    gateway = Identity("sonar-gateway.r7", "sonar-gateway", ("r7",))
    rules = write_rules(gateway)
    keys_written = {k for r in rules for k in r["key_exprs"]}
    assert keys.sonar_scan_key("r7") in keys_written
    assert not any(k.startswith("himm/r1/") or k == keys.sonar_scan_key("*") for k in keys_written)


def test_bad_identities_and_lists_are_refused() -> None:
    with pytest.raises(ValueError, match="unknown role"):
        Identity("x", "superuser")
    with pytest.raises(ValueError, match="identity name"):
        Identity("a b", "monitor")
    with pytest.raises(ValueError, match="robot id"):
        Identity("g", "sonar-gateway", ("r/1",))
    with pytest.raises(ValueError, match="twice"):
        access_control([Identity("m", "monitor"), Identity("m", "operator")])


def test_zenoh_accepts_the_generated_section() -> None:
    conf = zenoh.Config()
    conf.insert_json5("access_control", json.dumps(access_control(stack_identities(["r1"]))))
    assert set(ROLES) >= {"monitor", "operator", "replay"}


def test_a_robots_router_relays_its_drive_gateways_state_for_that_robot_only() -> None:
    router = Identity("robot-router.r7", "robot-router", ("r7",))
    puts = {k for r in write_rules(router) if "put" in r["messages"] for k in r["key_exprs"]}
    assert keys.drive_state_key("r7") in puts and keys.odom_key("r7") in puts
    assert keys.drive_state_key("r1") not in puts and keys.drive_state_key("*") not in puts
    fleet = Identity("fleet-router", "fleet-router")
    assert not any("drive/state" in k for r in write_rules(fleet) for k in r["key_exprs"])
