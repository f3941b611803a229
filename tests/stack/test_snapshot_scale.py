"""A map larger than the old one-message snapshot could hold (16 777 216 cells) replicates
to a fresh replica over a real, secured router, in bounded chunks, and ends identical."""

from __future__ import annotations

import pytest

from himm.mapping.snapshots import same_tiles, snapshot_of
from himm.wire.messages import MAX_CHUNK_TILES
from himm_services.tools.bench.snapshots import ROBOT, replicate, served_map, synthetic_grid

pytestmark = pytest.mark.slow

WIDTH_M, HEIGHT_M = 500.0, 450.0  # 5000 x 4500 cells of 10 cm, all known: 22.5 M cells


def test_a_fresh_replica_replicates_a_map_beyond_the_old_snapshot_bound() -> None:
    source = synthetic_grid(WIDTH_M, HEIGHT_M)
    expected = snapshot_of(source, ROBOT, "bench", 1, 0)
    assert expected.cells == 5000 * 4500 > 16_777_216
    with served_map(WIDTH_M, HEIGHT_M) as served:  # the router and the serving process
        replica, _ = replicate(served)
    assert replica.grid is not None and not replica.needs_snapshot
    assert (replica.map_id, replica.seq) == ("bench", 1)
    assert same_tiles(snapshot_of(replica.grid, ROBOT, "bench", 1, 0), expected)
    assert replica.grid.bounds() == source.bounds()
    # ~5.5 k tiles: 25 chunks of 224, each under SNAPSHOT_CHUNK_BYTES (the decoder refuses more).
    assert len(expected.tiles) > 20 * MAX_CHUNK_TILES
