"""The archive's pictures through a real uvicorn over a real SQLite file: the default
scale is readable, the scale is bounded (422, and 413 over HIMM_MAX_IMAGE_PX), legend,
scale bar and axes change the picture and its ETag, unknown cells have one colour in
both styles, and live pictures show a (synthetic) robot overlay where its pose is."""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import uvicorn
from PIL import Image

from conftest import free_port
from himm.export.picture import GOAL_RGB, PATH_RGB, ROBOT_RGB, Overlay
from himm.export.raster import UNKNOWN_RGB, MapRaster
from himm.mapping.grid import HistogramGrid
from himm.mapping.snapshots import snapshot_of
from himm.wire.messages import Goal, RobotState
from himm_services.archive.api import create_app
from himm_services.archive.fleet import FleetBoard
from himm_services.archive.replicas import ArchiveCore, ReplicaRegistry
from himm_services.archive.settings import ArchiveSettings
from himm_services.archive.storage import NewVersion, SQLiteRepository
from himm_services.runtime.bus import Counters


def ten_metre_map() -> MapRaster:
    """10 x 10 m of 10 cm cells: free, a wall along y = 5 m, an unknown corner (x, y < 1 m)."""
    state = np.full((100, 100), 1, dtype=np.uint8)  # CV 0: free
    state[50, :] = 16  # CV 15: occupied, row 50 = y in [5.0, 5.1)
    state[:10, :10] = 0  # unknown
    return MapRaster(state, 0, 0, 0.1)


class Served:
    def __init__(self, root: Path, fleet: FleetBoard | None = None) -> None:
        self.repo = SQLiteRepository(root / "archive.sqlite3")
        self.raster = ten_metre_map()
        self.repo.write_version(NewVersion("m1", "r1", "map", 1, 1, self.raster))
        self.registry = ReplicaRegistry()
        core = ArchiveCore(self.registry, self.repo, Counters())
        core.on_liveliness("himm/r2/alive/mapper", True, 0.0)
        [(robot, query)] = core.due_queries(0.0)
        known = np.argwhere(self.raster.state > 0)
        cells = known[:, ::-1].astype(np.int32)  # (ix, iy)
        values = (self.raster.state[known[:, 0], known[:, 1]] - 1).astype(np.uint8)
        grid = HistogramGrid.from_cells(cells, values)
        core.on_snapshot(robot, query, snapshot_of(grid, "r2", "live2", 1, 1), 0.0)
        self.overlays: dict[str, Overlay] = {}
        settings = ArchiveSettings(data_dir=root)
        if fleet is None:  # synthetic overlays, set by the test
            self.app = create_app(self.repo, self.registry, settings, overlays=self.overlays.get)
        else:  # the archive's own source: the fleet board
            self.app = create_app(self.repo, self.registry, settings, fleet=fleet)
        port = free_port()
        self.server = uvicorn.Server(
            uvicorn.Config(self.app, host="127.0.0.1", port=port, log_level="warning")
        )
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 10
        while not self.server.started and time.monotonic() < deadline:
            time.sleep(0.01)
        assert self.server.started
        self.http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=10)

    def picture(self, path: str) -> np.ndarray:
        r = self.http.get(path)
        assert r.status_code == 200, r.text
        return np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))

    def close(self) -> None:
        self.http.close()
        self.server.should_exit = True
        self.thread.join(10)
        self.repo.close()


@pytest.fixture
def served(tmp_path: Path) -> Iterator[Served]:
    s = Served(tmp_path)
    yield s
    s.close()


def colour_at(image: np.ndarray, x_m: float, y_m: float, scale: int, top_m: float = 10.0) -> tuple:
    """The colour of the map point (x, y) [m] in a picture of the map area alone."""
    row, col = int((top_m - y_m) / 0.1 * scale), int(x_m / 0.1 * scale)
    return tuple(int(v) for v in image[row, col])


def test_the_default_scale_is_readable_and_scale_is_cells_to_pixels(served: Served) -> None:
    assert served.picture("/maps/m1/image.png").shape == (1000, 1000, 3)  # not 100 px
    assert served.picture("/maps/m1/image.png?scale=1").shape == (100, 100, 3)
    three = served.picture("/maps/m1/image.png?scale=3")
    assert three.shape == (300, 300, 3)
    assert colour_at(three, 5.0, 5.05, 3) == (0, 0, 0)  # the wall, north up
    assert colour_at(three, 5.0, 6.0, 3) == (255, 255, 255)
    assert colour_at(three, 0.5, 0.5, 3) == UNKNOWN_RGB
    cv = served.picture("/maps/m1/image.png?scale=3&style=cv")
    assert colour_at(cv, 0.5, 0.5, 3) == UNKNOWN_RGB  # one colour for unknown in both styles
    assert served.picture("/robots/r2/map/live/image.png").shape == (1000, 1000, 3)


@pytest.mark.parametrize("query", ["scale=0", "scale=65", "scale=x", "scale=1.5", "legend=maybe", "axes=2"])
def test_a_malformed_picture_parameter_is_a_422_naming_it(served: Served, query: str) -> None:
    for path in ("/maps/m1/image.png", "/robots/r2/map/live/image.png"):
        r = served.http.get(f"{path}?{query}")
        assert r.status_code == 422, (path, query)
        assert query.split("=")[0] in r.json()["error"]["reason"]


def test_a_scale_over_the_pixel_limit_is_a_413_naming_it(served: Served) -> None:
    for path in ("/maps/m1/image.png", "/robots/r2/map/live/image.png"):
        r = served.http.get(f"{path}?scale=41")  # 100 cells x 41 = 4100 px > 4096
        assert r.status_code == 413 and r.headers["content-type"] == "application/json"
        reason = r.json()["error"]["reason"]
        assert "HIMM_MAX_IMAGE_PX" in reason and "largest scale that fits is 40" in reason
    assert served.http.get("/maps/m1/image.png?scale=40").status_code == 200


def test_decorations_change_the_picture_and_its_etag(served: Served) -> None:
    plain = served.http.get("/maps/m1/image.png?version=1")
    seen = {plain.headers["etag"]}
    sizes = {}
    for query in ("legend=true", "scale_bar=true", "axes=true", "legend=1&scale_bar=1&axes=1", "scale=10"):
        r = served.http.get(f"/maps/m1/image.png?version=1&{query}")
        assert r.status_code == 200 and r.headers["cache-control"].endswith("immutable")
        sizes[query] = Image.open(io.BytesIO(r.content)).size
        seen.add(r.headers["etag"])
        again = served.http.get(
            f"/maps/m1/image.png?version=1&{query}", headers={"If-None-Match": r.headers["etag"]}
        )
        assert again.status_code == 304
    # scale=10 is the default for this map: the same bytes, the same ETag as the plain one
    assert len(seen) == 5 and sizes["scale=10"] == (1000, 1000)
    assert sizes["legend=true"][0] == 1000 and sizes["legend=true"][1] > 1000
    w, h = sizes["axes=true"]
    assert w > 1000 and h > 1000
    full = served.picture("/maps/m1/image.png?version=1&legend=1&scale_bar=1&axes=1")
    assert (full == UNKNOWN_RGB).all(axis=2).any()  # the map and the legend's swatch


def test_live_pictures_show_the_robot_where_its_pose_is(served: Served) -> None:
    bare = served.http.get("/robots/r2/map/live/image.png?scale=4")
    image = np.asarray(Image.open(io.BytesIO(bare.content)).convert("RGB"))
    assert not (image == ROBOT_RGB).all(axis=2).any()  # no overlay source yet: the grid alone
    path = tuple((1.0 + 0.1 * i, 2.0) for i in range(40))  # a straight run along +x at y = 2 m
    served.overlays["r2"] = Overlay((7.0, 3.0, 0.0), path, (8.0, 8.0))
    shown = served.http.get("/robots/r2/map/live/image.png?scale=4")
    assert shown.headers["etag"] != bare.headers["etag"]
    image = np.asarray(Image.open(io.BytesIO(shown.content)).convert("RGB"))
    assert colour_at(image, 6.9, 3.0, 4) == ROBOT_RGB  # the disc at the pose, behind its heading line
    assert colour_at(image, 7.3, 3.0, 4) == (0, 0, 0)  # yaw 0: the heading line points along +x
    assert colour_at(image, 6.7, 3.0, 4) == (255, 255, 255)
    assert colour_at(image, 3.0, 2.0, 4) == PATH_RGB
    assert colour_at(image, 3.0, 2.5, 4) == (255, 255, 255)  # nothing drawn off the path
    again = served.http.get(
        "/robots/r2/map/live/image.png?scale=4", headers={"If-None-Match": shown.headers["etag"]}
    )
    assert again.status_code == 304
    served.overlays["r2"] = Overlay((7.0, 6.0, 0.0), path, None)  # the robot moved
    moved = served.http.get(
        "/robots/r2/map/live/image.png?scale=4", headers={"If-None-Match": shown.headers["etag"]}
    )
    assert moved.status_code == 200
    image = np.asarray(Image.open(io.BytesIO(moved.content)).convert("RGB"))
    assert colour_at(image, 6.9, 6.0, 4) == ROBOT_RGB and colour_at(image, 6.9, 3.0, 4) != ROBOT_RGB
    hidden = served.http.get("/robots/r2/map/live/image.png?scale=4&robot=false")
    assert hidden.content == bare.content and hidden.headers["etag"] == bare.headers["etag"]
    legend = served.picture("/robots/r2/map/live/image.png?scale=4&legend=true")
    assert legend.shape[0] > 400 and (legend[400:] == ROBOT_RGB).all(axis=2).any()  # "robot" swatch


def test_the_fleet_boards_robot_state_and_goal_are_drawn_by_default(tmp_path: Path) -> None:
    board = FleetBoard()
    served = Served(tmp_path, fleet=board)
    try:
        bare = served.http.get("/robots/r2/map/live/image.png?scale=4")
        assert bare.status_code == 200  # no robot state yet: the grid alone
        assert (
            not (np.asarray(Image.open(io.BytesIO(bare.content)).convert("RGB")) == ROBOT_RGB)
            .all(axis=2)
            .any()
        )
        for i in range(30):  # drives along +x at y = 2 m, poses in "odom" (= "map" in himm)
            board.on_robot_state(
                RobotState(
                    "r2", i, i, "odom", 1.0 + 0.1 * i, 2.0, 0.0, 0.5, "vfh+", i, 0.5, 0.1, False, False, ""
                ),
                time.monotonic(),
            )
        board.on_goal(Goal("r2", 1, "map", 8.0, 8.0, 0.3), time.monotonic())
        shown = served.http.get("/robots/r2/map/live/image.png?scale=4")
        assert shown.headers["etag"] != bare.headers["etag"]
        image = np.asarray(Image.open(io.BytesIO(shown.content)).convert("RGB"))
        assert colour_at(image, 3.8, 2.0, 4) == ROBOT_RGB  # the last pose, x = 3.9 m
        assert colour_at(image, 2.0, 2.0, 4) == PATH_RGB
        assert (image == GOAL_RGB).all(axis=2).any()
    finally:
        served.close()
