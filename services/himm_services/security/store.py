"""The folder that holds a stack's security material, made on first use and reused.

Layout (directories 0700, files 0600)::

    security/
      ca.pem  ca.key             the private CA
      router/ca.pem cert.pem key.pem           the router's server certificate
      <identity>/ca.pem cert.pem key.pem       one client certificate per identity
      identities.json            who was issued what (name, role, robots)
      peers.json                 (split deployments) the other machine's router: in the
                                 ACL, its certificate elsewhere
      acl.json5                  the router's access_control, from identities.json
      router.json5               a complete zenohd config (TLS, mTLS, ACL) for deployments
      api-token                  the archive's REST bearer token

An identity folder is all a process needs to join the bus:
``HIMM_ZENOH_IDENTITY=<security>/monitor`` (or ``--identity``). Certificates that
expire within 30 days are issued again; a router whose host names changed gets a new
certificate; the CA and the token are never replaced unless their files are removed.
"""

from __future__ import annotations

import json
import os
import secrets
from dataclasses import asdict
from pathlib import Path
from typing import Any

from himm_services.security import pki
from himm_services.security.acl import Identity, access_control

ROUTER = "router"
DEFAULT_HOSTS = ("localhost", "127.0.0.1", "::1")


def _write_private(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` readable by its owner only (created 0600, atomically)."""
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as out:
        out.write(data)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def _private_dir(path: Path) -> Path:
    path.mkdir(parents=True, exist_ok=True)
    os.chmod(path, 0o700)
    return path


class SecurityStore:
    """The security folder of one stack (see the module docstring)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    # ------------------------------------------------------------------ paths
    def identity_dir(self, name: str) -> Path:
        return self.root / name

    @property
    def acl_file(self) -> Path:
        return self.root / "acl.json5"

    @property
    def router_config_file(self) -> Path:
        return self.root / "router.json5"

    @property
    def token_file(self) -> Path:
        return self.root / "api-token"

    # ------------------------------------------------------------------ making
    def ensure(
        self,
        identities: list[Identity],
        hosts: list[str] | None = None,
        *,
        router_name: str = ROUTER,
        ca: pki.Issued | None = None,
        peers: list[Identity] | None = None,
        connect: list[str] | None = None,
        token: bool = True,
    ) -> None:
        """Make what is missing or expiring: the CA, the router's certificate (valid for
        ``hosts`` besides localhost), a certificate per identity, the ACL, the token.

        A split deployment's folders (:mod:`himm_services.security.machines`) also give:
        ``router_name``, the CN of the router's certificate (a robot's router is
        ``router.<robot>``); ``ca``, another folder's CA, whose key stays there (only
        ca.pem is written here); ``peers``, identities in the ACL without a certificate
        here (the other machine's router, kept in peers.json); ``connect``, where
        router.json5's router connects (the fleet's router); ``token``: whether the
        REST token is made (a robot's folder has none: no archive runs there)."""
        _private_dir(self.root)
        ca = self._ca() if ca is None else self._foreign_ca(ca)
        names = sorted(set(DEFAULT_HOSTS) | set(hosts or ()))
        self._leaf(ca, ROUTER, names, router_name)
        for identity in identities:
            self._leaf(ca, identity.name, None)
        known = {i.name: i for i in self.identities()}
        known.update({i.name: i for i in identities})
        everyone = sorted(known.values(), key=lambda i: i.name)
        _write_private(
            self.root / "identities.json", json.dumps([asdict(i) for i in everyone], indent=1).encode()
        )
        if peers is not None:
            _write_private(self.peers_file, json.dumps([asdict(i) for i in peers], indent=1).encode())
        acl = access_control(everyone + self.peers())
        _write_private(self.acl_file, json.dumps(acl, indent=1).encode())
        config = self.router_config(acl, "/secrets", connect=connect)
        _write_private(self.router_config_file, json.dumps(config, indent=1).encode())
        if token:
            self.ensure_token()

    @property
    def peers_file(self) -> Path:
        return self.root / "peers.json"

    def ca(self) -> pki.Issued:
        """This folder's CA, key included (the folder that issues; not a robot's)."""
        return self._ca()

    def _foreign_ca(self, ca: pki.Issued) -> pki.Issued:
        _write_private(self.root / "ca.pem", ca.cert_pem)
        return ca

    def keep_token(self, token: str) -> None:
        """Keep ``token`` as the REST token (``himm up --token``): the file always holds the
        token in use, so what reads it (the README's examples, a script) gets the right one."""
        _private_dir(self.root)
        _write_private(self.token_file, token.encode())

    def ensure_token(self) -> str:
        """The REST token, made on first use."""
        _private_dir(self.root)
        if not self.token_file.exists():
            _write_private(self.token_file, secrets.token_urlsafe(32).encode())
        return self.api_token()

    def _ca(self) -> pki.Issued:
        cert, key = self.root / "ca.pem", self.root / "ca.key"
        if cert.exists() and key.exists():
            return pki.Issued(cert.read_bytes(), key.read_bytes())
        ca = pki.make_ca()
        _write_private(key, ca.key_pem)
        _write_private(cert, ca.cert_pem)
        return ca

    def _leaf(
        self, ca: pki.Issued, name: str, server_hosts: list[str] | None, common_name: str | None = None
    ) -> None:
        folder = _private_dir(self.identity_dir(name))
        cert = folder / "cert.pem"
        common_name = common_name or name
        fresh = (
            cert.exists()
            and (folder / "key.pem").exists()
            and pki.signed_by(cert.read_bytes(), ca.cert_pem)
            and pki.common_name(cert.read_bytes()) == common_name
            and not pki.expires_soon(cert.read_bytes())
            and (server_hosts is None or set(server_hosts) <= set(pki.server_hosts(cert.read_bytes())))
        )
        if not fresh:
            issued = pki.issue(ca, common_name, server_hosts=server_hosts)
            _write_private(folder / "key.pem", issued.key_pem)
            _write_private(cert, issued.cert_pem)
        _write_private(folder / "ca.pem", ca.cert_pem)

    # ------------------------------------------------------------------ reading
    def identities(self) -> list[Identity]:
        """The identities issued so far (from identities.json)."""
        path = self.root / "identities.json"
        if not path.exists():
            return []
        return [
            Identity(d["name"], d["role"], tuple(d.get("robots", ())))
            for d in json.loads(path.read_text(encoding="utf-8"))
        ]

    def peers(self) -> list[Identity]:
        """The ACL's identities whose certificates another folder holds (peers.json)."""
        if not self.peers_file.exists():
            return []
        return [
            Identity(d["name"], d["role"], tuple(d.get("robots", ())))
            for d in json.loads(self.peers_file.read_text(encoding="utf-8"))
        ]

    def api_token(self) -> str:
        return self.token_file.read_text(encoding="utf-8").strip()

    @staticmethod
    def router_config(
        acl: dict[str, Any], secrets_dir: str, port: int = 7447, connect: list[str] | None = None
    ) -> dict[str, Any]:
        """A zenohd config: TLS only, client certificates required, the ACL; secrets
        (``router/``) under ``secrets_dir`` as mounted in the router's container; a
        robot's router also connects to ``connect`` (the fleet's router) with the same
        certificate."""
        router = f"{secrets_dir}/{ROUTER}"
        return {
            "mode": "router",
            "listen": {"endpoints": [f"tls/[::]:{port}"]},
            **({"connect": {"endpoints": connect}} if connect else {}),
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
            "timestamping": {"enabled": {"router": True}},
            "transport": {
                "link": {
                    "protocols": ["tls"],
                    "tls": {
                        "root_ca_certificate": f"{router}/ca.pem",
                        "listen_certificate": f"{router}/cert.pem",
                        "listen_private_key": f"{router}/key.pem",
                        "connect_certificate": f"{router}/cert.pem",
                        "connect_private_key": f"{router}/key.pem",
                        "enable_mtls": True,
                        "close_link_on_expiration": True,
                    },
                }
            },
            "access_control": acl,
        }
