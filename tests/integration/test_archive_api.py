"""The archive's REST API in-process (no zenoh): a real repository (SQLite; PostgreSQL too where the
tests get the `archive` fixture) and replica registry.

* schemathesis against the app's OpenAPI: malformed and hostile parameters of every
  endpoint are answered 4xx, never 5xx, and every response matches the spec;
* ROS map_server files read back with an independent reader (Pillow + PyYAML);
* auth, errors, ETag/304, size limits, through a real uvicorn on a free port.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import msgpack
import numpy as np
import pytest
import schemathesis
import uvicorn
import yaml
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis.errors import Unsatisfiable
from PIL import Image
from schemathesis import GenerationMode
from schemathesis.checks import positive_data_acceptance

from conftest import free_port
from himm.export.raster import UNKNOWN_RGB, raster_of
from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import snapshot_of
from himm.wire.messages import Goal
from himm_services.archive.api import create_app
from himm_services.archive.replicas import ArchiveCore, ReplicaRegistry
from himm_services.archive.settings import ArchiveSettings
from himm_services.archive.storage import NewVersion, SQLiteRepository
from himm_services.runtime.bus import Counters

TOKEN = "api-test-token-0123"


def seeded_grid(seed: int = 0) -> HistogramGrid:
    """A 90 x 60-cell map reaching into negative coordinates, with unknown holes."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.arange(-30, 60), np.arange(-20, 40))
    cells = np.stack([xs.ravel(), ys.ravel()], axis=1)
    keep = rng.random(len(cells)) < 0.8
    grid = HistogramGrid()
    grid.apply_delta(cells[keep], rng.integers(0, 16, int(keep.sum())))
    return grid


class Archive:
    def __init__(self, root: Path, repo=None, **settings_overrides: object) -> None:
        self.repo = repo if repo is not None else SQLiteRepository(root / "archive.sqlite3")
        self.registry = ReplicaRegistry()
        self.counters = Counters()
        self.grid = seeded_grid()
        self.repo.write_version(NewVersion("m1", "r1", "map", 7, 70, raster_of(self.grid.dense())))
        self.grid2 = seeded_grid(1)
        self.repo.write_version(NewVersion("m1", "r1", "map", 9, 90, raster_of(self.grid2.dense())))
        # a live replica of robot r2
        core = ArchiveCore(self.registry, self.repo, self.counters)
        core.on_liveliness("himm/r2/alive/mapper", True, 0.0)
        [(robot, query)] = core.due_queries(0.0)
        core.on_snapshot(robot, query, snapshot_of(self.grid, "r2", "live2", 3, 1), 0.0)
        self.goals: list[Goal] = []
        self.settings = ArchiveSettings(data_dir=root, api_token=TOKEN, **settings_overrides)
        self.app = create_app(
            self.repo,
            self.registry,
            self.settings,
            goals=self.goals.append,
            bus_health=lambda: {"connected": True},
            counters=self.counters,
        )

    def close(self) -> None:
        self.repo.close()


@pytest.fixture
def archive(tmp_path: Path, make_repo) -> Iterator[Archive]:
    """The API on each backend (SQLite, and a real PostgreSQL server)."""
    a = Archive(tmp_path, make_repo())
    yield a
    a.close()


def serve(app) -> tuple[uvicorn.Server, threading.Thread, str]:
    port = free_port()
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", access_log=False)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.01)
    assert server.started
    return server, thread, f"http://127.0.0.1:{port}"


@pytest.fixture
def http(archive: Archive) -> Iterator[httpx.Client]:
    server, thread, url = serve(archive.app)
    with httpx.Client(base_url=url, timeout=10) as client:
        yield client
    server.should_exit = True
    thread.join(10)


# ---------------------------------------------------------------------- schemathesis


def fuzz(operation, mode: GenerationMode, examples: int, call, path: dict | None = None) -> list[str]:
    """Run ``call(case)`` on generated cases of one operation; the failures, described."""
    failures: list[str] = []

    @given(case=operation.as_strategy(generation_mode=mode, path_parameters=path))
    @settings(
        max_examples=examples,
        deadline=None,
        suppress_health_check=list(HealthCheck),
        database=None,
        derandomize=True,
        phases=[Phase.explicit, Phase.generate],
    )
    def run(case) -> None:
        try:
            call(case)
        except (KeyboardInterrupt, SystemExit):
            raise
        except BaseException as exc:  # noqa: BLE001 - collected and reported below
            failures.append(
                f"{operation.label} [{mode.value}] {case.path_parameters} {case.query}: {str(exc)[:400]}"
            )

    try:
        run()
    except Unsatisfiable:  # no parameters to break: nothing negative to send
        pass
    return failures


def test_every_endpoint_answers_bad_input_with_4xx_and_matches_its_spec(tmp_path: Path) -> None:
    a = Archive(tmp_path)
    try:
        schema = schemathesis.openapi.from_asgi("/openapi.json", a.app)
        operations = [result.ok() for result in schema.get_all_operations()]
        assert len(operations) >= 17
        # An open event stream never ends by itself: tests/integration/test_console_api.py has its own.
        operations = [op for op in operations if not op.path.endswith("/stream")]
        auth = {"Authorization": f"Bearer {TOKEN}"}
        failures: list[str] = []
        for operation in operations:
            failures += fuzz(operation, GenerationMode.POSITIVE, 25, lambda case: case.call_and_validate())
            failures += fuzz(operation, GenerationMode.NEGATIVE, 25, lambda case: case.call_and_validate())
            # the query parameters of existing maps and robots (random ids are mostly 404s)
            existing = {
                k: v for k, v in {"map_id": "m1", "robot_id": "r2"}.items() if f"{{{k}}}" in operation.path
            }
            # The cell region's bounds must be ordered and its size bounded, and a picture's
            # scale times the map's size is bounded (HIMM_MAX_IMAGE_PX): constraints across
            # parameters (and the data) that OpenAPI cannot state, so valid-looking regions
            # and scales may get 413/422.
            crossed = operation.path.endswith(("/cells", "/image.png"))
            excluded = [positive_data_acceptance] if crossed else []

            def validate(case, excluded=excluded) -> None:
                case.call_and_validate(excluded_checks=excluded)

            if existing:
                for mode in GenerationMode:
                    failures += fuzz(operation, mode, 25, validate, existing)

            def with_token(case) -> None:
                response = case.call(headers=auth)
                assert response.status_code < 500, response.text

            failures += fuzz(operation, GenerationMode.NEGATIVE, 5, with_token)
        assert not failures, "\n".join(failures[:20])
    finally:
        a.close()


# ---------------------------------------------------------------------- ROS files


def load_like_map_server(yaml_text: str, pgm: bytes) -> tuple[dict, np.ndarray]:
    """An independent reader: PyYAML + Pillow, nav2's trinary rule; OccupancyGrid data, row 0 = lowest y."""
    meta = yaml.safe_load(yaml_text)
    image = Image.open(io.BytesIO(pgm))
    assert image.mode == "L"
    pixels = np.asarray(image, dtype=np.float64)
    occ = pixels / 255.0 if meta["negate"] else 1.0 - pixels / 255.0
    data = np.full(pixels.shape, -1, dtype=np.int8)
    data[occ > meta["occupied_thresh"]] = 100
    data[occ < meta["free_thresh"]] = 0
    return meta, data[::-1]  # map_server: image row y is grid row height - y - 1


def test_ros_yaml_and_pgm_load_back_as_the_grid(archive: Archive, http: httpx.Client) -> None:
    for version, grid in ((1, archive.grid), (2, archive.grid2)):
        y = http.get(f"/maps/m1/map.yaml?version={version}")
        p = http.get(f"/maps/m1/map.pgm?version={version}")
        assert y.status_code == p.status_code == 200
        meta, data = load_like_map_server(y.text, p.content)
        assert meta["image"] == f"m1_v{version}.pgm" and meta["mode"] == "trinary"
        assert f'filename="m1_v{version}.pgm"' in p.headers["content-disposition"]
        box = grid.bounds()
        assert data.shape == (box.height, box.width)
        assert meta["resolution"] == pytest.approx(0.1)
        assert meta["origin"] == pytest.approx([box.ix0 * 0.1, box.iy0 * 0.1, 0.0])
        cv = grid.region(*box)
        known = grid.known_region(*box)
        expected = np.where(~known, -1, np.where(cv >= 12, 100, 0))
        assert np.array_equal(data, expected)
        # the cell at a known map point is where the origin and resolution say
        ix, iy = 5, -3
        col = int(np.floor((ix * 0.1 + 0.05 - meta["origin"][0]) / meta["resolution"]))
        row = int(np.floor((iy * 0.1 + 0.05 - meta["origin"][1]) / meta["resolution"]))
        assert data[row, col] == (-1 if not grid.is_known(ix, iy) else 100 if grid.cv(ix, iy) >= 12 else 0)


def test_png_pictures_are_north_up_with_the_permanent_classes(archive: Archive, http: httpx.Client) -> None:
    r = http.get("/maps/m1/image.png?version=1&threshold=12&scale=1")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    image = np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))
    box = archive.grid.bounds()
    assert image.shape == (box.height, box.width, 3)
    cv = archive.grid.region(*box)[::-1]
    known = archive.grid.known_region(*box)[::-1]
    assert np.array_equal(image[known][:, 0], np.where(cv[known] >= 12, 0, 255))
    assert (image[~known] == UNKNOWN_RGB).all()
    shades = Image.open(io.BytesIO(http.get("/maps/m1/image.png?version=1&style=cv&scale=1").content))
    assert shades.mode == "P" and shades.size == (box.width, box.height)


# ---------------------------------------------------------------------- cells


def test_cells_come_as_json_or_msgpack(archive: Archive, http: httpx.Client) -> None:
    grid = archive.grid2
    r = http.get("/maps/m1/cells", params={"x0": -1.0, "y0": -0.5, "x1": 0.5, "y1": 0.5})
    assert r.status_code == 200
    doc = r.json()
    assert (doc["ix0"], doc["iy0"], doc["width"], doc["height"], doc["version"]) == (-10, -5, 15, 10, 2)
    expected = np.where(grid.known_region(-10, -5, 5, 5), grid.region(-10, -5, 5, 5).astype(int), -1)
    assert doc["values"] == expected.tolist()
    m = http.get("/maps/m1/cells?x0=-1&y0=-0.5&x1=0.5&y1=0.5", headers={"Accept": "application/msgpack"})
    assert m.headers["content-type"] == "application/msgpack"
    packed = msgpack.unpackb(m.content)
    cv = np.frombuffer(packed["cv"], dtype=np.uint8).reshape(10, 15)
    known = np.frombuffer(packed["known"], dtype=np.uint8).reshape(10, 15).astype(bool)
    assert np.array_equal(cv, grid.region(-10, -5, 5, 5)) and np.array_equal(
        known, grid.known_region(-10, -5, 5, 5)
    )


def test_live_map_is_served_in_the_same_formats(archive: Archive, http: httpx.Client) -> None:
    info = http.get("/robots/r2/map/live").json()
    assert info["state"] == "synced" and info["map_id"] == "r2.live2" and info["mapper_map_id"] == "live2"
    assert info["seq"] == 3
    for suffix in ("image.png", "map.yaml", "map.pgm", "cells?x0=0&y0=0&x1=1&y1=1"):
        r = http.get(f"/robots/r2/map/live/{suffix}")
        assert r.status_code == 200, (suffix, r.text)
        assert r.headers["cache-control"] == "no-cache"
        assert (
            http.get(
                f"/robots/r2/map/live/{suffix}", headers={"If-None-Match": r.headers["etag"]}
            ).status_code
            == 304
        )
    assert http.get("/robots/r9/map/live").status_code == 404
    robots = {r["robot_id"]: r for r in http.get("/robots").json()["robots"]}
    assert robots["r2"]["online"] and not robots["r1"]["online"] and robots["r2"]["live"]["state"] == "synced"


# ---------------------------------------------------------------------- caching


def test_versions_are_immutable_and_revalidate_with_304(http: httpx.Client) -> None:
    pinned = http.get("/maps/m1/image.png?version=1")
    assert pinned.headers["cache-control"] == "public, max-age=31536000, immutable"
    etag = pinned.headers["etag"]
    again = http.get("/maps/m1/image.png?version=1", headers={"If-None-Match": etag})
    assert again.status_code == 304 and again.content == b"" and again.headers["etag"] == etag
    assert (
        http.get("/maps/m1/image.png?version=1", headers={"If-None-Match": f'W/{etag}, "x"'}).status_code
        == 304
    )
    other = http.get("/maps/m1/image.png?version=1&threshold=5")
    assert other.headers["etag"] != etag  # another representation
    current = http.get("/maps/m1/image.png")
    assert current.headers["cache-control"] == "no-cache"
    assert current.headers["etag"] == http.get("/maps/m1/image.png?version=2").headers["etag"]
    versions = http.get("/maps/m1/versions").json()["versions"]
    assert [v["version"] for v in versions] == [1, 2] and [v["seq"] for v in versions] == [7, 9]


# ---------------------------------------------------------------------- errors and auth


def test_errors_are_json_with_a_reason(http: httpx.Client) -> None:
    cases = {
        "/maps/nope": 404,
        "/maps/m1/image.png?version=99": 404,
        "/maps/..%2F..%2Fetc": 404,
        "/maps/a%20b": 422,
        "/maps/" + "x" * 65: 422,
        "/maps/m1/cells?x0=nan": 422,
        "/maps/m1/cells?x0=inf": 422,
        "/maps/m1/cells?x0=1&x1=0": 422,
        "/maps/m1/cells?x0=-1e300&x1=1e300": 422,
        "/maps/m1/cells?x1=1.7e308": 422,
        "/robots/r2/map/live/cells?y0=-1.7e308": 422,
        "/maps/m1/cells?x0=-9e8&x1=9e8": 413,
        "/maps/m1/image.png?threshold=-1": 422,
        "/maps/m1/image.png?style=rainbow": 422,
        "/maps/m1/image.png?version=-3": 422,
        "/maps/m1/image.png?version=99999999999999999999999": 422,
        "/maps?limit=0": 422,
        "/maps?since=yesterday": 422,
        "/maps?offset=true&offset=0": 422,  # one value per parameter, not the last of several
        "/maps/m1/image.png?version=1&version=2": 422,
        "/robots/%2e%2e": 422,  # (a plain ".." the client resolves: "/robots/.." is "/", the console)
        "/no/such/endpoint": 404,
    }
    for url, status in cases.items():
        r = http.get(url)
        assert r.status_code == status, (url, r.status_code, r.text)
        body = r.json()
        assert body["error"]["status"] == status and body["error"]["reason"], url
    assert "x0" in http.get("/maps/m1/cells?x0=nan").json()["error"]["reason"]
    assert "'offset' is given more than once" in http.get("/maps?offset=1&offset=2").json()["error"]["reason"]
    assert "HIMM_MAX_REGION_CELLS" in http.get("/maps/m1/cells?x0=-9e8&x1=9e8").json()["error"]["reason"]


def test_pictures_over_the_limit_are_413_naming_it(tmp_path: Path) -> None:
    a = Archive(tmp_path, max_image_cells=50, max_region_cells=100)
    server, thread, url = serve(a.app)
    try:
        with httpx.Client(base_url=url) as c:
            for path in ("/maps/m1/image.png", "/maps/m1/map.pgm", "/robots/r2/map/live/image.png"):
                r = c.get(path)
                assert r.status_code == 413 and "50 x 50" in r.json()["error"]["reason"], path
            r = c.get("/maps/m1/cells?x0=0&y0=0&x1=2&y1=2")
            assert r.status_code == 413 and "100 cells" in r.json()["error"]["reason"]
    finally:
        server.should_exit = True
        thread.join(10)
        a.close()


def _requests_counted(http: httpx.Client, route: str, status: int) -> float:
    line = f'http_requests_total{{method="GET",route="{route}",status="{status}"}} '
    found = [x for x in http.get("/metrics").text.splitlines() if x.startswith(line)]
    return float(found[0].split()[-1]) if found else 0.0


def test_immutable_answers_asked_again_come_from_memory_alike(archive: Archive, http: httpx.Client) -> None:
    """A version-addressed answer asked for again is the kept copy: the same status,
    headers (security headers too) and bytes, its 304, and counted in /metrics; an
    answer of the current version (no-cache) is never kept."""
    kept = archive.app.state.kept_answers
    cells = "/maps/m1/cells?version=1&x0=0&y0=0&x1=1&y1=1"
    msgpack = {"Accept": "application/msgpack"}
    for path, headers in (("/maps/m1/image.png?version=1", {}), (cells, {}), (cells, msgpack)):
        first = http.get(path, headers=headers)
        assert first.status_code == 200 and first.headers["cache-control"].endswith("immutable")
        n = len(kept)
        again = http.get(path, headers=headers)
        assert len(kept) == n >= 1
        assert again.status_code == 200 and again.content == first.content
        assert {k: v for k, v in again.headers.items() if k != "date"} == {
            k: v for k, v in first.headers.items() if k != "date"
        }
        etag = first.headers["etag"]
        unchanged = http.get(path, headers={**headers, "If-None-Match": f'"x", {etag}'})
        assert unchanged.status_code == 304 and unchanged.content == b""
        assert unchanged.headers["etag"] == etag and unchanged.headers["x-content-type-options"] == "nosniff"
        assert "content-type" not in unchanged.headers
    assert http.get(cells).headers["content-type"] == "application/json"
    assert http.get(cells, headers=msgpack).headers["content-type"] == "application/msgpack"
    n = len(kept)
    assert http.get("/maps/m1/image.png").headers["cache-control"] == "no-cache"
    assert http.get("/maps/m1/image.png").status_code == 200 and len(kept) == n
    route = "/maps/{map_id}/image.png"
    assert _requests_counted(http, route, 200) == 4 and _requests_counted(http, route, 304) == 1
    # a query the app refuses is never kept, however often it is asked
    for _ in range(2):
        assert http.get("/maps/m1/image.png?version=1&version=2").status_code == 422


def test_writes_need_the_bearer_token(archive: Archive, http: httpx.Client) -> None:
    goal = {"x_m": 1.5, "y_m": -2.0, "tolerance_m": 0.2}
    for headers in ({}, {"Authorization": "Bearer wrong-token-xyz"}, {"Authorization": f"Basic {TOKEN}"}):
        assert http.post("/robots/r1/goal", json=goal, headers=headers).status_code == 401
        assert http.delete("/maps/m1", headers=headers).status_code == 401
    auth = {"Authorization": f"Bearer {TOKEN}"}
    r = http.post("/robots/r1/goal", json=goal, headers=auth)
    assert r.status_code == 202 and r.json()["published"]
    assert archive.goals[0].x_m == 1.5 and archive.goals[0].robot_id == "r1"
    assert http.post("/robots/r1/goal", json={"x_m": "nan", "y_m": 0}, headers=auth).status_code == 422
    assert http.post("/robots/zz/goal", json=goal, headers=auth).status_code == 404
    # r2 has a live map: a goal 5 km off it is no goal a robot on it could mean
    far = http.post("/robots/r2/goal", json={"x_m": 5000.0, "y_m": 0.0}, headers=auth)
    assert far.status_code == 422 and "x_m" in far.json()["error"]["reason"], far.text
    assert http.post("/robots/r2/goal", json={"x_m": 1.0, "y_m": 0.0}, headers=auth).status_code == 202
    assert len(archive.goals) == 2
    assert http.get("/maps/m1/image.png?version=1").status_code == 200  # fills the caches
    assert http.delete("/maps/m1", headers=auth).status_code == 204
    assert http.get("/maps/m1").status_code == 404
    assert http.get("/maps/m1/image.png?version=1").status_code == 404
    assert http.delete("/maps/m1", headers=auth).status_code == 404


def test_without_a_token_writes_are_disabled_and_reads_can_be_closed(tmp_path: Path) -> None:
    a = Archive(tmp_path / "a")
    closed = create_app(
        a.repo, a.registry, ArchiveSettings(data_dir=tmp_path, api_token=None), counters=Counters()
    )
    server, thread, url = serve(closed)
    try:
        with httpx.Client(base_url=url) as c:
            r = c.delete("/maps/m1", headers={"Authorization": "Bearer anything-at-all"})
            assert r.status_code == 403 and "HIMM_API_TOKEN" in r.json()["error"]["reason"]
    finally:
        server.should_exit = True
        thread.join(10)
    private = create_app(
        a.repo,
        a.registry,
        ArchiveSettings(data_dir=tmp_path, api_token=TOKEN, reads_require_token=True),
        counters=Counters(),
    )
    server, thread, url = serve(private)
    try:
        with httpx.Client(base_url=url) as c:
            assert c.get("/maps").status_code == 401
            assert c.get("/maps", headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
            # no answer is kept (each read must pass the token check)
            picture = "/maps/m1/image.png?version=1"
            for _ in range(2):
                assert c.get(picture, headers={"Authorization": f"Bearer {TOKEN}"}).status_code == 200
            assert c.get(picture).status_code == 401 and len(private.state.kept_answers) == 0
            assert c.get("/healthz").status_code == 503  # open without a token; no bus here
    finally:
        server.should_exit = True
        thread.join(10)
        a.close()


def test_health_and_metrics(archive: Archive, http: httpx.Client) -> None:
    health = http.get("/healthz")
    assert health.status_code == 200 and health.json()["storage"]["writable"]
    http.get("/maps/m1")
    text = http.get("/metrics").text
    assert 'http_requests_total{method="GET",route="/maps/{map_id}",status="200"}' in text
    for name in (
        "himm_archive_versions_written_total",
        "himm_archive_gaps_total",
        "himm_archive_resyncs_total",
        "himm_archive_malformed_messages_total",
        "himm_archive_deltas_applied_total",
        "himm_archive_tile_cache_misses_total",
    ):
        assert name in text
    assert "http_request_duration_seconds_bucket" in text


# ("." is left out: the client removes the dot segment, and "/maps/." becomes a list request.)
HOSTILE_IDS = [
    "..",
    "%2e%2e",
    "%2F",
    "a%00b",
    "x" * 65,
    "x" * 1000,
    "%C3%A9",
    "a..b",
    ".a",
    "a.",
    "%20",
    "*",
]
HOSTILE_VALUES = [
    "",
    "-1",
    "0",
    "nan",
    "inf",
    "-inf",
    "1e309",
    "1e400",
    "9" * 400,
    "0x10",
    "true",
    "%00",
    "1,2",
    "-0",
    "9223372036854775808",
    "1.7e308",
    "-1.7e308",
]
ID_PATHS = [
    "/maps/{id}",
    "/maps/{id}/versions",
    "/maps/{id}/image.png",
    "/maps/{id}/map.yaml",
    "/maps/{id}/map.pgm",
    "/maps/{id}/cells",
    "/robots/{id}",
    "/robots/{id}/map/live",
    "/robots/{id}/map/live/image.png",
    "/robots/{id}/map/live/map.pgm",
    "/robots/{id}/map/live/map.yaml",
    "/robots/{id}/map/live/cells",
]


def test_hostile_ids_and_parameters_never_get_a_5xx(http: httpx.Client) -> None:
    bad = []
    for path in ID_PATHS:
        for hostile in HOSTILE_IDS:
            r = http.get(path.replace("{id}", hostile))
            if r.url.path == "/":  # the client resolved "/maps/.." to "/": a request for the console
                continue
            if not 400 <= r.status_code < 500:
                bad.append((path, hostile, r.status_code))
        real = path.replace("{id}", "m1" if path.startswith("/maps") else "r2")
        for name in ("version", "threshold", "style", "x0", "y1"):
            for value in HOSTILE_VALUES:
                r = http.get(f"{real}?{name}={value}", headers={"If-None-Match": '"' + "x" * 4000})
                if r.status_code >= 500:
                    bad.append((real, name, value, r.status_code))
    for name in ("limit", "offset", "since", "until", "robot_id"):
        for value in [*HOSTILE_VALUES, "2026-13-01T00:00:00Z", "0001-01-01T00:00:00+23:59"]:
            r = http.get(f"/maps?{name}={value}")
            if r.status_code >= 500:
                bad.append(("/maps", name, value, r.status_code))
    auth = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
    for body in [
        b"",
        b"{",
        b"null",
        b"[]",
        b'{"x_m": 1e400, "y_m": 0}',
        b'{"x_m": NaN, "y_m": 0}',
        b'{"x_m": 1, "y_m": 1, "frame_id": "\\u0000"}',
        b'{"x_m": 1, "y_m": 1, "tolerance_m": 0}',
    ]:
        r = http.post("/robots/r1/goal", content=body, headers=auth)
        if not 400 <= r.status_code < 500:
            bad.append(("goal", body, r.status_code))
    assert not bad, bad[:10]
