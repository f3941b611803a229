"""The compiled body clearance equals the array form it replaced, to the last bit.

The reference below is the simulator's numpy clearance as it was before
:mod:`himm.simulation.clearance`: simulated runs (and so the evaluation tables) stay
bit-for-bit the same only while these agree exactly.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from himm.simulation.clearance import BOUNDS, BodyClearance
from himm.simulation.course import Course
from himm.simulation.course_files import load_course

FloatArray = npt.NDArray[np.float64]

RADIUS = 0.30


def array_clearances(
    course: Course, radius: float, x: FloatArray, y: FloatArray, t: FloatArray
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """The simulator's clearance in its numpy form (the reference)."""
    d, who = course.primitives.distances(x, y)
    clearance = d - radius
    mov_r = course.moving_radii()
    if mov_r.size:
        c = course.moving_positions(t)
        dm = np.hypot(c[:, :, 0] - x[:, None], c[:, :, 1] - y[:, None]) - mov_r[None, :] - radius
        q = np.argmin(dm, axis=1)
        dq = dm[np.arange(x.size), q]
        closer = dq < clearance
        clearance = np.where(closer, dq, clearance)
        who = np.where(closer, -2 - q, who)
    b = course.bounds
    db = np.minimum.reduce([x - b.xmin, b.xmax - x, y - b.ymin, b.ymax - y]) - radius
    closer = db < clearance
    return np.where(closer, db, clearance), np.where(closer, -1, who)


#: Two walkers (one looping, one starting late and stopping at its last waypoint), one
#: standing still, thick walls, a polygon, an open thin segment and a disc.
CROWDED = Course.from_dict(
    {
        "name": "crowded",
        "bounds": [0, 0, 6, 5],
        "start": {"x": 1, "y": 1, "yaw_deg": 0},
        "goal": [5.5, 1],
        "obstacles": [
            {"type": "polyline", "points": [[0.5, 3], [2, 3.5], [3, 2.5]], "thickness": 0.1},
            {"type": "polyline", "points": [[4, 0.5], [4, 1.5]]},
            {"type": "polygon", "points": [[4.5, 3], [5.5, 3.2], [5, 4.2]]},
            {"type": "circle", "center": [2, 1.5], "radius": 0.2},
        ],
        "moving": [
            {"radius": 0.25, "waypoints": [[1, 4], [5, 4], [5, 1]], "speed": 0.9, "loop": True},
            {"radius": 0.2, "waypoints": [[3, 0.5], [3, 4.5]], "speed": 1.2, "start_time": 3.0},
            {"radius": 0.3, "waypoints": [[1, 2.2]], "speed": 0.0},
        ],
    }
)

COURSES = [CROWDED] + [load_course(n) for n in ("fig4", "pole", "cluttered", "random:3", "crossing:5")]


def poses(course: Course) -> st.SearchStrategy[tuple[float, float, float]]:
    """Poses in and a little beyond the bounds, at times before, during and after the walks;
    some exactly on an obstacle vertex."""
    b = course.bounds
    vertices = course.primitives.segments.reshape(-1, 2)
    free = st.tuples(
        st.floats(b.xmin - 0.5, b.xmax + 0.5), st.floats(b.ymin - 0.5, b.ymax + 0.5), st.floats(0.0, 300.0)
    )
    if not len(vertices):
        return free
    on_vertex = st.tuples(st.sampled_from([tuple(map(float, v)) for v in vertices]), st.floats(0.0, 300.0))
    return st.one_of(free, on_vertex.map(lambda p: (p[0][0], p[0][1], p[1])))


@pytest.mark.parametrize("course", COURSES, ids=lambda c: c.name)
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_the_compiled_clearance_is_the_array_forms_bit_for_bit(course: Course, data: st.DataObject) -> None:
    body = BodyClearance(course, RADIUS)
    batch = data.draw(st.lists(poses(course), min_size=1, max_size=8))
    x, y, t = (np.array(v, dtype=np.float64) for v in zip(*batch, strict=True))
    want_c, want_who = array_clearances(course, RADIUS, x, y, t)
    got_c, got_who = body.many(x, y, t)
    assert got_c.tobytes() == want_c.tobytes()
    assert got_who.tolist() == want_who.tolist()
    for i in range(x.size):
        c, who = body.at(x[i], y[i], t[i])
        assert (np.float64(c).tobytes(), who) == (want_c[i].tobytes(), int(want_who[i]))


def test_who_names_the_nearest_thing() -> None:
    body = BodyClearance(CROWDED, RADIUS)
    assert body.at(2.0, 1.5, 0.0)[1] == 3  # inside the disc, static obstacle 3
    assert body.at(1.0, 4.0, 0.0) == (-0.25 - RADIUS, -2)  # at the looping walker's start
    assert body.at(1.0, 2.2, 100.0)[1] == -4  # the one standing still
    c, who = body.at(0.1, 1.0, 0.0)
    assert who == BOUNDS and c == pytest.approx(0.1 - RADIUS)
