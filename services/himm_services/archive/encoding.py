"""How a map version is stored, whatever the backend: hashed tiles, compressed blobs, checks on load.

A version is cut into 64 x 64-cell tiles of states (:func:`himm.export.raster.split_tiles`);
each tile is named by the BLAKE2b hash of its 4096 state bytes and stored once, zlib
compressed, however many versions (and maps) share it. A **tile row** places a blob at
(tx, ty) for a run of versions ``first_version <= v < until_version`` (until NULL: up to
the current one), so a version that changes one tile adds one row and ends one
(:func:`plan_version` works out which, from the current rows of the tiles given).

A version's **digest** is checked on every load, so a damaged or missing tile is never
served: versions written since schema 3 carry ``sum:`` digests (the sum modulo 2^128 of
a BLAKE2b term per (tx, ty, tile hash), and the count), which a version that changes a
few tiles updates from its predecessor's without reading the others; every blob is also
checked against its hash when decoded. Older versions keep their ``crc32:`` digests
(:func:`digest`, over the tiles' bytes). Its **content key** (:func:`version_content`)
is a hash of its bounds and digest. :mod:`.storage` (SQLite) and :mod:`.postgres` use these.
"""

from __future__ import annotations

import hashlib
import struct
import zlib
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from himm.export.raster import TILE, MapRaster, assemble_stacked, split_tiles
from himm.mapping.grid import CellBounds
from himm_services.archive.cache import ByteLRU
from himm_services.archive.schema import content_key

#: Bytes of one decoded tile (one state byte per cell).
TILE_BYTES = TILE * TILE

_U64 = 2**64
_I64_MAX = 2**63 - 1


class DamagedVersion(RuntimeError):
    """A stored version does not decode to what was written (the message says how)."""


def to_i64(value: int) -> int:
    """A uint64 (a delta ``seq``) as the int64 the databases store: two's complement."""
    return value - _U64 if value > _I64_MAX else value


def from_i64(value: int) -> int:
    """The uint64 that :func:`to_i64` stored."""
    return value + _U64 if value < 0 else value


def tile_hash(raw: bytes) -> bytes:
    """The 16-byte name of a tile's content."""
    return hashlib.blake2b(raw, digest_size=16).digest()


def digest(tiles: Iterable[tuple[int, int, bytes]]) -> str:
    """Check value of a version's content: CRC-32 of its tiles in (ty, tx) order with their
    positions. It catches damage (a torn or altered tile), not tampering; it is checked on
    every load, so it must be cheap (a 1000 x 1000-cell version in a fraction of a ms)."""
    crc, count = 0, 0
    for tx, ty, raw in sorted(tiles, key=lambda t: (t[1], t[0])):
        crc = zlib.crc32(raw, zlib.crc32(np.array([tx, ty], dtype="<i8").tobytes(), crc))
        count += 1
    return f"crc32:{crc:08x}:{count}"


@dataclass(frozen=True)
class HashedTiles:
    """A raster cut into tiles: ``raw`` (tx, ty, state bytes), ``placed`` (tx, ty, tile
    hash) and the version's content key."""

    raw: list[tuple[int, int, bytes]]
    placed: list[tuple[int, int, bytes]]
    content: bytes

    def compressed(self, level: int = 6) -> dict[bytes, bytes]:
        """Each distinct tile once: its hash -> its zlib-compressed states."""
        blobs = {key: raw for (_, _, key), (_, _, raw) in zip(self.placed, self.raw, strict=True)}
        return {key: zlib.compress(raw, level) for key, raw in blobs.items()}


def hash_tiles(raster: MapRaster) -> HashedTiles:
    """Cut ``raster`` into tiles and hash them (nothing is compressed yet)."""
    raw = [(tx, ty, tile.tobytes()) for tx, ty, tile in split_tiles(raster)]
    placed = [(tx, ty, tile_hash(data)) for tx, ty, data in raw]
    return HashedTiles(raw, placed, content_key(raster.box, placed))


_U128 = 2**128
_SUM = "sum:"
#: A tile's position as its digest term hashes it: two little-endian int64.
_POSITION = struct.Struct("<qq")


def tile_term(tx: int, ty: int, blob_hash: bytes) -> int:
    """One tile's part of a ``sum:`` digest: 128 bits of BLAKE2b of its position and hash."""
    h = hashlib.blake2b(_POSITION.pack(tx, ty) + bytes(blob_hash), digest_size=16)
    return int.from_bytes(h.digest(), "little")


def sum_digest(rows: Iterable[tuple[int, int, bytes]]) -> str:
    """The ``sum:`` digest of a version's tile rows (tx, ty, tile hash), in any order."""
    total, count = 0, 0
    for tx, ty, blob_hash in rows:
        total += tile_term(int(tx), int(ty), blob_hash)
        count += 1
    return _format_sum(total, count)


def _format_sum(total: int, count: int) -> str:
    return f"{_SUM}{total % _U128:032x}:{count}"


def _parse_sum(value: str) -> tuple[int, int] | None:
    if not value.startswith(_SUM):
        return None
    total, count = value[len(_SUM) :].split(":")
    return int(total, 16), int(count)


def version_content(box: CellBounds, digest_value: str) -> bytes:
    """A version's content key: 16 bytes of BLAKE2b of its cell box and its digest."""
    return hashlib.blake2b(
        f"{box.ix0},{box.iy0},{box.ix1},{box.iy1};{digest_value}".encode("ascii"), digest_size=16
    ).digest()


class NotIncremental(RuntimeError):
    """Tiles given as changes since a version cannot be written as such (the map's current
    version is another, its digest is of the old kind, or a changed tile lost known cells):
    the caller writes the whole map instead."""


@dataclass(frozen=True)
class PreviousVersion:
    """What :func:`plan_version` needs of the map's current version."""

    version: int
    bounds: CellBounds
    known_cells: int
    occupied_cells: int
    tiles: int
    digest: str


@dataclass(frozen=True)
class VersionPlan:
    """The rows a version writes: ``close`` ends the current row at (tx, ty), ``insert``
    adds a row (tx, ty, hash) whose states are ``raw[hash]``; and its record's figures."""

    close: list[tuple[int, int]]
    insert: list[tuple[int, int, bytes]]
    raw: dict[bytes, bytes]
    bounds: CellBounds
    known_cells: int
    occupied_cells: int
    tiles: int
    digest: str

    @property
    def content(self) -> bytes:
        return version_content(self.bounds, self.digest)

    def same_as(self, previous: PreviousVersion | None) -> bool:
        """Whether this version's cells are the previous version's."""
        return previous is not None and not self.close and not self.insert and self.bounds == previous.bounds

    def compressed(self, keys: Iterable[bytes], level: int = 6) -> dict[bytes, bytes]:
        """The zlib-compressed states of these blobs (hashes from ``raw``)."""
        return {key: zlib.compress(self.raw[key], level) for key in keys}


def _counts(states: np.ndarray, occupied_state: int) -> tuple[int, int]:
    return int(np.count_nonzero(states)), int(np.count_nonzero(states >= occupied_state))


def _known_box(tx: int, ty: int, states: np.ndarray) -> CellBounds | None:
    rows = np.nonzero(states.any(axis=1))[0]
    if rows.size == 0:
        return None
    cols = np.nonzero(states.any(axis=0))[0]
    return CellBounds(
        tx * TILE + int(cols[0]),
        ty * TILE + int(rows[0]),
        tx * TILE + int(cols[-1]) + 1,
        ty * TILE + int(rows[-1]) + 1,
    )


def _union(a: CellBounds, b: CellBounds) -> CellBounds:
    if a.width == 0 or a.height == 0:
        return b
    return CellBounds(min(a.ix0, b.ix0), min(a.iy0, b.iy0), max(a.ix1, b.ix1), max(a.iy1, b.iy1))


def plan_version(
    tiles: Iterable[tuple[int, int, np.ndarray]],
    current: dict[tuple[int, int], bytes],
    previous: PreviousVersion | None,
    *,
    bounds: CellBounds | None,
    old_states: dict[bytes, bytes] | None = None,
    occupied_state: int = 13,
) -> VersionPlan:
    """The rows of a new version.

    Args:
        tiles: (tx, ty, states uint8[64, 64]): with ``bounds`` given, every tile of the
            version with a known cell (a *full* version); with ``bounds`` None, only the
            tiles that changed since ``previous`` (an *incremental* one).
        current: the map's current rows, (tx, ty) -> tile hash: all of them for a full
            version, at least those of the tiles given for an incremental one.
        previous: the map's current version, or None for a new map.
        old_states: for an incremental version, hash -> states of the current rows' blobs
            at the tiles given (to update the counts).
        occupied_state: the state from which a cell counts as occupied (CV 12 + 1).

    Raises NotIncremental for changes that cannot be written as such.
    """
    if bounds is not None:
        return _plan_full(tiles, current, bounds, occupied_state)
    if previous is None or (parsed := _parse_sum(previous.digest)) is None:
        raise NotIncremental("no version with a sum digest to write the changes on")
    total, count = parsed
    known, occupied = previous.known_cells, previous.occupied_cells
    box = previous.bounds
    close: list[tuple[int, int]] = []
    insert: list[tuple[int, int, bytes]] = []
    raw: dict[bytes, bytes] = {}
    old = old_states or {}
    for tx, ty, states in tiles:
        data = np.ascontiguousarray(states, dtype=np.uint8).tobytes()
        key = tile_hash(data)
        was = current.get((tx, ty))
        if was == key:
            continue
        new_known, new_occupied = _counts(states, occupied_state)
        if was is not None:
            before = old.get(was)
            if before is None:
                raise NotIncremental(
                    f"the states of tile ({tx}, {ty}) of the current version are not at hand"
                )
            before_states = np.frombuffer(before, dtype=np.uint8).reshape(TILE, TILE)
            if np.any((before_states > 0) & (states == 0)):
                raise NotIncremental(f"tile ({tx}, {ty}) lost known cells")
            old_known, old_occupied = _counts(before_states, occupied_state)
            known, occupied = known - old_known, occupied - old_occupied
            total -= tile_term(tx, ty, was)
            count -= 1
            close.append((tx, ty))
        if new_known == 0:
            continue  # a tile with no known cell is not stored
        known, occupied = known + new_known, occupied + new_occupied
        total += tile_term(tx, ty, key)
        count += 1
        insert.append((tx, ty, key))
        raw[key] = data
        tile_known = _known_box(tx, ty, states)
        assert tile_known is not None
        box = _union(box, tile_known)
    return VersionPlan(close, insert, raw, box, known, occupied, count, _format_sum(total, count))


def _plan_full(
    tiles: Iterable[tuple[int, int, np.ndarray]],
    current: dict[tuple[int, int], bytes],
    bounds: CellBounds,
    occupied_state: int,
) -> VersionPlan:
    placed: dict[tuple[int, int], bytes] = {}
    raw: dict[bytes, bytes] = {}
    known = occupied = 0
    for tx, ty, states in tiles:
        k, o = _counts(states, occupied_state)
        if k == 0:
            continue
        data = np.ascontiguousarray(states, dtype=np.uint8).tobytes()
        key = tile_hash(data)
        placed[(tx, ty)] = key
        known, occupied = known + k, occupied + o
        if current.get((tx, ty)) != key:
            raw[key] = data
    close = [xy for xy, key in current.items() if placed.get(xy) != key]
    insert = [(tx, ty, key) for (tx, ty), key in placed.items() if current.get((tx, ty)) != key]
    digest_value = sum_digest((tx, ty, key) for (tx, ty), key in placed.items())
    return VersionPlan(close, insert, raw, bounds, known, occupied, len(placed), digest_value)


def check_digest(
    rows: list[tuple[int, int, bytes]], placed: list[tuple[int, int, bytes]], digest_value: str
) -> bool:
    """Whether a version's rows (tx, ty, hash) and decoded tiles (tx, ty, states) match its digest."""
    if digest_value.startswith(_SUM):
        return sum_digest(rows) == digest_value
    return digest(placed) == digest_value


def decode_version(
    tile_rows: Iterable[tuple[int, int, bytes]],
    stored: Iterable[tuple[bytes, bytes]],
    cached: dict[bytes, bytes],
    cache: ByteLRU,
    *,
    tiles: int,
    digest_value: str,
    bounds: CellBounds,
    cell_size: float,
    whole: bool = True,
) -> MapRaster:
    """A version's raster (of ``bounds``) from its tile rows (tx, ty, hash), the blobs read
    from storage (hash, compressed data) and those already decoded (``cached``, hash ->
    states); every blob is checked against its hash and, when the rows are the whole
    version (``whole``; a region's are not), the whole against the version's digest.
    Newly decoded tiles go into ``cache``. Raises :class:`DamagedVersion`."""
    rows = [(int(tx), int(ty), bytes(h)) for tx, ty, h in tile_rows]
    if whole and len(rows) != tiles:
        raise DamagedVersion(f"{len(rows)} tiles stored, {tiles} expected")
    decoded = dict(cached)
    for blob_hash, data in stored:
        blob_hash = bytes(blob_hash)
        try:
            raw = zlib.decompress(data)
        except zlib.error as exc:
            raise DamagedVersion(f"a tile is damaged ({exc})") from exc
        if len(raw) != TILE_BYTES or tile_hash(raw) != blob_hash:
            raise DamagedVersion("a tile is damaged")
        decoded[blob_hash] = raw
        cache.put(blob_hash, raw, len(raw))
    placed = []
    for tx, ty, blob_hash in rows:
        states = decoded.get(bytes(blob_hash))
        if states is None:
            raise DamagedVersion(f"tile ({tx}, {ty}) is missing")
        placed.append((int(tx), int(ty), states))
    if whole and not check_digest(rows, placed, digest_value):
        raise DamagedVersion("content does not match its digest")
    positions = np.array([(tx, ty) for tx, ty, _ in placed], dtype=np.int64).reshape(-1, 2)
    stack = np.frombuffer(b"".join(raw for _, _, raw in placed), dtype=np.uint8).reshape(-1, TILE, TILE)
    return assemble_stacked(positions, stack, bounds, cell_size)
