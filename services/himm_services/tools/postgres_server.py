"""A throwaway PostgreSQL server: ``initdb`` into a temporary folder, ``pg_ctl start``.

For the tests and for ``himm bench archive``, which measure the archive against a real
server without asking the user for one. The server listens on a free loopback port
(password logins, scram-sha-256) and on a unix socket in its folder (trust, for the
superuser work of setting it up). As root, initdb and postgres refuse to run: they run
as the ``postgres`` user (Debian's package makes it) through ``runuser``, in a folder
that user owns. :func:`find_binaries` looks on PATH and in Debian's
``/usr/lib/postgresql/*/bin``. Not for production: fsync stays on, but the data lives
in a temporary folder that :meth:`PostgresServer.stop` removes.
"""

from __future__ import annotations

import os
import pwd
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import psycopg

__all__ = ["PASSWORD", "USER", "PostgresServer", "ServerError", "find_binaries"]

#: The password of the login role the databases belong to (loopback only, a throwaway server).
PASSWORD = "pw-not-to-be-logged-7f3a"
USER = "himm"
RUN_AS = "postgres"


class ServerError(RuntimeError):
    """The server could not be set up or started; the message holds its output."""


def find_binaries() -> Path | None:
    """The folder holding ``initdb``, ``pg_ctl`` and ``postgres``, if any."""
    on_path = shutil.which("initdb")
    candidates = [Path(on_path).resolve().parent] if on_path else []
    debian = sorted(
        Path("/usr/lib/postgresql").glob("*/bin"),
        key=lambda p: int(re.sub(r"\D", "", p.parent.name) or 0),
        reverse=True,
    )
    for folder in [*candidates, *debian]:
        if all((folder / name).exists() for name in ("initdb", "pg_ctl", "postgres")):
            return folder
    return None


class PostgresServer:
    """One PostgreSQL server in a temporary folder, on ``port`` (loopback)."""

    def __init__(self, binaries: Path, port: int) -> None:
        self.binaries = binaries
        self.port = port
        self.root = Path(tempfile.mkdtemp(prefix="himm-pg-"))
        self.data = self.root / "data"
        self.sockets = self.root / "sockets"
        self.logfile = self.root / "server.log"
        self.as_root = os.geteuid() == 0
        self.sockets.mkdir()
        if self.as_root:
            owner = pwd.getpwnam(RUN_AS)  # KeyError: no postgres user to run the server as
            for path in (self.root, self.sockets):
                os.chown(path, owner.pw_uid, owner.pw_gid)
        self._counter = 0

    def _run(self, *argv: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
        command = [str(self.binaries / argv[0]), *argv[1:]]
        if self.as_root:
            command = ["runuser", "-u", RUN_AS, "--", *command]
        return subprocess.run(command, capture_output=True, text=True, timeout=timeout, cwd=self.root)

    def start(self) -> PostgresServer:
        """Create the cluster, start it and make the login role; ServerError if any step fails."""
        pwfile = self.root / "pwfile"
        pwfile.write_text("postgres-superuser-pw\n")
        if self.as_root:
            owner = pwd.getpwnam(RUN_AS)
            os.chown(pwfile, owner.pw_uid, owner.pw_gid)
        done = self._run(
            "initdb",
            "-D",
            str(self.data),
            "-U",
            "postgres",
            "--auth-local=trust",
            "--auth-host=scram-sha-256",
            f"--pwfile={pwfile}",
            "-E",
            "UTF8",
            "--no-instructions",
        )
        if done.returncode != 0:
            raise ServerError(f"initdb failed:\n{done.stdout}\n{done.stderr}")
        done = self._start_server()
        if done.returncode != 0:
            raise ServerError(f"pg_ctl start failed:\n{done.stdout}\n{done.stderr}\n{self.log()}")
        with self.superuser() as conn:
            conn.execute(f"CREATE ROLE {USER} LOGIN PASSWORD '{PASSWORD}'")
        return self

    def _start_server(self) -> subprocess.CompletedProcess[str]:
        options = (
            f"-p {self.port} -k {self.sockets} -c listen_addresses=127.0.0.1 "
            "-c max_connections=200 -c shared_buffers=32MB -c log_min_messages=warning"
        )
        return self._run(
            "pg_ctl", "-D", str(self.data), "-l", str(self.logfile), "-o", options, "-w", "-t", "120", "start"
        )

    def log(self) -> str:
        """The end of the server's log file."""
        try:
            return self.logfile.read_text(errors="replace")[-4000:]
        except OSError:
            return ""

    def superuser(self, dbname: str = "postgres") -> psycopg.Connection:
        """A superuser connection over the unix socket (autocommit)."""
        return psycopg.connect(
            host=str(self.sockets), port=self.port, user="postgres", dbname=dbname, autocommit=True
        )

    def url(self, dbname: str, password: str = PASSWORD) -> str:
        """The login role's URL for ``dbname`` (it holds the password)."""
        return f"postgresql://{USER}:{password}@127.0.0.1:{self.port}/{dbname}"

    def new_database(self) -> str:
        """A new, empty database owned by the login role; its URL."""
        self._counter += 1
        name = f"t{self._counter}"
        with self.superuser() as conn:
            conn.execute(f"CREATE DATABASE {name} OWNER {USER}")
        return self.url(name)

    def restart(self) -> None:
        """Stop the server at once (every session dropped, as in a crash) and start it again."""
        done = self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "-t", "60", "stop")
        if done.returncode != 0:
            raise ServerError(f"pg_ctl stop failed:\n{done.stderr}")
        done = self._start_server()
        if done.returncode != 0:
            raise ServerError(f"pg_ctl start failed:\n{done.stderr}\n{self.log()}")

    def stop(self) -> None:
        """Stop the server and remove its folder."""
        if self.data.exists():
            self._run("pg_ctl", "-D", str(self.data), "-m", "immediate", "-w", "-t", "60", "stop")
        shutil.rmtree(self.root, ignore_errors=True)
