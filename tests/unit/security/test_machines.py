"""The folders of a split deployment: one CA, its key on the fleet's machine only; each
router's rights the union of the services behind it, a robot's scoped to that robot."""

from __future__ import annotations

import json
from pathlib import Path

from himm_services.security import machines, pki
from himm_services.security.acl import Identity, write_rules
from himm_services.security.store import SecurityStore


def test_one_ca_its_key_only_in_the_fleets_folder(tmp_path: Path) -> None:
    folders = machines.make(tmp_path, {"r1": ["10.0.0.2"], "r2": []}, ["fleet.lan", "10.0.0.1"])
    assert set(folders) == {"fleet", "r1", "r2"}
    ca = (folders["fleet"] / "ca.pem").read_bytes()
    assert (folders["fleet"] / "ca.key").exists()
    for robot in ("r1", "r2"):
        folder = folders[robot]
        assert not (folder / "ca.key").exists() and not (folder / "api-token").exists()
        assert (folder / "ca.pem").read_bytes() == ca
        router = (folder / "router" / "cert.pem").read_bytes()
        assert pki.common_name(router) == f"router.{robot}" and pki.signed_by(router, ca)
        for name in ("sonar-gateway", "drive-gateway", "mapper", "planner", "monitor"):
            assert pki.signed_by((folder / name / "cert.pem").read_bytes(), ca)
        assert not (folder / "archive").exists()
        config = json.loads((folder / "router.json5").read_text())
        assert config["connect"]["endpoints"] == ["tls/fleet.lan:7447"]
    assert "10.0.0.2" in pki.server_hosts((folders["r1"] / "router" / "cert.pem").read_bytes())
    fleet_router = (folders["fleet"] / "router" / "cert.pem").read_bytes()
    assert {"fleet.lan", "10.0.0.1"} <= set(pki.server_hosts(fleet_router))
    assert not (folders["fleet"] / "planner").exists()


def test_each_side_knows_the_others_router_as_a_peer_with_its_services_rights(tmp_path: Path) -> None:
    folders = machines.make(tmp_path, {"r1": []}, ["fleet.lan"])
    fleet_acl = json.loads((folders["fleet"] / "acl.json5").read_text())
    subjects = {s["id"]: s["cert_common_names"] for s in fleet_acl["subjects"]}
    assert subjects["router.r1"] == ["router.r1"]
    rules = {r["id"]: r for r in fleet_acl["rules"]}
    mapper_puts = rules["router.r1-mapper-put"]["key_exprs"]
    assert "himm/r1/grid/delta" in mapper_puts and not any("r2" in k for k in mapper_puts)
    assert "himm/r1/drive/cmd" in rules["router.r1-planner-put"]["key_exprs"]
    robot_acl = json.loads((folders["r1"] / "acl.json5").read_text())
    robot_rules = {r["id"]: r for r in robot_acl["rules"]}
    fleet_puts = {k for i, r in robot_rules.items() if i.startswith("router-") for k in r["key_exprs"]}
    assert "himm/*/goal" in fleet_puts and not any("drive/cmd" in k for k in fleet_puts)
    assert {s["id"] for s in robot_acl["subjects"]} >= {"router", "planner", "monitor"}


def test_a_relaying_role_writes_exactly_what_its_relayed_roles_write() -> None:
    router = write_rules(Identity("router.r3", "robot-router", ("r3",)))
    alone = [
        r
        for name in ("sonar-gateway", "drive-gateway", "mapper", "planner")
        for r in write_rules(Identity(name, name, ("r3",)))
    ]
    assert sorted(k for r in router for k in r["key_exprs"]) == sorted(
        k for r in alone for k in r["key_exprs"]
    )


def test_making_the_folders_again_keeps_the_ca_and_the_certificates(tmp_path: Path) -> None:
    first = machines.make(tmp_path, {"r1": []}, ["fleet.lan"])
    cert = (first["r1"] / "planner" / "cert.pem").read_bytes()
    again = machines.make(tmp_path, {"r1": []}, ["fleet.lan"])
    assert (again["r1"] / "planner" / "cert.pem").read_bytes() == cert
    assert SecurityStore(again["fleet"]).peers() == [Identity("router.r1", "robot-router", ("r1",))]
