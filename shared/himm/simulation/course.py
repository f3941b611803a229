"""Obstacle courses: static obstacles, moving objects, start pose, goal, bounds.

A course is built from a plain dict (what a YAML course file holds, see
:mod:`himm.simulation.course_files`) by :meth:`Course.from_dict`, which validates every field;
a bad one raises :class:`CourseError` whose message names the field path and what
was expected, e.g. ``obstacles[3].radius: expected a positive number of metres, got -1``.

The dict (all lengths in metres, angles in degrees, times in seconds, speeds in m/s)::

    name: fig4                      # optional (a file's name by default)
    description: one line           # optional
    bounds: [xmin, ymin, xmax, ymax]
    start: {x: 3.0, y: 1.0, yaw_deg: 90}     # or yaw: <rad>
    goal: [3.0, 9.0]
    obstacles:                      # static obstacles
      - {type: polyline, points: [[x, y], ...], thickness: 0.05, closed: false}
      - {type: polygon, points: [[x, y], ...]}
      - {type: box, center: [x, y], size: [w, h], angle_deg: 0}   # becomes a polygon
      - {type: circle, center: [x, y], radius: 0.0095}
      # every obstacle: surface: smooth | rough (default rough), name, label
    moving:                         # moving objects: circles following waypoints
      - {radius: 0.25, waypoints: [[x, y], ...], speed: 1.2, start_time: 2.5, loop: false,
         edge_detection: 0.9}      # optional: chance of an echo at the beam's edge
    route: [[x, y], ...]            # optional: a known collision-free route start -> goal

``surface`` matters for the sonar: a *smooth* surface is a mirror to ultrasound and
returns no echo (or a longer multipath echo) when hit beyond the critical angle; a
*rough* one scatters back. ``label`` is text drawn next to the obstacle in figures.

Geometry: a polyline with ``thickness`` t > 0 is the union of one t-wide rectangle
per segment, with a disc of diameter t at each interior joint; with t = 0 it is a set
of infinitely thin segments. A moving object waits at its first waypoint until
``start_time``, then walks the waypoints at ``speed``; at the end it stays, or with
``loop`` it walks back to the first waypoint and round again.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, NamedTuple

import numpy as np
import numpy.typing as npt

from himm.sensing.poses import Pose, wrap_angle
from himm.simulation.geometry import point_distances, polygon_area, polygon_is_simple, sample_polyline

FloatArray = npt.NDArray[np.float64]
Point = tuple[float, float]

SMOOTH = "smooth"
ROUGH = "rough"
SURFACES = (SMOOTH, ROUGH)
OBSTACLE_TYPES = ("polyline", "polygon", "box", "circle")


class CourseError(ValueError):
    """A course description is invalid; the message starts with the field's path."""


class Bounds(NamedTuple):
    """The world's extent [m]."""

    xmin: float
    ymin: float
    xmax: float
    ymax: float

    @property
    def width(self) -> float:
        return self.xmax - self.xmin

    @property
    def height(self) -> float:
        return self.ymax - self.ymin

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies inside, at least ``margin`` from every side."""
        return self.xmin + margin <= x <= self.xmax - margin and self.ymin + margin <= y <= self.ymax - margin


# ---------------------------------------------------------------------- obstacles
@dataclass(frozen=True)
class Polyline:
    """A wall or partition: a polyline with a thickness [m] (0 = infinitely thin)."""

    points: tuple[Point, ...]
    thickness: float = 0.0
    closed: bool = False
    surface: str = ROUGH
    name: str = ""
    label: str = ""
    kind: ClassVar[str] = "polyline"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "type": "polyline",
            "points": [list(p) for p in self.points],
            "thickness": self.thickness,
        }
        if self.closed:
            out["closed"] = True
        return _common_fields(self, out)


@dataclass(frozen=True)
class Polygon:
    """A solid polygon (a box, a cabinet, ...): vertices in order, closed implicitly."""

    points: tuple[Point, ...]
    surface: str = ROUGH
    name: str = ""
    label: str = ""
    kind: ClassVar[str] = "polygon"

    def to_dict(self) -> dict[str, Any]:
        return _common_fields(self, {"type": "polygon", "points": [list(p) for p in self.points]})


@dataclass(frozen=True)
class Circle:
    """A solid disc (a pole, a pipe, a bin)."""

    center: Point
    radius: float
    surface: str = ROUGH
    name: str = ""
    label: str = ""
    kind: ClassVar[str] = "circle"

    def to_dict(self) -> dict[str, Any]:
        return _common_fields(self, {"type": "circle", "center": list(self.center), "radius": self.radius})


StaticObstacle = Polyline | Polygon | Circle


def _common_fields(obstacle: Any, out: dict[str, Any]) -> dict[str, Any]:
    out["surface"] = obstacle.surface
    if obstacle.name:
        out["name"] = obstacle.name
    if obstacle.label:
        out["label"] = obstacle.label
    return out


@dataclass(frozen=True)
class MovingObject:
    """A circle of ``radius`` [m] walking its waypoints at ``speed`` [m/s] from ``start_time`` [s].

    ``edge_detection`` is the chance that it echoes when it lies at the very edge of a
    sonar beam (None: the sonar's own value, :class:`himm.simulation.sonar.SonarParams`).
    A walking person is a large, diffuse reflector that fills the main lobe, so it
    echoes across the whole beam: people in the bundled courses use 0.9.
    """

    waypoints: tuple[Point, ...]
    radius: float
    speed: float
    start_time: float = 0.0
    loop: bool = False
    surface: str = ROUGH
    name: str = ""
    label: str = ""
    edge_detection: float | None = None
    _path: FloatArray = field(init=False, repr=False, compare=False)
    _cum: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        path = np.asarray(self.waypoints, dtype=np.float64).reshape(-1, 2)
        if self.loop and len(path) > 1 and not np.array_equal(path[0], path[-1]):
            path = np.vstack([path, path[:1]])
        seg = np.hypot(*np.diff(path, axis=0).T) if len(path) > 1 else np.zeros(0)
        object.__setattr__(self, "_path", path)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    @property
    def path(self) -> FloatArray:
        """The points walked through in turn (n, 2) [m]: the waypoints, and the first again
        at the end when looping."""
        return self._path

    @property
    def path_cumulative(self) -> FloatArray:
        """Length [m] of the path up to each of its points (n,)."""
        return self._cum

    @property
    def path_length(self) -> float:
        """Length of one pass along the waypoints (one lap when looping) [m]."""
        return float(self._cum[-1])

    def positions(self, t: npt.ArrayLike) -> FloatArray:
        """Centre (x, y) [m] at each time in ``t`` [s], shape (n, 2)."""
        tt = np.atleast_1d(np.asarray(t, dtype=np.float64))
        length = self._cum[-1]
        if length <= 0.0 or self.speed <= 0.0:
            return np.broadcast_to(self._path[0], (tt.size, 2)).copy()
        s = np.maximum(tt - self.start_time, 0.0) * self.speed
        s = np.mod(s, length) if self.loop else np.minimum(s, length)
        k = np.clip(np.searchsorted(self._cum, s, side="right") - 1, 0, len(self._path) - 2)
        seg_len = self._cum[k + 1] - self._cum[k]
        frac = np.where(seg_len > 0, (s - self._cum[k]) / np.where(seg_len > 0, seg_len, 1.0), 0.0)
        a, b = self._path[k], self._path[k + 1]
        return a + frac[:, None] * (b - a)

    def position(self, t: float) -> Point:
        """Centre (x, y) [m] at time t [s]."""
        p = self.positions([t])[0]
        return float(p[0]), float(p[1])

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "radius": self.radius,
            "waypoints": [list(p) for p in self.waypoints],
            "speed": self.speed,
            "start_time": self.start_time,
        }
        if self.loop:
            out["loop"] = True
        if self.edge_detection is not None:
            out["edge_detection"] = self.edge_detection
        return _common_fields(self, out)


# ---------------------------------------------------------------------- compiled geometry
@dataclass(frozen=True, eq=False)
class Primitives:
    """Static obstacles compiled into segments and circles (see :mod:`himm.simulation.geometry`).

    ``segment_owner[j]`` / ``circle_owner[k]`` index ``Course.static_obstacles``;
    ``segment_loop[j]`` is the closed loop (polygon or wall rectangle) edge j bounds,
    or -1 for an open thin segment.
    """

    segments: FloatArray
    segment_smooth: npt.NDArray[np.bool_]
    segment_owner: npt.NDArray[np.int64]
    segment_loop: npt.NDArray[np.int64]
    n_loops: int
    circles: FloatArray
    circle_smooth: npt.NDArray[np.bool_]
    circle_owner: npt.NDArray[np.int64]

    @property
    def count(self) -> int:
        return int(self.segments.shape[0] + self.circles.shape[0])

    def owner_of(self, index: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Obstacle index of primitive indices from :func:`~himm.simulation.geometry.point_distances`
        (-1 stays)."""
        idx = np.asarray(index, dtype=np.int64)
        owners = np.concatenate([self.segment_owner, self.circle_owner, [-1]])
        return owners[np.where(idx < 0, owners.size - 1, idx)]

    def distances(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[FloatArray, npt.NDArray[np.int64]]:
        """Distance [m] from each point to the nearest obstacle surface (0 inside) and its owner."""
        d, idx = point_distances(x, y, self.segments, self.segment_loop, self.n_loops, self.circles)
        return d, self.owner_of(idx)


def compile_obstacles(obstacles: Sequence[StaticObstacle]) -> Primitives:
    """Compile static obstacles into :class:`Primitives`."""
    segs: list[tuple[float, float, float, float]] = []
    seg_smooth: list[bool] = []
    seg_owner: list[int] = []
    seg_loop: list[int] = []
    circles: list[tuple[float, float, float]] = []
    circ_smooth: list[bool] = []
    circ_owner: list[int] = []
    n_loops = 0

    def add_loop(points: FloatArray, owner: int, smooth: bool) -> None:
        nonlocal n_loops
        for a, b in zip(points, np.roll(points, -1, axis=0), strict=True):
            segs.append((float(a[0]), float(a[1]), float(b[0]), float(b[1])))
            seg_smooth.append(smooth)
            seg_owner.append(owner)
            seg_loop.append(n_loops)
        n_loops += 1

    for owner, ob in enumerate(obstacles):
        smooth = ob.surface == SMOOTH
        if isinstance(ob, Circle):
            circles.append((ob.center[0], ob.center[1], ob.radius))
            circ_smooth.append(smooth)
            circ_owner.append(owner)
        elif isinstance(ob, Polygon):
            add_loop(np.asarray(ob.points, dtype=np.float64), owner, smooth)
        else:
            pts = np.asarray(ob.points, dtype=np.float64)
            if ob.closed:
                pts = np.vstack([pts, pts[:1]])
            half = ob.thickness / 2.0
            for a, b in zip(pts[:-1], pts[1:], strict=True):
                if half > 0.0:
                    e = b - a
                    n = np.array([-e[1], e[0]]) / float(np.hypot(*e)) * half
                    add_loop(np.array([a + n, b + n, b - n, a - n]), owner, smooth)
                else:
                    segs.append((float(a[0]), float(a[1]), float(b[0]), float(b[1])))
                    seg_smooth.append(smooth)
                    seg_owner.append(owner)
                    seg_loop.append(-1)
            if half > 0.0:
                joints = pts[1:-1] if not ob.closed else pts[:-1]
                for j in joints:
                    circles.append((float(j[0]), float(j[1]), half))
                    circ_smooth.append(smooth)
                    circ_owner.append(owner)
    return Primitives(
        segments=np.array(segs, dtype=np.float64).reshape(-1, 4),
        segment_smooth=np.array(seg_smooth, dtype=np.bool_),
        segment_owner=np.array(seg_owner, dtype=np.int64),
        segment_loop=np.array(seg_loop, dtype=np.int64),
        n_loops=n_loops,
        circles=np.array(circles, dtype=np.float64).reshape(-1, 3),
        circle_smooth=np.array(circ_smooth, dtype=np.bool_),
        circle_owner=np.array(circ_owner, dtype=np.int64),
    )


def obstacle_name(obstacle: StaticObstacle | MovingObject, index: int) -> str:
    """A readable name: the obstacle's own, or its kind and index."""
    if obstacle.name:
        return obstacle.name
    if isinstance(obstacle, MovingObject):
        return f"moving[{index}]"
    return f"obstacles[{index}] ({obstacle.kind})"


# ---------------------------------------------------------------------- the course
@dataclass(frozen=True, eq=False)
class Course:
    """An obstacle course; build one with :meth:`from_dict` (validated)."""

    name: str
    bounds: Bounds
    start: Pose
    goal: Point
    static_obstacles: tuple[StaticObstacle, ...] = ()
    moving_objects: tuple[MovingObject, ...] = ()
    description: str = ""
    route: tuple[Point, ...] | None = None

    @cached_property
    def primitives(self) -> Primitives:
        """The static obstacles compiled for distance queries and the sonar."""
        return compile_obstacles(self.static_obstacles)

    # ---------------------------------------------------------------- queries
    def static_distance(self, x: npt.ArrayLike, y: npt.ArrayLike) -> FloatArray:
        """Distance [m] from each point to the nearest static obstacle surface (0 inside one)."""
        return self.primitives.distances(x, y)[0]

    def moving_positions(self, t: npt.ArrayLike) -> FloatArray:
        """Centres of the moving objects: (k, 2) for a scalar t [s], (n, k, 2) for n times."""
        tt = np.asarray(t, dtype=np.float64)
        times = np.atleast_1d(tt)
        out = np.empty((times.size, len(self.moving_objects), 2), dtype=np.float64)
        for q, mo in enumerate(self.moving_objects):
            out[:, q, :] = mo.positions(times)
        return out[0] if tt.ndim == 0 else out

    def moving_radii(self) -> FloatArray:
        """Radius of each moving object [m]."""
        return np.array([mo.radius for mo in self.moving_objects], dtype=np.float64)

    def truth_segments(self, circle_sides: int = 64) -> FloatArray:
        """Every static obstacle boundary as segments (m, 4) [m]; circles as polygons.

        Includes pieces of boundary hidden inside an overlapping neighbour (wall joints);
        :meth:`boundary_points` leaves those out.
        """
        prim = self.primitives
        parts = [prim.segments]
        for cx, cy, r in prim.circles:
            a = np.linspace(0.0, 2.0 * math.pi, circle_sides + 1)
            px, py = cx + r * np.cos(a), cy + r * np.sin(a)
            parts.append(np.column_stack([px[:-1], py[:-1], px[1:], py[1:]]))
        return np.vstack(parts) if parts else np.zeros((0, 4))

    def boundary_points(self, spacing: float = 0.01) -> FloatArray:
        """Points every ``spacing`` m (or closer) along the outer boundary of the static obstacles.

        Ground truth for map metrics (e.g. the distance from a filled cell to the
        nearest real obstacle boundary). Points buried inside another obstacle's
        solid (overlapping wall rectangles at joints) are dropped.
        """
        if spacing <= 0:
            raise ValueError(f"spacing must be a positive number of metres, got {spacing}")
        prim = self.primitives
        pts, loops, circ = [], [], []
        for j, (x0, y0, x1, y1) in enumerate(prim.segments):
            p = sample_polyline(np.array([[x0, y0], [x1, y1]]), spacing)
            pts.append(p)
            loops.append(np.full(len(p), prim.segment_loop[j]))
            circ.append(np.full(len(p), -1))
        for k, (cx, cy, r) in enumerate(prim.circles):
            n = max(8, math.ceil(2.0 * math.pi * r / spacing))
            a = np.arange(n) * (2.0 * math.pi / n)
            pts.append(np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)]))
            loops.append(np.full(n, -1))
            circ.append(np.full(n, k))
        if not pts:
            return np.zeros((0, 2))
        p = np.vstack(pts)
        own_loop = np.concatenate(loops)
        own_circle = np.concatenate(circ)
        keep = np.ones(len(p), dtype=bool)
        eps = 1e-6
        for loop in range(prim.n_loops):
            edges = prim.segments[prim.segment_loop == loop]
            others = own_loop != loop
            open_edges = np.full(len(edges), -1, np.int64)  # distance to the edges, not 0 inside
            d, _ = point_distances(p[:, 0], p[:, 1], edges, open_edges, 0, np.zeros((0, 3)))
            inside = _inside_loop(p, edges)
            keep &= ~(others & inside & (d > eps))
        for k, (cx, cy, r) in enumerate(prim.circles):
            inside = np.hypot(p[:, 0] - cx, p[:, 1] - cy) < r - eps
            keep &= ~((own_circle != k) & inside)
        return p[keep]

    # ---------------------------------------------------------------- (de)serialisation
    @classmethod
    def from_dict(cls, data: Any, name: str | None = None) -> Course:
        """Validate a course description (see the module docstring) and build the course."""
        return _parse_course(data, name)

    def to_dict(self) -> dict[str, Any]:
        """The course as a plain dict that :meth:`from_dict` reads back."""
        out: dict[str, Any] = {
            "name": self.name,
            "description": self.description,
            "bounds": list(self.bounds),
            "start": {"x": self.start.x, "y": self.start.y, "yaw_deg": math.degrees(self.start.yaw)},
            "goal": list(self.goal),
            "obstacles": [ob.to_dict() for ob in self.static_obstacles],
            "moving": [mo.to_dict() for mo in self.moving_objects],
        }
        if self.route is not None:
            out["route"] = [list(p) for p in self.route]
        return out

    def summary(self) -> dict[str, Any]:
        """One line of facts for listings."""
        return {
            "name": self.name,
            "size_m": [round(self.bounds.width, 2), round(self.bounds.height, 2)],
            "obstacles": len(self.static_obstacles),
            "primitives": self.primitives.count,
            "moving_objects": len(self.moving_objects),
            "start": [round(self.start.x, 3), round(self.start.y, 3), round(math.degrees(self.start.yaw), 1)],
            "goal": [round(self.goal[0], 3), round(self.goal[1], 3)],
            "description": self.description,
        }


def _inside_loop(p: FloatArray, edges: FloatArray) -> npt.NDArray[np.bool_]:
    """Even-odd test of points (n, 2) against one closed loop of edges (m, 4)."""
    x, y = p[:, 0:1], p[:, 1:2]
    x0, y0, x1, y1 = (edges[None, :, k] for k in range(4))
    straddle = (y0 > y) != (y1 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
    return (np.sum(straddle & (x < xc), axis=1) % 2) == 1


# ---------------------------------------------------------------------- validation
_METRES = "a number of metres"


def _at(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _fail(path: str, expected: str, got: Any) -> CourseError:
    return CourseError(f"{path}: expected {expected}, got {got!r}")


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _number(
    value: Any, path: str, what: str = _METRES, *, positive: bool = False, nonnegative: bool = False
) -> float:
    if positive:
        expected = f"a positive {what[2:] if what.startswith('a ') else what}"
    elif nonnegative:
        expected = f"a non-negative {what[2:] if what.startswith('a ') else what}"
    else:
        expected = what
    if not _is_number(value) or (positive and value <= 0) or (nonnegative and value < 0):
        raise _fail(path, expected, value)
    return float(value)


def _mapping(
    value: Any, path: str, required: Sequence[str], optional: Sequence[str], what: str = "a mapping"
) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _fail(path or "course", what, value)
    allowed = list(required) + list(optional)
    for key in value:
        if key not in allowed:
            raise CourseError(f"{_at(path, str(key))}: unknown field; expected one of: {', '.join(allowed)}")
    for key in required:
        if key not in value:
            raise CourseError(f"{_at(path, key)}: missing (required)")
    return value


def _point(value: Any, path: str) -> Point:
    if isinstance(value, Mapping):
        m = _mapping(value, path, ("x", "y"), (), "a point [x, y] in metres")
        return _number(m["x"], _at(path, "x")), _number(m["y"], _at(path, "y"))
    if (
        not isinstance(value, Sequence)
        or isinstance(value, str)
        or len(value) != 2
        or not all(_is_number(v) for v in value)
    ):
        raise _fail(path, "a point [x, y] in metres", value)
    return float(value[0]), float(value[1])


def _points(value: Any, path: str, at_least: int) -> tuple[Point, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) < at_least:
        raise _fail(path, f"a list of at least {at_least} points [x, y] in metres", value)
    return tuple(_point(v, _at(path, i)) for i, v in enumerate(value))


def _text(value: Any, path: str) -> str:
    if not isinstance(value, str):
        raise _fail(path, "a string", value)
    return value


def _flag(value: Any, path: str) -> bool:
    if not isinstance(value, bool):
        raise _fail(path, "true or false", value)
    return value


def _surface(value: Any, path: str) -> str:
    if value not in SURFACES:
        raise _fail(path, "smooth or rough", value)
    return str(value)


def _distinct_consecutive(points: tuple[Point, ...], path: str) -> None:
    for i in range(1, len(points)):
        if points[i] == points[i - 1]:
            raise _fail(_at(path, i), f"a point different from {_at(path, i - 1)}", list(points[i]))


def _parse_obstacle(value: Any, path: str) -> StaticObstacle:
    if not isinstance(value, Mapping):
        raise _fail(path, "a mapping with a type (" + ", ".join(OBSTACLE_TYPES) + ")", value)
    kind = value.get("type")
    common = ("surface", "name", "label")
    if kind not in OBSTACLE_TYPES:
        raise _fail(_at(path, "type"), "one of " + ", ".join(OBSTACLE_TYPES), kind)
    if kind == "polyline":
        m = _mapping(value, path, ("type", "points"), ("thickness", "closed", *common))
        closed = _flag(m.get("closed", False), _at(path, "closed"))
        pts = _points(m["points"], _at(path, "points"), 3 if closed else 2)
        _distinct_consecutive(pts, _at(path, "points"))
        thickness = _number(m.get("thickness", 0.0), _at(path, "thickness"), nonnegative=True)
        return Polyline(pts, thickness, closed, *_common(m, path))
    if kind == "polygon":
        m = _mapping(value, path, ("type", "points"), common)
        pts = _points(m["points"], _at(path, "points"), 3)
        _check_polygon(pts, _at(path, "points"))
        return Polygon(pts, *_common(m, path))
    if kind == "box":
        m = _mapping(value, path, ("type", "center", "size"), ("angle_deg", *common))
        cx, cy = _point(m["center"], _at(path, "center"))
        size = m["size"]
        if (
            not isinstance(size, Sequence)
            or isinstance(size, str)
            or len(size) != 2
            or not all(_is_number(v) and v > 0 for v in size)
        ):
            raise _fail(_at(path, "size"), "[width, height], two positive numbers of metres", size)
        angle = math.radians(_number(m.get("angle_deg", 0.0), _at(path, "angle_deg"), "a number of degrees"))
        return Polygon(box_points((cx, cy), (float(size[0]), float(size[1])), angle), *_common(m, path))
    m = _mapping(value, path, ("type", "center", "radius"), common)
    center = _point(m["center"], _at(path, "center"))
    radius = _number(m["radius"], _at(path, "radius"), positive=True)
    return Circle(center, radius, *_common(m, path))


def _common(m: Mapping[str, Any], path: str) -> tuple[str, str, str]:
    return (
        _surface(m.get("surface", ROUGH), _at(path, "surface")),
        _text(m.get("name", ""), _at(path, "name")),
        _text(m.get("label", ""), _at(path, "label")),
    )


def _check_polygon(pts: tuple[Point, ...], path: str) -> None:
    arr = np.asarray(pts, dtype=np.float64)
    if abs(polygon_area(arr)) < 1e-9:
        raise _fail(path, "a polygon with a non-zero area", [list(p) for p in pts])
    if not polygon_is_simple(arr):
        raise _fail(path, "a simple polygon (no edges crossing)", [list(p) for p in pts])


def box_points(center: Point, size: tuple[float, float], angle: float = 0.0) -> tuple[Point, ...]:
    """Corners (counter-clockwise) of a w x h rectangle centred at ``center``, turned by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    hw, hh = size[0] / 2.0, size[1] / 2.0
    out = []
    for dx, dy in ((-hw, -hh), (hw, -hh), (hw, hh), (-hw, hh)):
        out.append((center[0] + c * dx - s * dy, center[1] + s * dx + c * dy))
    return tuple(out)


def _parse_moving(value: Any, path: str) -> MovingObject:
    optional = ("speed", "start_time", "loop", "surface", "name", "label", "edge_detection")
    m = _mapping(value, path, ("radius", "waypoints"), optional)
    radius = _number(m["radius"], _at(path, "radius"), positive=True)
    pts = _points(m["waypoints"], _at(path, "waypoints"), 1)
    _distinct_consecutive(pts, _at(path, "waypoints"))
    if len(pts) > 1:
        if "speed" not in m:
            raise CourseError(f"{_at(path, 'speed')}: missing (required with more than one waypoint)")
        speed = _number(m["speed"], _at(path, "speed"), "a number of m/s", positive=True)
    else:
        speed = _number(m.get("speed", 0.0), _at(path, "speed"), "a number of m/s", nonnegative=True)
    start_time = _number(
        m.get("start_time", 0.0), _at(path, "start_time"), "a number of seconds", nonnegative=True
    )
    loop = _flag(m.get("loop", False), _at(path, "loop"))
    edge = None
    if "edge_detection" in m:
        edge = _number(m["edge_detection"], _at(path, "edge_detection"), "a probability in [0, 1]")
        if not 0.0 <= edge <= 1.0:
            raise _fail(_at(path, "edge_detection"), "a probability in [0, 1]", m["edge_detection"])
    return MovingObject(pts, radius, speed, start_time, loop, *_common(m, path), edge_detection=edge)


def _parse_course(data: Any, name: str | None) -> Course:
    top = _mapping(
        data,
        "",
        ("bounds", "start", "goal"),
        ("name", "description", "obstacles", "moving", "route"),
        "a mapping (the course)",
    )
    course_name = _text(top["name"], "name") if "name" in top else (name or "")
    if not course_name:
        raise CourseError("name: missing (required when the course has no file name)")
    description = _text(top.get("description", ""), "description")

    b = top["bounds"]
    if (
        not isinstance(b, Sequence)
        or isinstance(b, str)
        or len(b) != 4
        or not all(_is_number(v) for v in b)
        or not (b[0] < b[2] and b[1] < b[3])
    ):
        raise _fail("bounds", "[xmin, ymin, xmax, ymax] in metres with xmin < xmax and ymin < ymax", b)
    bounds = Bounds(*(float(v) for v in b))

    s = _mapping(top["start"], "start", ("x", "y"), ("yaw", "yaw_deg"), "a mapping {x, y, yaw_deg}")
    if "yaw" in s and "yaw_deg" in s:
        raise CourseError("start: expected one of yaw (radians) or yaw_deg (degrees), got both")
    if "yaw_deg" in s:
        yaw = math.radians(_number(s["yaw_deg"], "start.yaw_deg", "a number of degrees"))
    else:
        yaw = _number(s.get("yaw", 0.0), "start.yaw", "a number of radians")
    start = Pose(_number(s["x"], "start.x"), _number(s["y"], "start.y"), float(wrap_angle(yaw)))
    goal = _point(top["goal"], "goal")

    raw_obstacles = top.get("obstacles") or []
    if not isinstance(raw_obstacles, Sequence) or isinstance(raw_obstacles, str):
        raise _fail("obstacles", "a list of obstacles", raw_obstacles)
    obstacles = tuple(_parse_obstacle(v, _at("obstacles", i)) for i, v in enumerate(raw_obstacles))
    raw_moving = top.get("moving") or []
    if not isinstance(raw_moving, Sequence) or isinstance(raw_moving, str):
        raise _fail("moving", "a list of moving objects", raw_moving)
    moving = tuple(_parse_moving(v, _at("moving", i)) for i, v in enumerate(raw_moving))
    route = _points(top["route"], "route", 2) if top.get("route") is not None else None

    # Everything must lie inside the bounds.
    def inside(p: Point, path: str) -> None:
        if not bounds.contains(*p):
            raise _fail(path, f"a point inside the bounds {list(bounds)}", list(p))

    inside((start.x, start.y), "start")
    inside(goal, "goal")
    for i, ob in enumerate(obstacles):
        if isinstance(ob, Circle):
            inside(ob.center, _at(_at("obstacles", i), "center"))
        else:
            for k, p in enumerate(ob.points):
                inside(p, _at(_at(_at("obstacles", i), "points"), k))
    for i, mo in enumerate(moving):
        for k, p in enumerate(mo.waypoints):
            inside(p, _at(_at(_at("moving", i), "waypoints"), k))
    for k, p in enumerate(route or ()):
        inside(p, _at("route", k))

    course = Course(course_name, bounds, start, goal, obstacles, moving, description, route)
    prim = course.primitives
    for label, (x, y) in (("start", (start.x, start.y)), ("goal", goal)):
        d, owner = prim.distances([x], [y])
        if d[0] <= 0.0:
            raise CourseError(
                f"{label}: expected a point outside every obstacle, got one inside "
                f"{obstacle_name(obstacles[int(owner[0])], int(owner[0]))}"
            )
    if route is not None:
        if math.dist(route[0], (start.x, start.y)) > 1e-6 or math.dist(route[-1], goal) > 1e-6:
            raise _fail(
                "route",
                "a polyline from the start to the goal",
                f"one from {list(route[0])} to {list(route[-1])}",
            )
    return course
