"""Archived maps through the API's caches: :class:`MapCache` looks versions up, keeps
decoded versions and rendered files (PNG, PGM, YAML) in memory, renders at most one file
per core at a time, and forgets a deleted map and pruned versions (the repository tells
it; a request holds :meth:`MapCache.reading` so its version is not pruned under it)."""

import os
import threading
from contextlib import AbstractContextManager, nullcontext
from typing import Any

from himm.export.picture import Decorations
from himm.export.raster import MapRaster
from himm.mapping.grid import CellBounds
from himm_services.archive import images
from himm_services.archive.api.errors import ApiError
from himm_services.archive.cache import ByteLRU
from himm_services.archive.storage import MapRecord, MapRepository


def record_of(repo: MapRepository, map_id: str) -> MapRecord:
    """The map's current record; a 404 if there is no such map."""
    record = repo.get_map(map_id)
    if record is None:
        raise ApiError(404, f"no map {map_id}")
    return record


class MapCache:
    """The decoded versions (``rasters``) and rendered files (``renders``) of ``repo``'s maps,
    in ``cache_mb`` MiB with the storage's tile cache (an eighth of it, see
    :func:`himm_services.archive.service.open_repository`)."""

    def __init__(self, repo: MapRepository, cache_mb: int) -> None:
        cache_bytes = cache_mb * 1024 * 1024
        self.repo = repo
        #: (map_id, version) -> (VersionRecord, MapRaster)
        self.rasters = ByteLRU(cache_bytes * 5 // 8)  # the storage keeps cache_mb / 8 of decoded tiles
        #: (kind, map_id, version, *params) -> bytes
        self.renders = ByteLRU(cache_bytes // 4)
        self._meta: dict[str, MapRecord] = {}  # robot, frame, cell size never change for a map id
        self._meta_lock = threading.Lock()
        self._render_slots = threading.BoundedSemaphore(max(1, os.cpu_count() or 1))
        repo.watch_prunes(self.forget_versions)

    def reading(self, map_id: str, version: int | None) -> AbstractContextManager[None]:
        """Hold a version while a request reads it: it is not pruned meanwhile (the current
        version, ``None``, never is)."""
        return nullcontext() if version is None else self.repo.reading(map_id, version)

    def render_slot(self) -> threading.BoundedSemaphore:
        """One of the render slots (one per core): hold it while rendering a picture."""
        return self._render_slots

    def meta_of(self, map_id: str) -> MapRecord:
        """The map's record as first seen (for what never changes: robot, frame, cell size)."""
        with self._meta_lock:
            record = self._meta.get(map_id)
        if record is not None:
            return record
        record = record_of(self.repo, map_id)
        with self._meta_lock:
            self._meta[map_id] = record
        return record

    def resolve(self, map_id: str, version: int | None) -> tuple[MapRecord, int, CellBounds, bool]:
        """(map, version, bounds, pinned): pinned when the request names its version."""
        if version is None:
            record = record_of(self.repo, map_id)
            return record, record.current_version, record.bounds, False
        meta = self.meta_of(map_id)
        cached = self.rasters.get((map_id, version))
        if cached is not None:
            return meta, version, cached[1].box, True
        found = self.repo.get_version(map_id, version)
        if found is None:
            current = record_of(self.repo, map_id)
            if version < current.current_version:
                raise ApiError(
                    404,
                    f"map {map_id} version {version} was deleted by the retention policy "
                    f"(HIMM_RETAIN_ALL_S, HIMM_RETAIN_HOURLY_S); /maps/{map_id}/versions lists the kept ones",
                )
            raise ApiError(
                404, f"map {map_id} has no version {version} (versions 1..{current.current_version})"
            )
        return meta, version, found.bounds, True

    def cached_raster(self, map_id: str, version: int) -> MapRaster | None:
        """The decoded version if it is in memory (no storage access)."""
        cached = self.rasters.get((map_id, version))
        return cached[1] if cached is not None else None

    def raster(self, map_id: str, version: int) -> MapRaster:
        """The decoded version, from memory or loaded from storage (then kept)."""
        cached = self.rasters.get((map_id, version))
        if cached is not None:
            return cached[1]
        loaded = self.repo.load_raster(map_id, version)
        if loaded is None:
            raise ApiError(404, f"map {map_id} has no version {version}")
        self.rasters.put((map_id, version), loaded, loaded[1].nbytes + 512)
        return loaded[1]

    def region(self, map_id: str, version: int, box: CellBounds) -> MapRaster:
        """The cells of ``box`` of a version: cropped from the decoded version if it is in
        memory, else loaded from storage reading only the tiles that meet ``box`` (a
        region of a large map costs the region, not the map)."""
        cached = self.rasters.get((map_id, version))
        if cached is not None:
            return cached[1].crop(box)
        loaded = self.repo.load_raster(map_id, version, box)
        if loaded is None:
            raise ApiError(404, f"map {map_id} has no version {version}")
        return loaded[1]

    def rendered(self, kind: str, map_id: str, version: int, *params: Any) -> bytes | None:
        """The file if it is rendered already."""
        body: bytes | None = self.renders.get((kind, map_id, version, *params))
        return body

    def render(self, kind: str, map_id: str, version: int, *params: Any) -> bytes:
        """A version as a file: ``png`` (style, threshold, scale, legend, scale bar, axes),
        ``pgm`` (threshold) or ``yaml`` (the PGM's file name)."""
        key = (kind, map_id, version, *params)
        body = self.renders.get(key)
        if body is not None:
            return body
        # Renders are CPU-bound and mostly hold the GIL: running more at once than there
        # are cores only makes every one of them late.
        with self._render_slots:
            body = self.renders.get(key)  # rendered while this request waited
            if body is not None:
                return body
            body = self._render(kind, map_id, version, params)
        self.renders.put(key, body, len(body) + 256)
        return body

    def _render(self, kind: str, map_id: str, version: int, params: tuple[Any, ...]) -> bytes:
        r = self.raster(map_id, version)
        if kind == "png":
            style, threshold, scale, legend, scale_bar, axes = params
            body = images.png(r, style, threshold, scale, Decorations(legend, scale_bar, axes))
        elif kind == "pgm":
            body = images.pgm(r, params[0])
        else:
            body = images.ros_yaml(r, params[0])
        return body

    def forget_versions(self, map_id: str, versions: list[int]) -> None:
        """Drop everything kept of these (pruned) versions of a map."""
        gone = set(versions)
        self.rasters.purge(lambda k: isinstance(k, tuple) and k[0] == map_id and k[1] in gone)
        self.renders.purge(lambda k: isinstance(k, tuple) and k[1] == map_id and k[2] in gone)

    def forget(self, map_id: str) -> None:
        """Drop everything kept of a (deleted) map."""
        with self._meta_lock:
            self._meta.pop(map_id, None)
        # keys: (map_id, version) and (kind, map_id, version, ...)
        self.rasters.purge(lambda k: isinstance(k, tuple) and k[0] == map_id)
        self.renders.purge(lambda k: isinstance(k, tuple) and k[1] == map_id)
