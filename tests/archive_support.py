"""Test helpers for the map archive: a mapper on a real zenoh session and the archive as a process.

* :class:`BusMapper` plays the mapper: a real :class:`~himm.mapping.grid.HistogramGrid` fed
  with sonar readings, a :class:`~himm.wire.messages.GridDelta` per step from
  ``changes_since``, a queryable answering snapshot queries, and the liveliness token
  ``himm/{robot}/alive/mapper``. It listens on a loopback port the archive connects to.
* :class:`ArchiveProcess` runs ``python -m himm_services.archive.service`` with its
  settings in the environment, collects its log lines, and stops it (terminate, then
  kill) or kills it with SIGKILL.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np
import zenoh

from himm.mapping.grid import HistogramGrid
from himm.mapping.replica import delta_since
from himm.mapping.snapshots import snapshot_chunks, snapshot_of
from himm.wire import keys
from himm.wire.messages import GridDelta, GridSnapshot
from himm_services.runtime.bus import Bus, Flow, Inbox, reply_many
from himm_services.runtime.settings import HimmSettings
from himm_services.tools.bench.workload import sonar_readings

TOKEN = "test-token-0123456789"
VERSION_LINE = re.compile(r"version written map=(\S+) version=(\d+) robot=(\S+) seq=(\d+)")


def wait_for(predicate: Callable[[], object], timeout: float = 10.0, step: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step)
    return bool(predicate())


class BusMapper:
    """A mapper's delta stream on a real zenoh session (peer, listening on ``port``): a
    delta per :meth:`step` (none when nothing changed) and the stream's snapshots; the
    coalesced stream (what the archive replicates), or with ``coalesced=False`` the scan
    stream (what a planner or a bridge replicates)."""

    def __init__(
        self,
        port: int,
        robot: str = "r1",
        map_id: str = "m1",
        readings_seed: int = 0,
        token: bool = True,
        coalesced: bool = True,
    ) -> None:
        self.robot = robot
        self.map_id = map_id
        self.bus = Bus(
            HimmSettings(zenoh_mode="peer", zenoh_listen=[f"tcp/127.0.0.1:{port}"], zenoh_insecure=True),
            "mapper",
        )
        self.bus.__enter__()
        if coalesced:
            delta_key, self.snapshot_key = keys.grid_coalesced_delta_key, keys.grid_coalesced_snapshot_key
        else:
            delta_key, self.snapshot_key = keys.grid_delta_key, keys.grid_snapshot_key
        flow = Flow.COALESCED if coalesced else Flow.MAP
        self.publisher = self.bus.publisher(delta_key(robot), GridDelta, flow)
        self.queries: Inbox[zenoh.Query] = Inbox()
        self.bus.queryable(self.snapshot_key(robot), self.queries)
        self.token: zenoh.LivelinessToken | None = None
        if token:
            self.declare_token()
        self.lock = threading.Lock()
        self.answering = True
        self.snapshots_served = 0
        self.snapshot_ids = 0
        self._new_map(map_id)
        self._readings = sonar_readings(50_000, seed=readings_seed)
        self._cursor = 0
        self._stop = threading.Event()
        self._server = threading.Thread(target=self._serve, daemon=True)
        self._server.start()

    # -- map state
    def _new_map(self, map_id: str) -> None:
        self.map_id = map_id
        self.grid = HistogramGrid()
        self.point = self.grid.checkpoint()
        self.seq = 0
        self.deltas: list[tuple[np.ndarray, np.ndarray]] = []  # deltas[k] is seq k + 1

    def new_map(self, map_id: str) -> None:
        """The mapper restarts with a new map id (and an empty grid)."""
        with self.lock:
            self._new_map(map_id)

    def declare_token(self) -> None:
        session = self.bus.session
        assert session is not None
        self.token = session.liveliness().declare_token(keys.alive_key(self.robot, "mapper"))

    def drop_token(self) -> None:
        if self.token is not None:
            self.token.undeclare()
            self.token = None

    def step(self, readings: int = 240, publish: bool = True) -> GridDelta | None:
        """Apply the next readings; publish their delta (or skip it: a gap)."""
        x, y, theta, r = self._readings
        lo = self._cursor % (len(x) - readings)
        self._cursor += readings
        with self.lock:
            self.grid.apply(
                x[lo : lo + readings], y[lo : lo + readings], theta[lo : lo + readings], r[lo : lo + readings]
            )
            delta, self.point = delta_since(
                self.grid, self.point, self.robot, self.map_id, self.seq + 1, (self.seq + 1) * 1_000_000
            )
            if len(delta.values) == 0:
                return None
            self.seq += 1
            self.deltas.append((delta.cells.copy(), delta.values.copy()))
        if publish:
            self.publisher.put(delta)
        return delta

    def grid_at(self, seq: int) -> HistogramGrid:
        """The grid as it was after delta ``seq`` of the current map."""
        grid = HistogramGrid()
        with self.lock:
            deltas = list(self.deltas[:seq])
        for cells, values in deltas:
            grid.apply_delta(cells, values)
        return grid

    def snapshot(self) -> list[GridSnapshot]:
        """The chunks of the grid's snapshot now (as the mapper service answers)."""
        with self.lock:
            self.snapshot_ids += 1
            whole = snapshot_of(self.grid, self.robot, self.map_id, self.seq, self.seq * 1_000_000)
            return snapshot_chunks(whole, self.snapshot_ids)

    def _serve(self) -> None:
        while not self._stop.is_set():
            query = self.queries.take(0.1)
            if query is None:
                continue
            if not self.answering:
                query.drop()
                continue
            key = self.snapshot_key(self.robot)
            reply_many(query, [(key, chunk) for chunk in self.snapshot()])
            self.snapshots_served += 1

    def close(self) -> None:
        self._stop.set()
        self.queries.close()
        self._server.join(timeout=5)
        self.drop_token()
        self.bus.close()


class ArchiveProcess:
    """``python -m himm_services.archive.service`` as a child process."""

    def __init__(self, data_dir: Path, http_port: int, zenoh_port: int, **settings: object) -> None:
        self.data_dir = data_dir
        self.http_port = http_port
        self.base_url = f"http://127.0.0.1:{http_port}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
        env.update(
            {
                "HIMM_DATA_DIR": str(data_dir),
                "HIMM_HTTP_HOST": "127.0.0.1",
                "HIMM_HTTP_PORT": str(http_port),
                "HIMM_ZENOH_MODE": "client",
                "HIMM_ZENOH_CONNECT": f"tcp/127.0.0.1:{zenoh_port}",
                "HIMM_API_TOKEN": TOKEN,
                "HIMM_VERSION_INTERVAL_S": "1.0",
                "HIMM_SNAPSHOT_TIMEOUT_S": "1.0",
                "HIMM_SNAPSHOT_BACKOFF_MAX_S": "1.0",
                "HIMM_IDLE_PROBE_S": "1.0",
                "PYTHONUNBUFFERED": "1",
            }
        )
        env.update({f"HIMM_{k.upper()}": str(v) for k, v in settings.items()})
        self.env = env
        self.proc: subprocess.Popen[str] | None = None
        self.lines: list[str] = []
        self._reader: threading.Thread | None = None

    def start(self, wait: bool = True) -> ArchiveProcess:
        self.lines = []
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "himm_services.archive.service"],
            env=self.env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        proc = self.proc

        def read() -> None:
            assert proc.stderr is not None
            for line in proc.stderr:
                self.lines.append(line.rstrip("\n"))

        self._reader = threading.Thread(target=read, daemon=True)
        self._reader.start()
        if wait:
            assert self.wait_ready(), "archive did not come up:\n" + self.log()
        return self

    def wait_ready(self, timeout: float = 30.0) -> bool:
        def up() -> bool:
            if self.proc is not None and self.proc.poll() is not None:
                return True
            try:
                return httpx.get(self.base_url + "/healthz", timeout=1.0).status_code in (200, 503)
            except httpx.HTTPError:
                return False

        return wait_for(up, timeout, 0.05) and self.proc is not None and self.proc.poll() is None

    def log(self) -> str:
        return "\n".join(self.lines[-80:])

    def versions_logged(self) -> list[tuple[str, int, str, int]]:
        out = []
        for line in list(self.lines):
            m = VERSION_LINE.search(line)
            if m:
                out.append((m.group(1), int(m.group(2)), m.group(3), int(m.group(4))))
        return out

    def stop(self, timeout: float = 20.0) -> int | None:
        """SIGTERM and wait; SIGKILL if it does not exit in time. The exit code."""
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(5)
        self._join()
        return proc.returncode

    def kill9(self) -> None:
        proc = self.proc
        if proc is not None and proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
        self._join()

    def _join(self) -> None:
        if self._reader is not None:
            self._reader.join(timeout=5)
            self._reader = None
        if self.proc is not None and self.proc.stderr is not None:
            self.proc.stderr.close()

    def client(self, **kwargs: object) -> httpx.Client:
        return httpx.Client(base_url=self.base_url, timeout=10.0, **kwargs)  # type: ignore[arg-type]
