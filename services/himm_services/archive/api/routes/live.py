"""``/robots/{robot_id}/map/live...``: a robot's current, not yet archived grid (from its
replica) as JSON, a picture (with the robot's pose, recent path and goal from
:meth:`~himm_services.archive.api.deps.ApiContext.overlay`, when it knows them), ROS
map_server files and raw cells; never cached for long (``Cache-Control: no-cache``); its
ETags follow the replica's generation (and, for pictures, the overlay drawn)."""

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from himm.export.picture import Decorations
from himm.mapping.grid import CellBounds
from himm_services.archive import images
from himm_services.archive.api.deps import ContextDep, RegistryDep, SettingsDep
from himm_services.archive.api.errors import READ_ERRORS, ApiError, error_responses
from himm_services.archive.api.models import (
    Axes,
    Coordinate,
    Legend,
    LiveMapOut,
    RobotId,
    Scale,
    ScaleBar,
    Style,
    Threshold,
    cell_box,
    metre_box,
)
from himm_services.archive.api.responses import (
    cells_response,
    check_picture,
    etag_of,
    file_response,
    file_route,
    not_modified,
    region_of,
    scale_of,
    wants_msgpack,
)
from himm_services.archive.replicas import LiveMap, ReplicaRegistry

router = APIRouter(tags=["robots"])


def live_of(registry: ReplicaRegistry, robot_id: str) -> LiveMap:
    """The robot's live grid; a 404 saying whether the robot or only its grid is missing."""
    live = registry.live(robot_id)
    if live is None:
        if registry.view(robot_id) is None:
            raise ApiError(404, f"no robot {robot_id} on the bus")
        raise ApiError(404, f"robot {robot_id} has no live map yet (waiting for a snapshot)")
    return live


def live_etag(live: LiveMap, *parts: object) -> str:
    return etag_of("live", live.view.robot_id, live.view.map_id, live.view.generation, *parts)


async def live_picture(registry: ReplicaRegistry, robot_id: str, limit: int) -> LiveMap:
    """The robot's live grid (looked up off the event loop) if it is within the picture limit
    (checked on its bounds first: a grid over the limit is refused before it is copied)."""
    found = await run_in_threadpool(registry.live_bounds, robot_id)
    if found is not None:
        check_picture(found[0], limit)
    live = await run_in_threadpool(live_of, registry, robot_id)
    check_picture(live.raster.box, limit)
    return live


@router.get(
    "/robots/{robot_id}/map/live",
    response_model=LiveMapOut,
    responses=error_responses(*READ_ERRORS),
    summary="the robot's current, not yet archived grid",
)
def live_map(robot_id: RobotId, registry: RegistryDep) -> LiveMapOut:
    live = live_of(registry, robot_id)
    r, v = live.raster, live.view
    return LiveMapOut(
        robot_id=robot_id,
        map_id=v.map_id,
        mapper_map_id=v.mapper_map_id,
        state=v.state,
        seq=v.seq,
        frame_id=v.frame_id,
        cell_size_m=r.cell_size,
        bounds_cells=cell_box(r.box),
        bounds_m=metre_box(r.box, r.cell_size),
        known_cells=r.known_count(),
        detail=v.detail,
    )


@file_route(
    router,
    "/robots/{robot_id}/map/live/image.png",
    "image/png",
    summary="the live grid as a picture, with the robot's pose, recent path and goal when known",
)
async def live_image(
    request: Request,
    robot_id: RobotId,
    context: ContextDep,
    threshold: Threshold = 12,
    style: Style = "permanent",
    scale: Scale = None,
    legend: Legend = False,
    scale_bar: ScaleBar = False,
    axes: Axes = False,
    robot: Annotated[bool, Query(description="draw the robot's pose, recent path and goal")] = True,
) -> Response:
    settings = context.settings
    live = await live_picture(context.registry, robot_id, settings.max_image_cells)
    s = scale_of(live.raster.box, scale, settings.max_image_px)
    overlay = context.overlay(robot_id) if robot else None
    decorations = Decorations(legend, scale_bar, axes)
    etag = live_etag(
        live, "png", images.PNG_REVISION, style, threshold, s, decorations, overlay.key() if overlay else None
    )
    if (unchanged := not_modified(request, etag, False)) is not None:
        return unchanged

    def render() -> bytes:
        with context.cache.render_slot():  # as many renders at once as cores, as for archived maps
            return images.png(live.raster, style, threshold, s, decorations, overlay)

    body = await run_in_threadpool(render)
    return file_response(body, "image/png", etag, False)


@file_route(
    router,
    "/robots/{robot_id}/map/live/map.yaml",
    "application/yaml",
    summary="ROS map_server YAML of the live grid",
)
async def live_yaml(
    request: Request, robot_id: RobotId, registry: RegistryDep, settings: SettingsDep
) -> Response:
    live = await live_picture(registry, robot_id, settings.max_image_cells)
    etag = live_etag(live, "yaml")
    if (unchanged := not_modified(request, etag, False)) is not None:
        return unchanged
    name = f"{robot_id}_live"
    body = images.ros_yaml(live.raster, f"{name}.pgm")
    return file_response(body, "application/yaml", etag, False, f"{name}.yaml")


@file_route(
    router,
    "/robots/{robot_id}/map/live/map.pgm",
    "image/x-portable-graymap",
    summary="ROS map_server PGM (trinary) of the live grid",
)
async def live_pgm(
    request: Request,
    robot_id: RobotId,
    registry: RegistryDep,
    settings: SettingsDep,
    threshold: Threshold = 12,
) -> Response:
    live = await live_picture(registry, robot_id, settings.max_image_cells)
    etag = live_etag(live, "pgm", threshold)
    if (unchanged := not_modified(request, etag, False)) is not None:
        return unchanged
    body = images.pgm(live.raster, threshold)
    return file_response(body, "image/x-portable-graymap", etag, False, f"{robot_id}_live.pgm")


@file_route(
    router,
    "/robots/{robot_id}/map/live/cells",
    "application/json",
    "application/msgpack",
    summary="raw CVs of a region of the live grid (JSON, or msgpack with Accept: application/msgpack)",
)
async def live_cells(
    request: Request,
    robot_id: RobotId,
    registry: RegistryDep,
    settings: SettingsDep,
    x0: Coordinate = None,
    y0: Coordinate = None,
    x1: Coordinate = None,
    y1: Coordinate = None,
) -> Response:
    def box_of(bounds: CellBounds, cell_size: float) -> CellBounds:
        return region_of(bounds, cell_size, (x0, y0, x1, y1), settings.max_region_cells)

    # only the region's tiles of the live grid are read (not a copy of the whole map)
    found = await run_in_threadpool(registry.live_region, robot_id, box_of)
    if found is None:
        live_of(registry, robot_id)  # the 404 that says what is missing
        raise ApiError(404, f"robot {robot_id} has no live map yet (waiting for a snapshot)")
    v, bounds, region = found
    if bounds.width == 0 or bounds.height == 0:
        raise ApiError(404, f"robot {robot_id} has no known cells yet")
    etag = etag_of(
        "live", v.robot_id, v.map_id, v.generation, "cells", tuple(region.box), wants_msgpack(request)
    )
    if (unchanged := not_modified(request, etag, False)) is not None:
        return unchanged
    meta = {"robot_id": robot_id, "map_id": v.map_id, "seq": v.seq, "frame_id": v.frame_id}
    return await cells_response(request, region, meta, etag, False)
