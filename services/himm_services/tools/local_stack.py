"""Where the local stack is: the small state file ``himm up`` writes, so that the tools
that join a bus (monitor, record, replay, foxglove, health) find its router by themselves.

``himm up`` writes ``stack.json`` while it runs and removes it when it stops. The file
names the router's endpoint, whether the bus is secured, the security folder (whose
``monitor`` and ``replay`` identities the tools use), the REST API, the token's file, the
robots and the pid of ``himm up`` (a file whose process is gone is stale and ignored, and
so is one another user owns). It holds no secret: the keys and the token stay in the
security folder, readable by their owner only.

Where: ``$HIMM_STACK_FILE`` if set, else ``$XDG_STATE_HOME/himm/stack.json`` (by default
``~/.local/state/himm/stack.json``): one per user, so a monitor started from any folder
finds the stack. With two stacks running, the file names the one started last.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from himm_services.runtime.settings import HimmSettings
from himm_services.tools.stack import StackConfig

STACK_FILE_VARIABLE = "HIMM_STACK_FILE"


def stack_file() -> Path:
    """The state file's path (see the module docstring)."""
    explicit = os.environ.get(STACK_FILE_VARIABLE)
    if explicit:
        return Path(explicit)
    state = os.environ.get("XDG_STATE_HOME")
    if not state:
        try:
            state = str(Path.home() / ".local" / "state")
        except RuntimeError:  # no home (a container's user without one): nowhere to look
            state = f"/tmp/himm-{os.getuid()}"
    return Path(state) / "himm" / "stack.json"


@dataclass(frozen=True)
class LocalStack:
    """What a running ``himm up`` tells the tools.

    Attributes:
        pid: the process id of ``himm up``.
        endpoint: the router as clients connect to it, e.g. ``tls/127.0.0.1:7447``.
        secure: mutual TLS and access control on the bus.
        security_dir: the folder of its identities and REST token (absolute).
        rest_api: the archive's base URL, e.g. ``http://127.0.0.1:8080``.
        token_file: the REST write token's file (the token in use, given or generated).
        robots: the simulated robots' ids.
    """

    pid: int
    endpoint: str
    secure: bool
    security_dir: str
    rest_api: str
    token_file: str
    robots: list[str]

    @classmethod
    def of(cls, config: StackConfig, pid: int) -> LocalStack:
        return cls(
            pid=pid,
            endpoint=config.client_endpoint,
            secure=config.secure,
            security_dir=str(config.security_dir.resolve()),
            rest_api=f"http://{config.http_host}:{config.http_port}",
            token_file=str(config.token_file.resolve()),
            robots=config.robot_ids,
        )

    def identity(self, name: str = "monitor") -> Path | None:
        """The identity folder a tool joins this stack's bus with (None when insecure)."""
        return Path(self.security_dir) / name if self.secure else None

    def client_settings(self, identity: str = "monitor") -> HimmSettings:
        """A client of this stack's router, as ``identity`` when the bus is secured."""
        return HimmSettings(
            zenoh_mode="client", zenoh_connect=[self.endpoint], zenoh_identity=self.identity(identity)
        )


def write(stack: LocalStack, path: Path | None = None) -> Path:
    """Write the state file (its folder made if missing); returns its path."""
    path = path or stack_file()
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(asdict(stack), indent=2) + "\n", encoding="utf-8")
    partial.replace(path)  # readers never see half a file
    return path


def remove(pid: int, path: Path | None = None) -> None:
    """Remove the state file if it is the one process ``pid`` wrote (another stack's stays)."""
    path = path or stack_file()
    found = _load(path)
    if found is not None and found.pid == pid:
        path.unlink(missing_ok=True)


def find(path: Path | None = None) -> LocalStack | None:
    """The running local stack, or None (no file, an unreadable one, or its process is gone)."""
    found = _load(path or stack_file())
    return found if found is not None and _alive(found.pid) else None


def _load(path: Path) -> LocalStack | None:
    """The file's stack; None if it is missing, unreadable, malformed or someone else's
    (a file another user wrote must not point this user's tools at a router)."""
    try:
        if path.stat().st_uid != os.getuid():
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
        return LocalStack(**data)
    except (OSError, ValueError, TypeError):
        return None


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True
