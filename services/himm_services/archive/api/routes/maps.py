"""``/maps...``: the archived maps, their versions, and a version (the current one, or
``?version=N``) as a picture, ROS map_server files and raw cells. Version-addressed
files are immutable; the current version's are revalidated (``no-cache``)."""

from datetime import UTC, datetime
from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import Response
from starlette.concurrency import run_in_threadpool

from himm_services.archive import images
from himm_services.archive.api.deps import CacheDep, RegistryDep, RepoDep, SettingsDep
from himm_services.archive.api.errors import READ_ERRORS, error_responses
from himm_services.archive.api.models import (
    ID_REGEX,
    INT64_MAX,
    Axes,
    Coordinate,
    Instant,
    Legend,
    MapId,
    MapList,
    MapOut,
    Scale,
    ScaleBar,
    Style,
    Threshold,
    Version,
    VersionList,
    VersionOut,
    cell_box,
    metre_box,
    time_or_epoch,
)
from himm_services.archive.api.rendering import MapCache, record_of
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
from himm_services.archive.storage import MapRecord, VersionRecord

router = APIRouter(tags=["maps"])


def _ns(value: datetime | None) -> int | None:
    if value is None:
        return None
    if value.tzinfo is None:
        value = value.replace(tzinfo=UTC)
    seconds = (value - datetime(1970, 1, 1, tzinfo=UTC)).total_seconds()
    return int(max(-INT64_MAX, min(INT64_MAX, seconds * 1e9)))


def map_out(record: MapRecord, live_ids: set[str]) -> MapOut:
    """The map; ``live`` when its id is among ``live_ids`` (those of the live replicas)."""
    s = record.cell_size_m
    return MapOut(
        map_id=record.map_id,
        robot_id=record.robot_id,
        mapper_map_id=record.mapper_map_id,
        frame_id=record.frame_id,
        cell_size_m=s,
        bounds_cells=cell_box(record.bounds),
        bounds_m=metre_box(record.bounds, s),
        created=time_or_epoch(record.created_ns),
        created_ns=record.created_ns,
        updated=time_or_epoch(record.updated_ns),
        updated_ns=record.updated_ns,
        current_version=record.current_version,
        live=record.map_id in live_ids,
    )


def version_out(map_id: str, v: VersionRecord, cell_size: float) -> VersionOut:
    return VersionOut(
        version=v.version,
        created=time_or_epoch(v.created_ns),
        created_ns=v.created_ns,
        seq=v.seq,
        stamp_ns=v.stamp_ns,
        bounds_cells=cell_box(v.bounds),
        bounds_m=metre_box(v.bounds, cell_size),
        known_cells=v.known_cells,
        occupied_cells=v.occupied_cells,
        etag=etag_of("version", map_id, v.version),
    )


def _picture(cache: MapCache, map_id: str, version: int | None, limit: int) -> tuple[int, bool]:
    """(version, pinned) of a map's version within the picture limit."""
    _, v, box, pinned = cache.resolve(map_id, version)
    check_picture(box, limit)
    return v, pinned


@router.get(
    "/maps",
    response_model=MapList,
    responses=error_responses(401, 422),
    summary="archived maps, newest first",
)
def list_maps(
    repo: RepoDep,
    registry: RegistryDep,
    robot_id: Annotated[str | None, Query(pattern=ID_REGEX, description="only this robot's maps")] = None,
    since: Annotated[Instant | None, Query(description="updated at or after (ISO 8601)")] = None,
    until: Annotated[Instant | None, Query(description="created at or before (ISO 8601)")] = None,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
    offset: Annotated[int, Query(ge=0, le=INT64_MAX)] = 0,
) -> MapList:
    records, total = repo.maps(robot_id, _ns(since), _ns(until), limit, offset)
    live_ids = registry.live_map_ids()
    return MapList(maps=[map_out(r, live_ids) for r in records], total=total, limit=limit, offset=offset)


@router.get(
    "/maps/{map_id}", response_model=MapOut, responses=error_responses(*READ_ERRORS), summary="one map"
)
def get_map(map_id: MapId, repo: RepoDep, registry: RegistryDep) -> MapOut:
    return map_out(record_of(repo, map_id), registry.live_map_ids())


@router.get(
    "/maps/{map_id}/versions",
    response_model=VersionList,
    responses=error_responses(*READ_ERRORS),
    summary="every version of a map",
)
def list_versions(map_id: MapId, repo: RepoDep) -> VersionList:
    record = record_of(repo, map_id)
    return VersionList(
        map_id=map_id,
        versions=[version_out(map_id, v, record.cell_size_m) for v in repo.versions(map_id)],
    )


@file_route(
    router,
    "/maps/{map_id}/image.png",
    "image/png",
    summary="the permanent map (or CV shades) as a PNG, north up, with an optional legend, "
    "scale bar and axes",
)
async def map_image(
    request: Request,
    map_id: MapId,
    cache: CacheDep,
    settings: SettingsDep,
    version: Version = None,
    threshold: Threshold = 12,
    style: Style = "permanent",
    scale: Scale = None,
    legend: Legend = False,
    scale_bar: ScaleBar = False,
    axes: Axes = False,
) -> Response:
    with cache.reading(map_id, version):
        _, v, box, pinned = cache.resolve(map_id, version)
        check_picture(box, settings.max_image_cells)
        s = scale_of(box, scale, settings.max_image_px)
        params = (style, threshold, s, legend, scale_bar, axes)
        etag = etag_of("png", images.PNG_REVISION, map_id, v, *params)
        if (unchanged := not_modified(request, etag, pinned)) is not None:
            return unchanged
        body = cache.rendered("png", map_id, v, *params)
        if body is None:
            body = await run_in_threadpool(cache.render, "png", map_id, v, *params)
    return file_response(body, "image/png", etag, pinned)


@file_route(
    router,
    "/maps/{map_id}/map.yaml",
    "application/yaml",
    summary="ROS map_server YAML (trinary) of a version; its image is the matching map.pgm",
)
async def map_yaml(
    request: Request, map_id: MapId, cache: CacheDep, settings: SettingsDep, version: Version = None
) -> Response:
    with cache.reading(map_id, version):
        v, pinned = _picture(cache, map_id, version, settings.max_image_cells)
        etag = etag_of("yaml", map_id, v)
        if (unchanged := not_modified(request, etag, pinned)) is not None:
            return unchanged
        name = f"{map_id}_v{v}"
        body = await run_in_threadpool(cache.render, "yaml", map_id, v, f"{name}.pgm")
    return file_response(body, "application/yaml", etag, pinned, f"{name}.yaml")


@file_route(
    router,
    "/maps/{map_id}/map.pgm",
    "image/x-portable-graymap",
    summary="ROS map_server PGM (trinary: occupied 0, free 254, unknown 205; top row = max y)",
)
async def map_pgm(
    request: Request,
    map_id: MapId,
    cache: CacheDep,
    settings: SettingsDep,
    version: Version = None,
    threshold: Threshold = 12,
) -> Response:
    with cache.reading(map_id, version):
        v, pinned = _picture(cache, map_id, version, settings.max_image_cells)
        etag = etag_of("pgm", map_id, v, threshold)
        if (unchanged := not_modified(request, etag, pinned)) is not None:
            return unchanged
        body = await run_in_threadpool(cache.render, "pgm", map_id, v, threshold)
    return file_response(body, "image/x-portable-graymap", etag, pinned, f"{map_id}_v{v}.pgm")


@file_route(
    router,
    "/maps/{map_id}/cells",
    "application/json",
    "application/msgpack",
    summary="raw CVs of a region [m] (JSON; msgpack with Accept: application/msgpack)",
    description="JSON `values` is a list of rows from the lowest y (row 0 = iy0), one CV per cell, "
    "-1 for unknown. msgpack has `cv` and `known` as bins of uint8 in the same order.",
)
async def map_cells(
    request: Request,
    map_id: MapId,
    cache: CacheDep,
    settings: SettingsDep,
    version: Version = None,
    x0: Coordinate = None,
    y0: Coordinate = None,
    x1: Coordinate = None,
    y1: Coordinate = None,
) -> Response:
    with cache.reading(map_id, version):
        meta, v, bounds, pinned = cache.resolve(map_id, version)
        box = region_of(bounds, meta.cell_size_m, (x0, y0, x1, y1), settings.max_region_cells)
        etag = etag_of("cells", map_id, v, tuple(box), wants_msgpack(request))
        if (unchanged := not_modified(request, etag, pinned)) is not None:
            return unchanged
        r = cache.cached_raster(map_id, v)
        region = r.crop(box) if r is not None else await run_in_threadpool(cache.region, map_id, v, box)
    info = {"map_id": map_id, "version": v, "robot_id": meta.robot_id, "frame_id": meta.frame_id}
    return await cells_response(request, region, info, etag, pinned)
