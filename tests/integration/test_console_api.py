"""The console's server side in-process (no zenoh), through a real uvicorn on a free port:
the page and its files, the security headers, the offline API docs, the version diff and
the live-map stream with its bounds. The page itself runs in a browser in
``tests/browser/test_console.py``."""

from __future__ import annotations

import base64
import contextlib
import json
import threading
import time
import zlib
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import uvicorn

from conftest import free_port
from himm.export.diff import map_diff
from himm.export.raster import raster_of
from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import snapshot_of
from himm.wire.messages import GridDelta
from himm_services.archive.api import create_app
from himm_services.archive.replicas import ArchiveCore, ReplicaRegistry
from himm_services.archive.settings import ArchiveSettings
from himm_services.archive.storage import NewVersion, SQLiteRepository
from himm_services.runtime.bus import Counters

TOKEN = "console-test-token"


def grid_of(cells: list[tuple[int, int]], values: list[int]) -> HistogramGrid:
    grid = HistogramGrid()
    grid.apply_delta(cells, values)
    return grid


class Archive:
    """An app over a real SQLite file with map m1 (two versions) and a live replica of r2."""

    def __init__(self, root: Path, **overrides: object) -> None:
        self.repo = SQLiteRepository(root / "archive.sqlite3")
        self.registry = ReplicaRegistry()
        self.v1 = grid_of([(0, 0), (1, 0), (2, 0), (-3, 4)], [15, 12, 2, 0])
        self.v2 = grid_of([(0, 0), (1, 0), (2, 0), (-3, 4), (5, 5)], [15, 3, 13, 0, 14])
        for seq, grid in ((1, self.v1), (2, self.v2)):
            self.repo.write_version(NewVersion("m1", "r1", "map", seq, seq, raster_of(grid.dense())))
        self.core = ArchiveCore(self.registry, self.repo, Counters())
        self.core.on_liveliness("himm/r2/alive/mapper", True, 0.0)
        [(robot, query)] = self.core.due_queries(0.0)
        snapshot = snapshot_of(self.v1, "r2", "live2", 3, 1)
        self.core.on_snapshot(robot, query, snapshot, 0.0)
        settings = ArchiveSettings(data_dir=root, api_token=TOKEN, **overrides)
        self.app = create_app(
            self.repo,
            self.registry,
            settings,
            goals=lambda goal: None,
            bus_health=lambda: {"connected": True},
        )

    def delta(self, seq: int, cells: list[tuple[int, int]], values: list[int]) -> None:
        """A delta of r2's live map, as the archive worker would apply it."""
        self.core.on_delta(
            GridDelta(
                robot_id="r2", map_id="live2", seq=seq, stamp_ns=seq, frame_id="map", cell_size_m=0.1,
                cells=np.array(cells, dtype=np.int32), values=np.array(values, dtype=np.uint8),
            ),
            0.0,
        )  # fmt: skip


class Served:
    def __init__(self, app) -> None:
        port = free_port()
        self.server = uvicorn.Server(
            uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", access_log=False)
        )
        app.state.live_streams.stopping = lambda: self.server.should_exit
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 20
        while not self.server.started and time.monotonic() < deadline:
            time.sleep(0.01)
        assert self.server.started
        self.url = f"http://127.0.0.1:{port}"

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(20)
        assert not self.thread.is_alive(), "uvicorn did not stop (an open stream held it up?)"


def serve(tmp_path: Path, **overrides: object) -> Iterator[tuple[Archive, httpx.Client]]:
    archive = Archive(tmp_path, **overrides)
    served = Served(archive.app)
    try:
        with httpx.Client(base_url=served.url, timeout=20) as client:
            try:
                yield archive, client
            finally:
                served.stop()  # streams the test left open are still open here
    finally:
        archive.repo.close()


@pytest.fixture
def http(tmp_path: Path) -> Iterator[tuple[Archive, httpx.Client]]:
    yield from serve(tmp_path)


# ---------------------------------------------------------------------- page, headers, docs


def test_the_console_page_and_its_files_are_served_with_a_self_only_policy(http) -> None:
    _, client = http
    page = client.get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert '<script type="module" src="/console/console.js">' in page.text
    assert "http://" not in page.text and "https://" not in page.text  # nothing from elsewhere
    csp = page.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "script-src 'self';" in csp and "frame-ancestors 'none'" in csp
    assert "unsafe-inline" not in csp
    assert page.headers["x-content-type-options"] == "nosniff"
    assert page.headers["referrer-policy"] == "no-referrer"
    for name, media in (("console.js", "text/javascript"), ("console.css", "text/css")):
        r = client.get(f"/console/{name}")
        assert r.status_code == 200 and r.headers["content-type"].startswith(media)
        again = client.get(f"/console/{name}", headers={"If-None-Match": r.headers["etag"]})
        assert again.status_code == 304
    for bad in ("/console/../settings.py", "/console/secret.txt", "/console/"):
        r = client.get(bad)
        assert r.status_code == 404 and r.json()["error"]["status"] == 404, bad
    # the API's JSON answers carry the headers too
    assert "default-src 'self'" in client.get("/robots").headers["content-security-policy"]


def test_the_api_docs_are_served_from_this_archive(http) -> None:
    _, client = http
    page = client.get("/docs")
    assert page.status_code == 200 and "/docs-assets/swagger-ui-bundle.js" in page.text
    assert "cdn" not in page.text.lower() and "https://" not in page.text
    assert '"validatorUrl": null' in page.text  # no call to the online validator
    assert "'unsafe-inline'" in page.headers["content-security-policy"]  # the docs' inline start-up
    for asset in ("/docs-assets/swagger-ui-bundle.js", "/docs-assets/swagger-ui.css"):
        r = client.get(asset)
        assert r.status_code == 200 and len(r.content) > 100_000, asset
    assert client.get("/redoc").status_code == 404  # ReDoc's bundle loads its logo from its CDN


def test_the_console_is_public_when_reads_need_the_token(tmp_path: Path) -> None:
    for _, client in serve(tmp_path, reads_require_token=True):
        assert client.get("/").status_code == 200
        assert client.get("/console/console.js").status_code == 200
        assert client.get("/docs").status_code == 200
        r = client.get("/robots")
        assert r.status_code == 401 and "token" in r.json()["error"]["reason"]
        stream = client.get("/robots/r2/map/live/stream")
        assert stream.status_code == 401
        auth = {"Authorization": f"Bearer {TOKEN}"}
        assert client.get("/maps/m1/diff?from=1&to=2", headers=auth).status_code == 200


# ---------------------------------------------------------------------- diff


def test_the_diff_of_two_versions_names_the_cells_that_changed(http) -> None:
    archive, client = http
    r = client.get("/maps/m1/diff", params={"from": 1, "to": 2})
    assert r.status_code == 200, r.text
    doc = r.json()
    expected = map_diff(raster_of(archive.v1.dense()), raster_of(archive.v2.dense()))
    assert doc["became_occupied"] == expected.became_occupied.tolist() == [[2, 0], [5, 5]]
    assert doc["became_free"] == expected.became_free.tolist() == [[1, 0]]
    assert doc["counts"] == {"became_occupied": 2, "became_free": 1, "newly_known": 0}
    assert doc["bounds_cells"]["ix0"] == -3 and doc["bounds_m"]["y1"] == pytest.approx(0.6)
    assert r.headers["cache-control"].endswith("immutable")
    assert client.get(r.url, headers={"If-None-Match": r.headers["etag"]}).status_code == 304
    # and back: what became occupied became free again (but (5, 5) is unknown in version 1)
    back = client.get("/maps/m1/diff", params={"from": 2, "to": 1}).json()
    assert back["became_free"] == [[2, 0]] and back["became_occupied"] == [[1, 0]]
    assert (
        client.get("/maps/m1/diff", params={"from": 1, "to": 2, "threshold": 14}).json()["counts"][
            "became_occupied"
        ]
        == 1
    )


@pytest.mark.parametrize(
    ("query", "status", "words"),
    [
        ({"from": 1, "to": 9}, 404, "no version 9"),
        ({"from": 1}, 422, "'to'"),
        ({"from": 0, "to": 2}, 422, "'from'"),
        ({"from": "x", "to": 2}, 422, "'from'"),
    ],
)
def test_a_bad_diff_request_is_a_typed_error(http, query, status, words) -> None:
    _, client = http
    r = client.get("/maps/m1/diff", params=query)
    assert r.status_code == status and words in r.json()["error"]["reason"], r.text
    assert client.get("/maps/nope/diff", params={"from": 1, "to": 2}).status_code == 404


def test_a_diff_over_the_region_limit_is_refused(tmp_path: Path) -> None:
    for _, client in serve(tmp_path, max_region_cells=10):
        r = client.get("/maps/m1/diff", params={"from": 1, "to": 2})
        assert r.status_code == 413 and "HIMM_MAX_REGION_CELLS" in r.json()["error"]["reason"]


# ---------------------------------------------------------------------- stream


def grid_events(response: httpx.Response) -> Iterator[dict]:
    """The ``grid`` events of an open stream, decoded."""
    event, data = None, []
    for line in response.iter_lines():
        if line.startswith("event:"):
            event = line[6:].strip()
        elif line.startswith("data:"):
            data.append(line[5:].strip())
        elif line == "":
            if event == "grid" and data:
                doc = json.loads("".join(data))
                states = np.frombuffer(zlib.decompress(base64.b64decode(doc["states"])), dtype=np.uint8)
                doc["states"] = states.reshape(doc["height"], doc["width"])
                yield doc
            event, data = None, []


def test_the_stream_sends_the_grid_and_again_each_time_it_changes(http) -> None:
    archive, client = http
    with client.stream("GET", "/robots/r2/map/live/stream") as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/event-stream")
        events = grid_events(response)
        first = next(events)
        live = archive.registry.live("r2")
        assert live is not None
        assert (first["ix0"], first["iy0"]) == (live.raster.ix0, live.raster.iy0)
        assert np.array_equal(first["states"], live.raster.state)
        assert first["seq"] == 3 and first["map_id"] == "r2.live2" and first["cell_size_m"] == 0.1
        started = time.monotonic()
        archive.delta(4, [(7, -2)], [13])  # grows the box too
        second = next(events)
        assert time.monotonic() - started < 5.0
        assert second["seq"] == 4 and second["generation"] > first["generation"]
        row, col = -2 - second["iy0"], 7 - second["ix0"]
        assert second["states"][row, col] == 14  # CV 13 + 1


def test_streams_are_bounded_and_the_one_over_the_limit_gets_a_typed_503(tmp_path: Path) -> None:
    for archive, client in serve(tmp_path, max_streams=2):
        streams = archive.app.state.live_streams
        with contextlib.ExitStack() as first_open, contextlib.ExitStack() as second_open:
            first = first_open.enter_context(client.stream("GET", "/robots/r2/map/live/stream"))
            second = second_open.enter_context(client.stream("GET", "/robots/r2/map/live/stream"))
            assert first.status_code == second.status_code == 200 and streams.open == 2
            over = client.get("/robots/r2/map/live/stream")
            assert over.status_code == 503, over.text
            assert "HIMM_MAX_STREAMS" in over.json()["error"]["reason"] and over.headers["retry-after"] == "5"
            first_open.close()  # the client goes away: its slot is free again
            deadline = time.monotonic() + 20
            while streams.open > 1 and time.monotonic() < deadline:
                time.sleep(0.05)
            assert streams.open == 1, "a closed stream kept its slot"
            with client.stream("GET", "/robots/r2/map/live/stream") as third:
                assert third.status_code == 200
        missing = client.get("/robots/r9/map/live/stream")
        assert missing.status_code == 404 and missing.json()["error"]["reason"] == "no robot r9 on the bus"
        left_open = contextlib.ExitStack()
        left_open.enter_context(client.stream("GET", "/robots/r2/map/live/stream"))
        assert streams.open == 1
    # serve() stopped uvicorn with that stream still open: the stream ended, uvicorn stopped.
    left_open.close()
