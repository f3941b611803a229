"""The console in a real browser against a real stack: headless Chromium (Debian's package)
driven by Playwright, the stack on free ports as ``himm up`` runs it (one for the module).

Every page runs with the network cut off: each request not to 127.0.0.1 is aborted and
recorded, and each test ends by asserting there was none (and no script error, CSP
violations included). The checks read what the page drew: pixel colours of the grid
canvas at the screen positions the *test* computes from the view's scale and centre with
REP-103 on screen (x right, y up), so a flipped axis, a shifted grid or a wrong colour
fails. Screenshots go to pytest's tmp_path; ``--console-figure docs/figures/console.png``
also writes the README's.
"""

from __future__ import annotations

import math
import os
import shutil
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import httpx
import pytest
from stack_support import stack_config, wait_until_online

from himm_services.mapper.service import COALESCED_PERIOD_S
from himm_services.tools.stack import START_ORDER
from himm_services.tools.up import Supervisor

pytestmark = pytest.mark.slow

CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if os.path.exists("/usr/bin/chromium") else None)
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
UNKNOWN_RGB = (170, 190, 225)
BECAME_OCCUPIED_RGB = (220, 40, 40)
BECAME_FREE_RGB = (40, 170, 70)
TOKEN = "test-token-0123"  # stack_config's

if CHROMIUM is None and os.geteuid() != 0:
    pytest.skip("no chromium binary (Debian's package: apt-get install chromium)", allow_module_level=True)


def expected_rgb(value: int) -> tuple[int, int, int]:
    """The legend's colour of a cell's CV (-1: unknown): CV shades, white 0 to black 15."""
    if value < 0:
        return UNKNOWN_RGB
    v = 255 - round(min(value, 15) * 255 / 15)
    return (v, v, v)


def wait(predicate: Callable[[], Any], timeout: float, what: str, period: float = 0.25) -> Any:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"{what}: not within {timeout} s")


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    tmp = tmp_path_factory.mktemp("console-stack")
    config = stack_config(tmp, extra_env={"archive": {"HIMM_VERSION_INTERVAL_S": "2"}})
    supervisor = Supervisor(config, services=START_ORDER, log_dir=tmp / "logs")
    supervisor.start()
    api = f"http://127.0.0.1:{config.http_port}"
    try:
        assert wait_until_online(api, 120), "the archive never saw r1's mapper"
        yield api
    finally:
        supervisor.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    assert CHROMIUM is not None, "no chromium binary: .ci/run installs Debian's chromium as root"
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Page:
    """A page with the network cut off but for 127.0.0.1, and its problems recorded."""

    def __init__(self, browser: Any, api: str) -> None:
        self.api = api
        self.context = browser.new_context(viewport={"width": 1500, "height": 1000}, accept_downloads=True)
        self.context.set_default_timeout(30_000)
        self.external: list[str] = []
        self.errors: list[str] = []
        self.context.route("**/*", self._route)
        self.page = self.context.new_page()
        self.page.on("pageerror", lambda exc: self.errors.append(f"page error: {exc}"))
        self.page.on(
            "console",
            lambda msg: (
                self.errors.append(f"console {msg.type}: {msg.text}") if msg.type == "error" else None
            ),
        )

    def _route(self, route: Any) -> None:
        if urlparse(route.request.url).hostname == "127.0.0.1":
            route.continue_()
        else:
            self.external.append(route.request.url)
            route.abort()

    def close(self) -> None:
        self.context.close()


@pytest.fixture
def page(browser: Any, stack: str) -> Iterator[Page]:
    p = Page(browser, stack)
    yield p
    p.close()
    assert p.external == [], f"requests outside 127.0.0.1: {p.external}"
    # A 401 a test provokes on purpose is logged by the browser as a failed resource load.
    problems = [e for e in p.errors if "the server responded with a status of 401" not in e]
    assert problems == [], problems


def open_console(p: Page) -> Any:
    page = p.page
    page.goto(p.api + "/")
    page.wait_for_selector('#fleet tr[data-robot="r1"]')
    page.wait_for_function("() => Number(document.getElementById('grid').dataset.frames || 0) >= 1")
    return page


def view_of(page: Any) -> dict[str, float]:
    """The view's scale [px/m] and centre [m], the grid canvas's size [px] and place on the page."""
    return page.evaluate(
        """() => { const c = document.getElementById('grid'); const r = c.getBoundingClientRect();
        return {scale: Number(c.dataset.scale), cx: Number(c.dataset.cx), cy: Number(c.dataset.cy),
                w: c.clientWidth, h: c.clientHeight, left: r.left, top: r.top,
                dpr: window.devicePixelRatio, seq: Number(c.dataset.seq || -1)}; }"""
    )


def to_screen(view: dict[str, float], x: float, y: float) -> tuple[float, float]:
    """REP-103 on screen: x right, y up, the view's centre in the middle [CSS px in the canvas]."""
    return view["w"] / 2 + (x - view["cx"]) * view["scale"], view["h"] / 2 - (y - view["cy"]) * view["scale"]


#: The grid canvas's colours at map-frame points [m]: the screen positions computed here, in
#: one synchronous step with the view's scale and centre, by REP-103 on screen (x right, y up).
SAMPLE = """(points) => {
  const c = document.getElementById('grid'); const ctx = c.getContext('2d');
  const d = c.dataset; const scale = Number(d.scale), cx = Number(d.cx), cy = Number(d.cy);
  const w = c.clientWidth, h = c.clientHeight, dpr = window.devicePixelRatio;
  const all = ctx.getImageData(0, 0, c.width, c.height).data;
  const out = [];
  for (const [x, y] of points) {
    const sx = w / 2 + (x - cx) * scale, sy = h / 2 - (y - cy) * scale;
    if (sx < 2 || sy < 2 || sx >= w - 2 || sy >= h - 2) { out.push(null); continue; }
    const i = (Math.floor(sy * dpr) * c.width + Math.floor(sx * dpr)) * 4;
    out.push([all[i], all[i + 1], all[i + 2]]);
  }
  return {seq: Number(d.seq || -1), rgb: out};
}"""


def same_colour(rgb: list[int], expected: tuple[int, int, int]) -> bool:
    return max(abs(a - b) for a, b in zip(rgb, expected, strict=True)) <= 2


def cells_doc(api: str, path: str) -> dict[str, Any]:
    r = httpx.get(api + path, timeout=20)
    assert r.status_code == 200, r.text
    return r.json()


def robot(api: str) -> dict[str, Any]:
    return httpx.get(f"{api}/robots/r1", timeout=20).json()


def shot(page: Any, tmp_path: Path, name: str, request: pytest.FixtureRequest | None = None) -> None:
    page.screenshot(path=str(tmp_path / name))
    figure = request.config.getoption("--console-figure") if request is not None else None
    if figure:
        page.screenshot(path=str(figure))


# ---------------------------------------------------------------------- tests


def test_the_fleet_lists_the_robot_with_its_pose_and_drive(page: Page, tmp_path: Path) -> None:
    console = open_console(page)
    row = console.locator('#fleet tr[data-robot="r1"]')
    assert row.locator("td").nth(1).inner_text() == "online"
    console.wait_for_function(
        """() => { const r = document.querySelector('#fleet tr[data-robot="r1"]');
        return r && r.querySelector('.pose').textContent.includes(' m, '); }"""
    )
    drive = row.locator(".drive").inner_text()
    assert drive in {"driving", "arrived", "collided", "watchdog stop", "stopped", "no data"}, drive
    assert robot(page.api)["pose"] is not None
    shot(console, tmp_path, "fleet.png")


def test_the_map_shows_the_cells_where_the_api_has_them(page: Page, tmp_path: Path) -> None:
    console = open_console(page)
    before = wait(
        lambda: (
            (d := cells_doc(page.api, "/robots/r1/map/live/cells"))
            and sum(v >= 12 for row in d["values"] for v in row) >= 20
            and d
        ),
        90,
        "20 occupied cells in the live map",
    )
    console.wait_for_function(f"() => Number(document.getElementById('grid').dataset.seq) >= {before['seq']}")
    s, ix0, iy0 = before["cell_size_m"], before["ix0"], before["iy0"]
    cells, points = [], []
    for r, row in enumerate(before["values"]):
        for c, value in enumerate(row):
            cells.append((r, c, value))
            points.append(((ix0 + c + 0.5) * s, (iy0 + r + 0.5) * s))
    sampled = console.evaluate(SAMPLE, points)
    drawn = {"seq": sampled["seq"], "rgb": [rgb for rgb in sampled["rgb"] if rgb is not None]}
    cells = [cell for cell, rgb in zip(cells, sampled["rgb"], strict=True) if rgb is not None]
    after = cells_doc(page.api, "/robots/r1/map/live/cells")
    assert before["seq"] <= drawn["seq"] <= after["seq"]

    def value_after(r: int, c: int) -> int | None:
        rr, cc = iy0 + r - after["iy0"], ix0 + c - after["ix0"]
        if 0 <= rr < after["height"] and 0 <= cc < after["width"]:
            return after["values"][rr][cc]
        return None

    # cells that did not change from `before` to `after` had that value in the frame drawn
    compared = [
        (r, c, v, rgb) for (r, c, v), rgb in zip(cells, drawn["rgb"], strict=True) if value_after(r, c) == v
    ]
    occupied = [x for x in compared if x[2] >= 12]
    assert len(occupied) >= 10 and len(compared) >= 0.8 * len(cells), (
        len(occupied),
        len(compared),
        len(cells),
    )
    wrong = [(ix0 + c, iy0 + r, v, rgb) for r, c, v, rgb in compared if not same_colour(rgb, expected_rgb(v))]
    # A cell of the walking person's trail can rise and fall back between the two reads (the
    # frame drawn between them had it): a few such cells, never a systematic error (a flipped
    # axis or a shifted grid gets a fifth of them wrong). The archived version, which does
    # not change, is compared exactly in the compare test.
    assert len(wrong) <= 0.01 * len(compared), (
        f"{len(wrong)} of {len(compared)} cells drawn in the wrong colour, e.g. {wrong[:5]}"
    )
    # the live view follows the map at 2 Hz or more while it changes (the stream's limit: 4 Hz)
    start = console.evaluate(
        "() => [Number(document.getElementById('grid').dataset.frames), performance.now()]"
    )
    seq0 = cells_doc(page.api, "/robots/r1/map/live/cells")["seq"]
    console.wait_for_timeout(5000)
    end = console.evaluate(
        "() => [Number(document.getElementById('grid').dataset.frames), performance.now()]"
    )
    seq1 = cells_doc(page.api, "/robots/r1/map/live/cells")["seq"]
    rate = (end[0] - start[0]) / ((end[1] - start[1]) / 1000)
    print(f"live view: {rate:.2f} frames/s while the map took {seq1 - seq0} deltas")
    # the archive's map took (coalesced) deltas all along: 2.5 a second
    assert seq1 - seq0 >= 0.8 * 5.0 / COALESCED_PERIOD_S and rate >= 2.0, (rate, seq1 - seq0)
    shot(console, tmp_path, "live-map.png")


def test_a_click_on_the_map_sets_a_goal_and_the_robot_drives_to_it(
    page: Page, tmp_path: Path, request: pytest.FixtureRequest
) -> None:
    console = open_console(page)

    # a goal on the path it came along, about 2 m back (known free floor), once it has come 3 m
    def along() -> dict[str, Any] | None:
        d = robot(page.api)
        path = d["path"]
        far = d["pose"] and path and math.dist(path[0], (d["pose"]["x_m"], d["pose"]["y_m"])) >= 3.0
        return d if far else None

    doc = wait(along, 90, "the robot 3 m along its path")
    pose = doc["pose"]
    candidates = [p for p in doc["path"] if 1.5 <= math.hypot(p[0] - pose["x_m"], p[1] - pose["y_m"]) <= 2.5]
    goal = candidates[-1] if candidates else doc["path"][0]
    console.uncheck("#follow")  # the view stays put while the map grows
    view = view_of(console)
    sx, sy = to_screen(view, goal[0], goal[1])
    console.mouse.click(view["left"] + sx, view["top"] + sy)
    text = console.locator("#goal-text").inner_text()
    shown = [
        float(t) for t in text.replace(",", " ").split() if t.replace(".", "").replace("-", "").isdigit()
    ]
    assert len(shown) == 2 and math.dist(shown, goal) < 1.5 / view["scale"] + 0.01, (text, goal)
    # a wrong token first: the JSON error's reason is shown, and the page asks again
    console.click("#goal-send")
    console.fill("#token-input", "not-the-token")
    console.click("#token-ok")
    console.wait_for_selector('#goal-result[data-status="401"]')
    assert "the bearer token is wrong" in console.locator("#goal-result").inner_text()
    console.click("#goal-send")
    console.fill("#token-input", TOKEN)
    console.click("#token-ok")
    console.wait_for_selector('#goal-result[data-status="202"]')
    assert "202" in console.locator("#goal-result").inner_text()
    assert console.evaluate("() => sessionStorage.getItem('himm.token')") == TOKEN

    def there() -> bool:
        d = robot(page.api)
        g, p = d["goal"], d["pose"]
        return bool(
            g and p and math.dist((g["x_m"], g["y_m"]), goal) < 0.01
            and math.dist((p["x_m"], p["y_m"]), goal) <= g["tolerance_m"] + 0.1
        )  # fmt: skip

    wait(there, 120, f"the robot at the goal {goal}", period=0.5)
    console.wait_for_timeout(1000)  # the page's next poll draws the robot where it stands
    shot(console, tmp_path, "goal.png", request)


def test_the_compare_view_shows_what_changed_between_two_versions(page: Page, tmp_path: Path) -> None:
    api = page.api
    map_id = robot(api)["live"]["map_id"]

    def changed() -> dict[str, Any] | None:
        versions = httpx.get(f"{api}/maps/{map_id}/versions", timeout=20).json().get("versions", [])
        if len(versions) < 2:
            return None
        last = versions[-1]["version"]
        diff = httpx.get(f"{api}/maps/{map_id}/diff", params={"from": 1, "to": last}, timeout=20).json()
        return diff if diff["counts"]["became_occupied"] > 0 else None

    expected = wait(changed, 90, "two versions that differ")
    console = open_console(page)
    console.wait_for_function(
        f"() => [...document.querySelectorAll('#map-select option')].some(o => o.value === '{map_id}')"
    )
    console.select_option("#map-select", map_id)
    to = str(expected["to_version"])
    console.wait_for_function(
        f"() => [...document.querySelectorAll('#compare-to option')].some(o => o.value === '{to}')"
    )
    console.select_option("#compare-from", "1")
    console.select_option("#compare-to", to)
    console.click("#compare-button")
    console.wait_for_selector("#diff-summary[data-occupied]")
    summary = console.locator("#diff-summary")
    assert int(summary.get_attribute("data-occupied")) == expected["counts"]["became_occupied"]
    assert int(summary.get_attribute("data-free")) == expected["counts"]["became_free"]
    console.wait_for_function(f"() => document.getElementById('grid').dataset.version === '{to}'")
    # every cell of the newer version as the archive has it, the changed ones highlighted
    version = cells_doc(api, f"/maps/{map_id}/cells?version={to}")
    s, ix0, iy0 = version["cell_size_m"], version["ix0"], version["iy0"]
    became_occupied = {tuple(c) for c in expected["became_occupied"]}
    became_free = {tuple(c) for c in expected["became_free"]}
    cells, points = [], []
    for r, row in enumerate(version["values"]):
        for c, value in enumerate(row):
            cells.append((ix0 + c, iy0 + r, value))
            points.append(((ix0 + c + 0.5) * s, (iy0 + r + 0.5) * s))
    drawn = console.evaluate(SAMPLE, points)["rgb"]

    def colour(ix: int, iy: int, value: int) -> tuple[int, int, int]:
        if (ix, iy) in became_occupied:
            return BECAME_OCCUPIED_RGB
        return BECAME_FREE_RGB if (ix, iy) in became_free else expected_rgb(value)

    shown = [(cell, rgb) for cell, rgb in zip(cells, drawn, strict=True) if rgb is not None]
    assert len(shown) >= 0.9 * len(cells), "most of the version is out of view"
    assert sum(1 for (ix, iy, _), _rgb in shown if (ix, iy) in became_occupied) > 0
    wrong = [(cell, rgb) for cell, rgb in shown if not same_colour(rgb, colour(*cell))]
    assert wrong == [], f"{len(wrong)} of {len(shown)} cells drawn wrong, e.g. {wrong[:5]}"
    shot(console, tmp_path, "compare.png")


def test_the_wheel_zooms_about_the_cursor_and_a_drag_pans(page: Page) -> None:
    console = open_console(page)
    console.uncheck("#follow")
    view = view_of(console)
    sx, sy = view["w"] * 0.3, view["h"] * 0.6
    x, y = (
        view["cx"] + (sx - view["w"] / 2) / view["scale"],
        view["cy"] - (sy - view["h"] / 2) / view["scale"],
    )
    console.mouse.move(view["left"] + sx, view["top"] + sy)
    console.mouse.wheel(0, -300)
    console.wait_for_function(
        f"() => Number(document.getElementById('grid').dataset.scale) > {view['scale'] * 1.2}"
    )
    zoomed = view_of(console)
    assert math.dist(to_screen(zoomed, x, y), (sx, sy)) < 1.0  # the point under the cursor stays there
    console.mouse.move(view["left"] + 200, view["top"] + 200)
    console.mouse.down()
    console.mouse.move(view["left"] + 260, view["top"] + 160, steps=5)
    console.mouse.up()
    panned = view_of(console)
    # dragged 60 px right and 40 px up: the view's centre moved left and down in the world
    assert panned["cx"] == pytest.approx(zoomed["cx"] - 60 / zoomed["scale"], abs=1e-6)
    assert panned["cy"] == pytest.approx(zoomed["cy"] - 40 / zoomed["scale"], abs=1e-6)
    assert console.locator("#goal-panel").is_hidden()  # a drag is not a click: no goal proposed


def test_the_png_and_the_ros_files_download(page: Page) -> None:
    console = open_console(page)
    for button, check in (
        ("PNG", lambda b: b.startswith(b"\x89PNG\r\n\x1a\n")),
        ("map.yaml", lambda b: b"resolution: 0.1" in b and b"image: r1_live.pgm" in b),
        ("map.pgm", lambda b: b.startswith(b"P5")),
    ):
        with console.expect_download() as info:
            console.get_by_role("button", name=button, exact=True).click()
        download = info.value
        body = Path(download.path()).read_bytes()
        assert check(body), (button, download.suggested_filename, body[:40])


def test_the_api_docs_render_with_the_network_cut_off(page: Page, tmp_path: Path) -> None:
    docs = page.page
    docs.goto(page.api + "/docs")
    docs.wait_for_selector(".swagger-ui .info .title:has-text('himm map archive')")
    docs.wait_for_function("() => document.querySelectorAll('.opblock').length >= 15")
    shot(docs, tmp_path, "docs.png")
    assert httpx.get(page.api + "/redoc", timeout=20).status_code == 404  # off: ReDoc needs its CDN
    # the page fixture asserts that no request left 127.0.0.1 and nothing was refused by the CSP


def test_when_reads_need_the_token_the_page_asks_for_it_and_then_shows_the_fleet(
    browser: Any, tmp_path: Path
) -> None:
    """An archive of its own (in this process, no bus) with HIMM_READS_REQUIRE_TOKEN: the
    page loads, its first API call gets 401, it asks for the token and then carries it."""
    import threading

    import uvicorn

    from conftest import free_port
    from himm.mapping.grid import HistogramGrid
    from himm.mapping.snapshots import snapshot_of
    from himm_services.archive.api import create_app
    from himm_services.archive.replicas import ArchiveCore, ReplicaRegistry
    from himm_services.archive.settings import ArchiveSettings
    from himm_services.archive.storage import SQLiteRepository
    from himm_services.runtime.bus import Counters

    repo, registry = SQLiteRepository(tmp_path / "archive.sqlite3"), ReplicaRegistry()
    core = ArchiveCore(registry, repo, Counters())
    core.on_liveliness("himm/r7/alive/mapper", True, 0.0)
    [(robot_id, query)] = core.due_queries(0.0)
    grid = HistogramGrid()
    grid.apply_delta([(0, 0), (5, 3), (-4, 2)], [15, 0, 7])
    snapshot = snapshot_of(grid, "r7", "m7", 1, 1)
    core.on_snapshot(robot_id, query, snapshot, 0.0)
    settings = ArchiveSettings(data_dir=tmp_path, api_token=TOKEN, reads_require_token=True)
    app = create_app(repo, registry, settings, bus_health=lambda: {"connected": True})
    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    app.state.live_streams.stopping = lambda: server.should_exit
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    p = Page(browser, f"http://127.0.0.1:{port}")
    try:
        wait(lambda: server.started, 20, "uvicorn up", period=0.05)
        page = p.page
        page.goto(p.api + "/")
        page.wait_for_selector("#token-dialog[open]")
        assert "a bearer token is required" in page.locator("#token-why").inner_text()
        page.fill("#token-input", TOKEN)
        page.click("#token-ok")
        page.wait_for_selector('#fleet tr[data-robot="r7"]')
        page.wait_for_function("() => document.getElementById('grid').dataset.mapId === 'r7.m7'")
        assert p.external == []
        assert [e for e in p.errors if "the server responded with a status of 401" not in e] == []
    finally:
        p.close()
        server.should_exit = True
        thread.join(20)
        repo.close()
