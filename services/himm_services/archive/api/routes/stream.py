"""``/robots/{robot_id}/map/live/stream``: the robot's live grid as server-sent events, sent
again whenever it changes (at most every ``HIMM_STREAM_PERIOD_S``, 0.25 s: 4 Hz), for the
console's map view.

Each event ``grid`` carries the whole grid of the replica (JSON, one line)::

    {"robot_id", "map_id", "seq", "generation", "frame_id", "cell_size_m",
     "ix0", "iy0", "width", "height", "encoding": "zlib+base64", "states": "..."}

``states`` is the zlib-compressed, base64-encoded ``uint8`` array of ``width x height``
cell states, row-major from the lowest y (row 0 is ``iy0``, column 0 is ``ix0``): 0 for an
unknown cell, CV + 1 for a known one (:class:`himm.export.raster.MapRaster`). Cell
``(ix, iy)`` spans ``[ix * s, (ix + 1) * s) x [iy * s, (iy + 1) * s)`` metres of
``frame_id`` (REP-103), ``s`` = ``cell_size_m``. A comment line every 10 s keeps idle
connections open. A grid that grows over the picture limit ends the stream with an event
``error`` carrying the API's JSON error.

What a stream costs is bounded: at most ``HIMM_MAX_STREAMS`` (16) are open at once (one
more is a 503 JSON error); a grid is encoded once per change however many streams show it
(off the event loop); nothing is sent while it does not change. A stream ends when its
client goes away or the server shuts down.
"""

from __future__ import annotations

import asyncio
import base64
import json
import threading
import time
import zlib
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass

from fastapi import APIRouter, Request
from fastapi.responses import StreamingResponse
from starlette.background import BackgroundTask
from starlette.concurrency import run_in_threadpool

from himm_services.archive.api.deps import RegistryDep, SettingsDep
from himm_services.archive.api.errors import ApiError, ErrorBody, error_responses
from himm_services.archive.api.models import RobotId
from himm_services.archive.api.responses import check_picture
from himm_services.archive.replicas import ReplicaRegistry

router = APIRouter(tags=["robots"])

#: A comment line this often keeps an idle stream's connection (and proxies) open [s].
KEEPALIVE_S = 10.0


@dataclass(frozen=True)
class Frame:
    """One encoded ``grid`` event of a robot's grid at one generation."""

    generation: int
    text: str


class LiveStreams:
    """The open live-map streams of one app: how many (at most ``limit``), the last encoded
    frame of each robot that has one open, and whether the server is stopping."""

    def __init__(self, limit: int, period_s: float) -> None:
        self.limit = limit
        self.period_s = period_s
        self._lock = threading.Lock()
        self._encode = threading.Lock()
        self._open: dict[str, int] = {}
        self._frames: dict[str, Frame] = {}
        #: True once the server shuts down (set by the service: uvicorn's should_exit), so
        #: that open streams end and do not hold the shutdown up.
        self.stopping: Callable[[], bool] = lambda: False

    @property
    def open(self) -> int:
        with self._lock:
            return sum(self._open.values())

    def acquire(self, robot_id: str) -> Callable[[], None]:
        """A slot for a stream of ``robot_id`` and its (idempotent) release; a 503 when full."""
        with self._lock:
            total = sum(self._open.values())
            if total >= self.limit:
                raise ApiError(
                    503,
                    f"{total} live-map streams are open, the limit is {self.limit} (HIMM_MAX_STREAMS); "
                    "close a map view or try again later",
                    {"Retry-After": "5"},
                )
            self._open[robot_id] = self._open.get(robot_id, 0) + 1
        released = False

        def release() -> None:
            nonlocal released
            with self._lock:
                if released:
                    return
                released = True
                left = self._open.get(robot_id, 1) - 1
                if left > 0:
                    self._open[robot_id] = left
                else:
                    self._open.pop(robot_id, None)
                    self._frames.pop(robot_id, None)  # nobody shows it: keep no copy

        return release

    def frame(self, registry: ReplicaRegistry, robot_id: str, limit_cells: int) -> Frame | None:
        """The robot's grid as an event (encoded once per generation); None while it has
        none. Raises ApiError 413 when the grid is over ``limit_cells`` a side."""
        with self._encode:
            view = registry.view(robot_id)
            if view is None:
                return None
            cached = self._frames.get(robot_id)
            if cached is not None and cached.generation == view.generation:
                return cached
            found = registry.live_bounds(robot_id)  # over the limit: refused before any copy
            if found is not None:
                check_picture(found[0], limit_cells)
            live = registry.live(robot_id)
            if live is None:
                return None
            r, v = live.raster, live.view
            check_picture(r.box, limit_cells)
            doc = {
                "robot_id": robot_id,
                "map_id": v.map_id,
                "seq": v.seq,
                "generation": v.generation,
                "frame_id": v.frame_id,
                "cell_size_m": r.cell_size,
                "ix0": r.ix0,
                "iy0": r.iy0,
                "width": r.width,
                "height": r.height,
                "encoding": "zlib+base64",
                "states": base64.b64encode(zlib.compress(r.state.tobytes(), 1)).decode("ascii"),
            }
            frame = Frame(v.generation, f"event: grid\nid: {v.generation}\ndata: {json.dumps(doc)}\n\n")
            with self._lock:
                if robot_id in self._open:
                    self._frames[robot_id] = frame
            return frame


def streams_of(request: Request) -> LiveStreams:
    """The app's streams (``app.state.live_streams``, made by ``create_app``)."""
    streams: LiveStreams = request.app.state.live_streams
    return streams


def _error_event(exc: ApiError) -> str:
    body = {"error": {"status": exc.status_code, "reason": str(exc.detail)}}
    return f"event: error\ndata: {json.dumps(body)}\n\n"


async def _events(
    streams: LiveStreams, registry: ReplicaRegistry, robot_id: str, limit: int, release: Callable[[], None]
) -> AsyncIterator[str]:
    try:
        yield f"retry: {int(max(1.0, streams.period_s * 4) * 1000)}\n\n"
        sent: int | None = None
        quiet_since = time.monotonic()
        while not streams.stopping():
            view = registry.view(robot_id)
            if view is not None and view.generation != sent:
                try:
                    frame = await run_in_threadpool(streams.frame, registry, robot_id, limit)
                except ApiError as exc:
                    yield _error_event(exc)
                    return
                if frame is not None:
                    sent = frame.generation
                    quiet_since = time.monotonic()
                    yield frame.text
            if time.monotonic() - quiet_since >= KEEPALIVE_S:
                quiet_since = time.monotonic()
                yield ": keep-alive\n\n"
            await asyncio.sleep(streams.period_s)
    finally:
        release()


@router.get(
    "/robots/{robot_id}/map/live/stream",
    response_class=StreamingResponse,
    responses={
        200: {"content": {"text/event-stream": {}}, "description": "server-sent events `grid`"},
        **error_responses(401, 404, 422),
        413: {"model": ErrorBody, "description": "the grid is over the picture limit"},
        503: {"model": ErrorBody, "description": "HIMM_MAX_STREAMS streams are open"},
    },
    summary="the live grid as server-sent events, again whenever it changes (the console's map view)",
)
async def live_stream(
    request: Request, robot_id: RobotId, registry: RegistryDep, settings: SettingsDep
) -> StreamingResponse:
    if registry.view(robot_id) is None:
        raise ApiError(404, f"no robot {robot_id} on the bus")
    live = await run_in_threadpool(registry.live, robot_id)
    if live is not None and live.raster.width > 0:
        check_picture(live.raster.box, settings.max_image_cells)
    streams = streams_of(request)
    release = streams.acquire(robot_id)
    return StreamingResponse(
        _events(streams, registry, robot_id, settings.max_image_cells, release),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        background=BackgroundTask(release),  # also when the events never started
    )
