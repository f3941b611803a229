"""``himm bench archive``: latency and throughput of the map archive's REST API.

For each storage backend in turn (SQLite, then PostgreSQL: the database given, or a
throwaway server of the PostgreSQL binaries installed here, or skipped with the
reason), the benchmark seeds a fresh store with a synthetic 1000 x 1000-cell map
(10 cm cells: a 100 m x 100 m floor with walls, pillars, unknown rooms and CV noise)
in ``versions`` versions, starts ``python -m himm_services.archive.service`` on it on
a free loopback port (its zenoh session isolated on a loopback port of its own), and
measures with httpx, 1 and 8 concurrent clients (threads, one keep-alive connection
each):

* ``png_cold``: ``GET /maps/{id}/image.png?version=N``, each request a version not
  asked for before: storage read, tile decode, classification and PNG encoding (no
  rendered-file or version cache helps). Like a robot's successive maps, each version
  differs from the others by one new obstacle, so most of its tiles are already in the
  storage's tile cache: the decode is of the tiles that changed;
* ``png_cached``: the same picture again (the rendered bytes of an immutable version
  are kept in an LRU);
* ``region``: ``GET /maps/{id}/cells?version=1&x0=..`` for a random 100 x 100-cell
  window, JSON;
* ``not_modified``: the picture with ``If-None-Match`` of its ETag: 304.

Per scenario and client count: ``p50_ms``, ``p99_ms`` (of per-request latencies) and
``requests_per_s`` (requests over the wall time of the whole batch). Floors: the
1000 x 1000 PNG p99 <= 100 ms (cold, 1 and 8 clients; cached, 8 clients); the region
>= 500 requests/s with 8 clients. Client and server share the machine's cores.

The floors hold for every backend; one not measured meets none.

``static`` is the limit the first backend's figures are held against, in the same run: nginx (one
worker, as the archive is one process) serving the *same bytes* from files (the cached
PNG, and the region answers), loaded by ``wrk`` (1 and 8 connections, each one
keep-alive connection) exactly as the archive is, for ``png_cached`` and ``region`` (a
list of random windows, taken in turn, so after the first pass each is an answer asked
for again). Each server is loaded twice, in turn; each case's ``ratio`` is the
archive's best requests/s over nginx's best (``ratio_per_round``: both rounds'), and
``cpu_ratio`` nginx's CPU time per request over the archive's (each server's own
processes, from their CPU-time clocks: a figure the others' load moves less). Floors:
the ratio at 8 clients >= 0.10 for both (goal 0.25). Where nginx is not installed the
comparison is skipped, with the reason: a file server in Python would be no limit at
all (it is as slow as the archive's own HTTP stack); where ``wrk`` is not installed the
httpx clients load both, and the ratio says more of the client than of the servers
(``client_bound``: no floor is judged on it).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import httpx
import numpy as np

from himm.export.raster import MapRaster, states_of
from himm_services.tools import progress
from himm_services.tools.bench import machine
from himm_services.tools.bench.cpu import process_cpu_s
from himm_services.tools.up import free_port

MAP_ID = "bench-map"
ROBOT_ID = "bench"
SIZE = 1000
FLOORS = {
    "png_cold_1_p99_ms": 100.0,
    "png_cold_8_p99_ms": 100.0,
    "png_cached_8_p99_ms": 100.0,
    "region_8_requests_per_s": 500.0,
    "png_cached_8_vs_static": 0.10,
    "region_8_vs_static": 0.10,
}
#: Where the ratios to the static server should get (issue 18); not a floor.
GOALS = {"png_cached_8_vs_static": 0.25, "region_8_vs_static": 0.25}
#: Random region windows the region scenarios take in turn.
REGION_PATHS = 64
#: The storage backends measured, in this order (the first is held against the static server).
BACKENDS = ("sqlite", "postgresql")
#: Runs of each server per row of the static comparison (the best of each is compared).
ROUNDS = 2


def synthetic_raster(seed: int = 0, size: int = SIZE) -> MapRaster:
    """A size x size-cell floor: walls and pillars (CV 12..15), free space (CV 0..3), unknown rooms."""
    rng = np.random.default_rng(seed)
    cv = rng.integers(0, 4, (size, size)).astype(np.uint8)
    known = np.ones((size, size), dtype=bool)
    for k in range(0, size, 100):  # a wall every 10 m, with doors
        cv[k : k + 2, :] = 14
        cv[:, k : k + 2] = 13
        for d in range(50, size, 100):
            cv[k : k + 2, d : d + 8] = 1
            cv[d : d + 8, k : k + 2] = 1
    for _ in range(300):  # pillars
        x, y = rng.integers(5, size - 5, 2)
        cv[y - 2 : y + 2, x - 2 : x + 2] = 15
    for _ in range(12):  # rooms nobody has seen
        x, y = rng.integers(0, size - 90, 2)
        known[y : y + 80, x : x + 80] = False
    return MapRaster(states_of(cv, known), -size // 2, -size // 2, 0.1)


def seed_archive(data_dir: Path, versions: int, database_url: str | None = None) -> None:
    """Write ``versions`` versions of the synthetic map (each slightly different), into
    SQLite in ``data_dir`` or, with ``database_url``, into that database."""
    from himm_services.archive.backends import open_repository
    from himm_services.archive.settings import ArchiveSettings
    from himm_services.archive.storage import NewVersion

    settings = ArchiveSettings(data_dir=data_dir, database_url=database_url)
    repo = open_repository(settings)
    try:
        base = synthetic_raster()
        rng = np.random.default_rng(1)
        for v in range(1, versions + 1):
            state = base.state.copy()
            y, x = rng.integers(0, SIZE - 50, 2)
            state[y : y + 50, x : x + 50] = 1 + 15  # a new obstacle in each version
            repo.write_version(
                NewVersion(
                    MAP_ID, ROBOT_ID, "map", v, v, MapRaster(state, base.ix0, base.iy0, base.cell_size)
                )
            )
    finally:
        repo.close()


class _Server:
    def __init__(self, data_dir: Path, database_url: str | None = None) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {k: v for k, v in os.environ.items() if not k.startswith("HIMM_")}
        env.update(
            {
                "HIMM_DATA_DIR": str(data_dir),
                "HIMM_HTTP_HOST": "127.0.0.1",
                "HIMM_HTTP_PORT": str(self.port),
                "HIMM_ZENOH_MODE": "peer",
                "HIMM_ZENOH_LISTEN": f"tcp/127.0.0.1:{free_port()}",
                # the archive alone on loopback, no other session: nothing to secure
                "HIMM_ZENOH_INSECURE": "true",
                "HIMM_LOG_LEVEL": "WARNING",
                "HIMM_VERSION_INTERVAL_S": "3600",
            }
        )
        if database_url is not None:
            env["HIMM_DATABASE_URL"] = database_url
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "himm_services.archive.service"],
            env=env,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )

    def wait(self, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise RuntimeError(f"the archive exited with {self.proc.returncode}: {err[-2000:]}")
            try:
                if httpx.get(self.url + "/healthz", timeout=1.0).status_code in (200, 503):
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        raise RuntimeError("the archive did not start")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.proc.stderr is not None:
            self.proc.stderr.close()


def _measure(url: str, paths: list[list[str]], headers: dict[str, str], expect: int) -> dict[str, Any]:
    """One thread per list of paths; latency of every request and requests/s of the batch."""
    latencies: list[list[float]] = [[] for _ in paths]
    errors: list[str] = []
    start = threading.Barrier(len(paths) + 1)

    def client(i: int) -> None:
        with httpx.Client(base_url=url, headers=headers, timeout=30.0) as c:
            c.get("/healthz")  # open the connection
            start.wait()
            for path in paths[i]:
                t0 = time.perf_counter()
                r = c.get(path)
                r.read()
                latencies[i].append(time.perf_counter() - t0)
                if r.status_code != expect:
                    errors.append(f"{path}: {r.status_code}")

    threads = [threading.Thread(target=client, args=(i,)) for i in range(len(paths))]
    for t in threads:
        t.start()
    start.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    if errors:
        raise RuntimeError(f"unexpected answers: {errors[:5]}")
    flat = np.array([x for lat in latencies for x in lat]) * 1000.0
    return {
        "requests": int(flat.size),
        "p50_ms": round(float(np.percentile(flat, 50)), 2),
        "p99_ms": round(float(np.percentile(flat, 99)), 2),
        "requests_per_s": round(flat.size / wall, 1),
    }


def _split(paths: list[str], clients: int) -> list[list[str]]:
    return [paths[i::clients] for i in range(clients)]


class _Nginx:
    """nginx serving ``files`` (name -> bytes) from a folder of its own, one worker."""

    def __init__(self, root: Path, files: dict[str, bytes]) -> None:
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        www = root / "www"
        www.mkdir(parents=True)
        for name, body in files.items():
            (www / name).write_bytes(body)
        for folder in (root, www):  # nginx's worker runs as an unprivileged user
            folder.chmod(0o755)
        for path in www.iterdir():
            path.chmod(0o644)
        conf = root / "nginx.conf"
        conf.write_text(
            f"""daemon off;
worker_processes 1;
pid {root}/nginx.pid;
error_log {root}/error.log warn;
events {{ worker_connections 1024; }}
http {{
    access_log off;
    sendfile on;
    tcp_nopush on;
    keepalive_requests 1000000;
    client_body_temp_path {root}/body;
    proxy_temp_path {root}/proxy;
    fastcgi_temp_path {root}/fastcgi;
    uwsgi_temp_path {root}/uwsgi;
    scgi_temp_path {root}/scgi;
    types {{ image/png png; application/json json; }}
    server {{
        listen 127.0.0.1:{self.port};
        root {www};
        etag on;
    }}
}}
"""
        )
        nginx = shutil.which("nginx") or "/usr/sbin/nginx"
        self.proc = subprocess.Popen(
            [nginx, "-p", str(root), "-c", str(conf)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode(errors="replace") if self.proc.stderr else ""
                raise RuntimeError(f"nginx exited with {self.proc.returncode}: {err[-2000:]}")
            try:
                if httpx.get(self.url + "/" + next(iter(files)), timeout=1.0).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.05)
        self.stop()
        raise RuntimeError("nginx did not start")

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        if self.proc.stderr is not None:
            self.proc.stderr.close()


def _nginx_path() -> str | None:
    return shutil.which("nginx") or next(
        (p for p in ("/usr/sbin/nginx", "/usr/local/sbin/nginx") if os.access(p, os.X_OK)), None
    )


def _nginx_version(path: str) -> str:
    done = subprocess.run([path, "-v"], capture_output=True, text=True, check=False)
    return (done.stderr or done.stdout).strip().removeprefix("nginx version: ")


_WRK_SCRIPT = """
paths = {%s}
counter = 0
request = function()
  counter = counter %% #paths + 1
  return wrk.format("GET", paths[counter])
end
"""
_UNIT_MS = {"us": 1e-3, "ms": 1.0, "s": 1000.0, "m": 60000.0}


def _wrk_ms(text: str) -> float:
    match = re.fullmatch(r"([0-9.]+)(us|ms|s|m)", text)
    if match is None:
        raise RuntimeError(f"wrk printed a latency it cannot read: {text!r}")
    return float(match.group(1)) * _UNIT_MS[match.group(2)]


def _measure_wrk(url: str, paths: list[str], clients: int, seconds: int, root: Path) -> dict[str, Any]:
    """wrk with ``clients`` keep-alive connections (and as many threads, at most 2) for
    ``seconds``, taking ``paths`` in turn; the same figures as :func:`_measure`."""
    script = root / f"wrk-{abs(hash(tuple(paths)))}.lua"
    script.write_text(_WRK_SCRIPT % ", ".join(f'"{p}"' for p in paths))
    wrk = shutil.which("wrk") or "wrk"
    done = subprocess.run(
        [wrk, f"-t{min(clients, 2)}", f"-c{clients}", f"-d{seconds}s", "--latency", "-s", str(script), url],
        capture_output=True,
        text=True,
        check=False,
        timeout=seconds + 30,
    )
    out = done.stdout
    if done.returncode != 0 or "Requests/sec:" not in out:
        raise RuntimeError(f"wrk failed ({done.returncode}): {(done.stderr or out)[-1000:]}")
    if "Non-2xx or 3xx responses" in out or "Socket errors" in out:
        raise RuntimeError(f"wrk saw errors against {url}: {out[-1000:]}")
    requests = int(re.search(r"(\d+) requests in", out).group(1))  # type: ignore[union-attr]
    rate = float(re.search(r"Requests/sec:\s*([0-9.]+)", out).group(1))  # type: ignore[union-attr]
    pct = dict(re.findall(r"^\s+(50|99)(?:\.0+)?%\s+(\S+)$", out, re.M))
    return {
        "requests": requests,
        "p50_ms": round(_wrk_ms(pct["50"]), 3),
        "p99_ms": round(_wrk_ms(pct["99"]), 3),
        "requests_per_s": round(rate, 1),
    }


def _cpu_s(pid: int | None) -> float:
    """CPU time [s] a process and its children (nginx's worker) have used; 0 if unknown."""
    import psutil

    if pid is None:
        return 0.0
    try:
        pids = [pid, *(child.pid for child in psutil.Process(pid).children(recursive=True))]
        return sum(process_cpu_s(p) for p in pids)
    except psutil.Error:
        return 0.0


def _cpu_ratio(mine: dict[str, Any], theirs: dict[str, Any]) -> float | None:
    """nginx's CPU time per request over the archive's (None where either is unknown)."""
    a, b = mine.get("cpu_us_per_request"), theirs.get("cpu_us_per_request")
    return round(b / a, 4) if a and b else None


def _static_comparison(
    url: str,
    cases: dict[str, tuple[list[str], dict[str, bytes]]],
    seconds: int,
    requests: int,
    root: Path,
    archive_pid: int | None = None,
) -> dict[str, Any]:
    """Each case (archive paths, the same answers as files) at 1 and 8 clients against
    the archive and against nginx, in turn; ``ratio`` = archive / nginx requests/s. Each
    run also has ``cpu_us_per_request``: the server's own CPU time per request [us]
    (for the archive when ``archive_pid`` is given), a figure the others' load changes
    less than requests/s."""
    nginx = _nginx_path()
    if nginx is None:
        return {
            "skipped": "nginx is not installed (apt-get install nginx); a file server in Python is no "
            "fair limit: it is as slow as the archive's own HTTP stack"
        }
    use_wrk = shutil.which("wrk") is not None
    files = {name: body for _, answers in cases.values() for name, body in answers.items()}
    static = _Nginx(root / "nginx", files)
    out: dict[str, Any] = {
        # Without wrk the ratios say how fast httpx is, not the servers: no floor is judged on them.
        "client_bound": not use_wrk,
        "server": f"{_nginx_version(nginx)}, 1 worker, files from the page cache (sendfile)",
        "client": f"wrk, {seconds} s per row"
        if use_wrk
        else "httpx threads (wrk is not installed: "
        "the client, not nginx, is the limit, so the ratio is too high)",
    }
    try:
        for case, (paths, answers) in cases.items():
            static_paths = ["/" + name for name in answers]
            rows: dict[str, Any] = {}
            for clients in (1, 8):

                def load(
                    target: str, targets: list[str], pid: int | None, clients: int = clients
                ) -> dict[str, Any]:
                    cpu0 = _cpu_s(pid)
                    if use_wrk:
                        figures = _measure_wrk(target, targets, clients, seconds, root)
                    else:
                        n = max(clients, requests)
                        cycle = [targets[i % len(targets)] for i in range(n)]
                        figures = _measure(target, _split(cycle, clients), {}, 200)
                    if pid is not None:
                        cpu_us = (_cpu_s(pid) - cpu0) * 1e6 / max(1, figures["requests"])
                        figures["cpu_us_per_request"] = round(cpu_us, 1)
                    return figures

                # In turn, twice: a burst of the others' load hits one run, rarely both.
                mine, theirs = [], []
                for _ in range(ROUNDS):
                    mine.append(load(url, paths, archive_pid))
                    theirs.append(load(static.url, static_paths, static.proc.pid))
                best_mine = max(mine, key=lambda f: f["requests_per_s"])
                best_theirs = max(theirs, key=lambda f: f["requests_per_s"])
                rows[str(clients)] = {
                    "archive": best_mine,
                    "static": best_theirs,
                    "ratio": round(best_mine["requests_per_s"] / best_theirs["requests_per_s"], 4),
                    "cpu_ratio": _cpu_ratio(best_mine, best_theirs),
                    "ratio_per_round": [
                        round(a["requests_per_s"] / b["requests_per_s"], 4)
                        for a, b in zip(mine, theirs, strict=True)
                    ],
                }
            out[case] = rows
    finally:
        static.stop()
    return out


def run(
    requests: int = 400,
    cold: int = 40,
    data_dir: Path | None = None,
    seconds: int = 3,
    backends: tuple[str, ...] = BACKENDS,
    database_url: str | None = None,
) -> dict[str, Any]:
    """Measure and return the figures as a JSON-ready dict.

    Args:
        requests: requests per client count for the cached, region and 304 scenarios.
        cold: cold PNG requests per client count (so ``2 * cold`` versions are seeded).
        seconds: how long wrk loads each row of the static-server comparison [s].
        backends: the storage backends to measure, in turn (:data:`BACKENDS`); the
            static-server comparison is made against the first.
        database_url: an empty PostgreSQL database to use; None: a throwaway server of
            the PostgreSQL binaries installed here, or that backend skipped with the reason.
    """
    unknown = set(backends) - set(BACKENDS)
    if unknown or not backends:
        raise ValueError(f"backends: expected some of {', '.join(BACKENDS)}, got {', '.join(backends)}")
    results: dict[str, dict[str, Any]] = {}
    static: dict[str, Any] = {"skipped": "no backend was measured"}
    with progress.bar(5 * len(backends), "bench archive", unit="scenario") as bar:
        for i, backend in enumerate(backends):
            with _backend_database(backend, database_url) as url:
                if isinstance(url, _Skipped):
                    results[backend] = {"skipped": url.reason}
                    bar.update(5)
                    continue
                figures, compared = _measure_backend(
                    data_dir, url, requests, cold, seconds, compare=i == 0, done=bar.update
                )
                results[backend] = figures
                if i == 0:
                    static = compared
    return _result(results, static, requests, cold)


class _Skipped(NamedTuple):
    reason: str


@contextmanager
def _backend_database(backend: str, database_url: str | None) -> Iterator[str | None | _Skipped]:
    """The backend's database: None for SQLite (a file in the data directory), the URL of
    an empty PostgreSQL database (the one given, or on a throwaway server), or why not."""
    if backend == "sqlite":
        yield None
        return
    if database_url is not None:
        yield database_url
        return
    from himm_services.tools.postgres_server import PostgresServer, ServerError, find_binaries

    binaries = find_binaries()
    if binaries is None:
        yield _Skipped(
            "no PostgreSQL server: give --database-url postgresql://... (an empty database) or install "
            "the PostgreSQL binaries (apt-get install postgresql) for a throwaway one"
        )
        return
    server = PostgresServer(binaries, free_port())
    try:
        try:
            server.start()
        except (ServerError, KeyError) as exc:
            yield _Skipped(f"the throwaway PostgreSQL server did not start: {exc}")
            return
        yield server.new_database()
    finally:
        server.stop()


def _measure_backend(
    data_dir: Path | None,
    database_url: str | None,
    requests: int,
    cold: int,
    seconds: int,
    compare: bool,
    done: Callable[[int], object],
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Seed the backend, start an archive on it and measure: (figures, static comparison)."""
    with tempfile.TemporaryDirectory(prefix="himm-bench-archive-") as tmp:
        root = data_dir or Path(tmp)
        t0 = time.perf_counter()
        seed_archive(root, 2 * cold + 1, database_url)
        seed_s = time.perf_counter() - t0
        server = _Server(root, database_url)
        try:
            server.wait()
            figures, static = _run(server.url, requests, cold, done, seconds, server.proc.pid, compare)
        finally:
            server.stop()
    figures["seed_s"] = round(seed_s, 2)
    return figures, static


def _result(
    results: dict[str, dict[str, Any]], static: dict[str, Any], requests: int, cold: int
) -> dict[str, Any]:
    """The JSON of the run: each backend's figures, the comparison, the floors judged."""
    first = next(iter(results))
    measured: dict[str, dict[str, float | None]] = {}
    for backend, figures in results.items():
        measured[backend] = {
            key: _scenario_figure(figures, key) for key in FLOORS if not key.endswith("_vs_static")
        }
    measured[first]["png_cached_8_vs_static"] = _judged(static, "png_cached")
    measured[first]["region_8_vs_static"] = _judged(static, "region")
    # A figure not measured (no nginx, no wrk to load it, no PostgreSQL) meets no floor.
    meets = all(
        (v := values[k]) is not None and (v <= FLOORS[k] if k.endswith("_ms") else v >= FLOORS[k])
        for values in measured.values()
        for k in values
    )
    png_bytes = next((f["png_bytes"] for f in results.values() if "png_bytes" in f), None)
    return {
        "benchmark": "archive",
        "workload": {
            "map_cells": [SIZE, SIZE],
            "png_bytes": png_bytes,
            "region_cells": [100, 100],
            "cold_requests": cold,
            "requests": requests,
        },
        "backends": results,
        "static": {"backend": first, **static},
        "measured": measured,
        "floors": FLOORS,
        "goals": GOALS,
        "meets_floors": meets,
        "machine": machine(
            note="clients and servers share the machine's cores",
            load_average_1m=round(os.getloadavg()[0], 2),
        ),
    }


def _scenario_figure(figures: dict[str, Any], key: str) -> float | None:
    """The figure a floor key names (``png_cold_8_p99_ms``: png_cold, 8 clients, p99_ms)."""
    if "skipped" in figures:
        return None
    match = re.fullmatch(r"(\w+?)_(1|8)_(p99_ms|requests_per_s)", key)
    if match is None:
        raise KeyError(key)
    value: float = figures[match[1]][match[2]][match[3]]
    return value


def _run(
    url: str,
    requests: int,
    cold: int,
    done: Callable[[int], object] = lambda n: None,
    seconds: int = 3,
    pid: int | None = None,
    compare: bool = True,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The four scenarios against the archive at ``url`` (process ``pid``), then (if
    ``compare``) the static-server comparison; ``done(1)`` after each. Returns the
    scenarios' figures and the comparison."""
    rng = np.random.default_rng(2)
    base = f"/maps/{MAP_ID}"
    figures: dict[str, Any] = {}
    # cold: versions 2 .. 2 * cold + 1, each once; 1 client first, then 8
    cold_paths = [f"{base}/image.png?version={v}" for v in range(2, 2 * cold + 2)]
    figures["png_cold"] = {
        "1": _measure(url, [cold_paths[:cold]], {}, 200),
        "8": _measure(url, _split(cold_paths[cold:], 8), {}, 200),
    }
    done(1)
    cached = f"{base}/image.png?version=1"
    with httpx.Client(base_url=url) as c:
        first = c.get(cached)
        etag = first.headers["etag"]
        png_bytes = len(first.content)
    figures["png_cached"] = {
        n: _measure(url, _split([cached] * requests, int(n)), {}, 200) for n in ("1", "8")
    }
    done(1)

    def region() -> str:
        x0, y0 = (rng.integers(0, SIZE - 100, 2) - SIZE // 2) * 0.1
        return f"{base}/cells?version=1&x0={x0:.2f}&y0={y0:.2f}&x1={x0 + 9.99:.2f}&y1={y0 + 9.99:.2f}"

    figures["region"] = {
        n: _measure(url, _split([region() for _ in range(requests)], int(n)), {}, 200) for n in ("1", "8")
    }
    done(1)
    figures["not_modified"] = {
        n: _measure(url, _split([cached] * requests, int(n)), {"If-None-Match": etag}, 304)
        for n in ("1", "8")
    }
    done(1)
    figures["png_bytes"] = png_bytes
    if not compare:
        done(1)
        return figures, {}
    # The static server gets the very bytes the archive answers: the picture, and each
    # region window's JSON, fetched once here.
    region_paths = [region() for _ in range(REGION_PATHS)]
    with httpx.Client(base_url=url) as c:
        png = c.get(cached).content
        regions = {f"region-{i}.json": c.get(path).content for i, path in enumerate(region_paths)}
    # not under the data directory: nginx's worker, an unprivileged user, must reach the files
    with tempfile.TemporaryDirectory(prefix="himm-bench-static-") as static_root:
        Path(static_root).chmod(0o755)
        static = _static_comparison(
            url,
            {"png_cached": ([cached], {"map.png": png}), "region": (region_paths, regions)},
            seconds,
            requests,
            Path(static_root),
            pid,
        )
    done(1)
    return figures, static


def _judged(static: dict[str, Any], case: str) -> float | None:
    """The 8-client ratio of ``case`` if it says something of the servers, else None."""
    if case not in static or static.get("client_bound", True):
        return None
    ratio: float = static[case]["8"]["ratio"]
    return ratio


_SCENARIOS = {
    "png_cold": "1000 x 1000 PNG, a version not asked for before",
    "png_cached": "1000 x 1000 PNG, rendered before",
    "region": "100 x 100-cell region (JSON)",
    "not_modified": "304 revalidation (If-None-Match)",
}


_BACKEND_NAMES = {"sqlite": "SQLite", "postgresql": "PostgreSQL"}


def readme_section(result: dict[str, Any]) -> str:
    """The README's archive-benchmark table for a result of :func:`run`: each backend's
    p50, p99 and requests/s side by side, then the comparison with a static server."""
    from himm_services.tools.readme import markdown_table

    floors = result["floors"]
    floor_of = {
        ("png_cold", "1"): f"p99 <= {floors['png_cold_1_p99_ms']:.0f} ms",
        ("png_cold", "8"): f"p99 <= {floors['png_cold_8_p99_ms']:.0f} ms",
        ("png_cached", "8"): f"p99 <= {floors['png_cached_8_p99_ms']:.0f} ms",
        ("region", "8"): f">= {floors['region_8_requests_per_s']:.0f} requests/s",
    }
    measured = {b: f for b, f in result["backends"].items() if "skipped" not in f}
    header = ["request", "clients"]
    for backend in measured:
        name = _BACKEND_NAMES.get(backend, backend)
        header += [f"{name} p50 [ms]", f"{name} p99 [ms]", f"{name} requests/s"]
    rows = []
    for scenario, text in _SCENARIOS.items():
        for clients in ("1", "8"):
            row: list[object] = [text, clients]
            for figures in measured.values():
                f = figures[scenario][clients]
                row += [f["p50_ms"], f["p99_ms"], f"{f['requests_per_s']:.0f}"]
            rows.append([*row, floor_of.get((scenario, clients), "")])
    w = result["workload"]
    m = result["machine"]
    seeds = ", ".join(f"{_BACKEND_NAMES.get(b, b)} {f['seed_s']} s" for b, f in measured.items())
    skipped = "".join(
        f" {_BACKEND_NAMES.get(b, b)}: skipped ({f['skipped']})."
        for b, f in result["backends"].items()
        if "skipped" in f
    )
    return (
        markdown_table([*header, "floor"], rows)
        + f"\nA {w['map_cells'][0]} x {w['map_cells'][1]}-cell map in {2 * w['cold_requests'] + 1} versions "
        f"(written in {seeds}) behind uvicorn, each backend in turn, httpx clients (threads, keep-alive) on "
        f"the same {m['cpus']} CPUs (load average {m.get('load_average_1m', '?')}); the PostgreSQL server is "
        f"a throwaway one on this machine unless --database-url names one; {w['cold_requests']} first "
        f"renders and {w['requests']} other requests per row.{skipped}\n\n"
        + _static_section(result)
        + f"\nFloors met: {result['meets_floors']}.\n"
    )


def _static_section(result: dict[str, Any]) -> str:
    """The table of the archive against the static file server, or why there is none."""
    from himm_services.tools.readme import markdown_table

    static = result["static"]
    if "skipped" in static:
        return f"Against a static file server: skipped ({static['skipped']}).\n"
    floors, goals = result["floors"], result["goals"]
    rows = []
    for case, text in (("png_cached", _SCENARIOS["png_cached"]), ("region", _SCENARIOS["region"])):
        for clients in ("1", "8"):
            row = static[case][clients]
            key = f"{case}_{clients}_vs_static"
            cpu = (row["archive"].get("cpu_us_per_request"), row["static"].get("cpu_us_per_request"))
            rows.append(
                [
                    text,
                    clients,
                    f"{row['archive']['requests_per_s']:.0f}",
                    f"{row['static']['requests_per_s']:.0f}",
                    f"{row['ratio']:.1%}",
                    f"{cpu[0]:.0f} / {cpu[1]:.0f}" if None not in cpu else "",
                    f">= {floors[key]:.0%} (goal {goals[key]:.0%})" if key in floors else "",
                ]
            )
    header = [
        "same bytes as",
        "clients",
        "archive [requests/s]",
        "static [requests/s]",
        "archive / static",
        "CPU per request, archive / static [us]",
    ]
    return (
        markdown_table([*header, "floor"], rows)
        + f"\nThe static server: {static['server']}; the client: {static['client']}, the archive (on "
        f"{_BACKEND_NAMES.get(static['backend'], static['backend'])}) and the static server loaded in "
        "turn in the same run.\n"
    )
