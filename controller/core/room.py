"""The physical room: walkable polygon, obstacles and the steer-to-center target.

Frame ``P`` (docs/architecture.md, "Frames and units"): the tracked space,
metres, z up. A room file is TOML::

    name = "lab-4x4"
    description = "4 x 4 m empty lab, origin at the centre"
    boundary = [[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]]  # either winding
    center = [0.0, 0.0]          # optional, see below
    [[obstacles]]                # optional, any number
    name = "pillar"
    polygon = [[0.5, 0.5], [1.0, 0.5], [1.0, 1.0], [0.5, 1.0]]

The *walkable area* is the inside of ``boundary`` minus every obstacle.
Obstacles must lie strictly inside the boundary and must not touch each
other; polygons must be simple (no self-intersection) with non-zero area.

``center`` is the point steer-to-center steers to. When absent it is the
*pole of inaccessibility*: the walkable point farthest from every wall,
found on a grid at load time (65 samples across the larger extent, then
three 9 x 9 refinements each 4x finer, so about extent/4000 precise). For an
L-shaped room the centroid sits near the inner corner; the pole does not.

Hot path: :meth:`Room.contains`, :meth:`Room.signed_distance`,
:meth:`Room.nearest_wall_point` and :meth:`Room.clamp_inside` run several
times per 90 Hz tick in a simulator meant to run 500x real time, so they
loop over precomputed edge tuples with plain floats (numpy's per-call
overhead is ~1 µs per operation). Measured with ``timeit`` on the 4-edge
``lab-4x4`` (Python 3.11, x86_64, best of 5 x 100k calls): ``contains``
0.3 µs, ``signed_distance`` 0.8 µs, ``nearest_wall_point`` 1.5 µs,
``clamp_inside`` 1.0 µs for a point already inside by the margin, 3.5 µs
for one pushed off a wall, 13 µs for one in a corner (the exact search).
Cost grows linearly with the number of edges (the corner search cubically).
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from controller.core.assets import resolve_asset
from controller.core.errors import InputError
from controller.core.mathfns import hypot

__all__ = [
    "Obstacle",
    "Room",
    "RoomError",
    "load_room",
    "room_from_dict",
    "room_from_outline",
    "room_from_toml",
    "room_outline",
]

Point = tuple[float, float]
Polygon = tuple[Point, ...]

MAX_COORDINATE_M: Final = 1000.0
"""Room coordinates beyond this are refused: tracked positions beyond it are refused too
(``controller.io.payloads.MAX_ABS_POSITION_M``), and far larger values overflow the
geometry (a 1e308 m square's centre came out on its wall)."""

_CLAMP_SLACK_M = 1e-9
"""Extra push so the clamped point is inside by the margin despite rounding."""


class RoomError(InputError):
    """A room file or mapping is invalid. The message starts with the file path."""


@dataclass(frozen=True, slots=True)
class Obstacle:
    """A named obstacle footprint in frame ``P``; ``polygon`` is CCW, metres."""

    name: str
    polygon: Polygon


@dataclass(frozen=True, slots=True)
class Room:
    """A physical room in frame ``P`` (metres). Build it with :func:`room_from_dict`
    or :func:`load_room`, which validate; the constructor only normalises winding.

    ``boundary`` is CCW. ``bounds`` is ``(xmin, ymin, xmax, ymax)`` of the
    boundary; ``area_m2`` the walkable area (boundary minus obstacles).
    """

    name: str
    boundary: Polygon
    obstacles: tuple[Obstacle, ...]
    center_xy: Point
    source: str = "<inline>"
    description: str = ""
    bounds: tuple[float, float, float, float] = field(init=False, compare=False)
    area_m2: float = field(init=False, compare=False)
    # One tuple per edge of every ring, oriented so the walkable side is on the
    # left: (ax, ay, ex, ey, 1/|e|^2, ex/ey or 0, inward normal nx, ny, by). ``by`` is
    # kept because ay + ey need not round to it, and the crossing test must agree
    # between the two edges that share a vertex.
    _edges: tuple[tuple[float, ...], ...] = field(init=False, repr=False, compare=False)
    # Reflex corners of the walkable area (the walls turn right there, seen with
    # the walkable side on the left): the eroded area is rounded about them.
    _reflex: tuple[Point, ...] = field(init=False, repr=False, compare=False)
    # max_clearance_m(), computed on first use (NaN until then).
    _clearance: list[float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        boundary = _ccw(self.boundary)
        obstacles = tuple(Obstacle(o.name, _ccw(o.polygon)) for o in self.obstacles)
        xs = [p[0] for p in boundary]
        ys = [p[1] for p in boundary]
        rings = [boundary] + [tuple(reversed(o.polygon)) for o in obstacles]
        edges = []
        reflex = []
        for ring in rings:
            for i, (ax, ay) in enumerate(ring):
                if _cross(ring[i - 1], (ax, ay), ring[(i + 1) % len(ring)]) < 0.0:
                    reflex.append((ax, ay))
                bx, by = ring[(i + 1) % len(ring)]
                ex, ey = bx - ax, by - ay
                l2 = ex * ex + ey * ey
                length = math.sqrt(l2)
                ex_ey = ex / ey if ey else 0.0
                edges.append((ax, ay, ex, ey, 1.0 / l2, ex_ey, -ey / length, ex / length, by))
        area = _signed_area(boundary) - sum(_signed_area(o.polygon) for o in obstacles)
        object.__setattr__(self, "boundary", boundary)
        object.__setattr__(self, "obstacles", obstacles)
        object.__setattr__(self, "center_xy", (float(self.center_xy[0]), float(self.center_xy[1])))
        object.__setattr__(self, "bounds", (min(xs), min(ys), max(xs), max(ys)))
        object.__setattr__(self, "area_m2", area)
        object.__setattr__(self, "_edges", tuple(edges))
        object.__setattr__(self, "_reflex", tuple(reflex))
        object.__setattr__(self, "_clearance", [math.nan])

    def max_clearance_m(self) -> float:
        """The largest distance from every wall and obstacle that any walkable point has
        (the radius of the largest circle that fits; half the room's width for a
        rectangle), in metres; found by grid search to about 1/4000 of the room's size."""
        if math.isnan(self._clearance[0]):
            self._clearance[0] = self.signed_distance(*_pole_of_inaccessibility(self))
        return self._clearance[0]

    def check_fits(self, reset_buffer_m: float) -> None:
        """Refuse a room in which no point is farther than ``reset_buffer_m`` from a wall:
        less than twice the reset buffer across, every step there would start a reset.
        Raises :class:`RoomError` naming the room, its width and the buffer."""
        clearance = self.max_clearance_m()
        if clearance <= reset_buffer_m:
            raise RoomError(
                f"{self.source}: room {self.name!r} is too small for the reset buffer "
                f"({reset_buffer_m:g} m): no point in it is more than {clearance:.2f} m from a "
                f"wall, so it is {2.0 * clearance:.2f} m across where it needs more than "
                f"twice the buffer ({2.0 * reset_buffer_m:g} m)"
            )

    def contains(self, x_m: float, y_m: float) -> bool:
        """Whether the point is inside the boundary and outside every obstacle."""
        inside = False
        for ax, ay, _ex, _ey, _il, ex_ey, _nx, _ny, by in self._edges:
            if ((ay > y_m) != (by > y_m)) and x_m < ax + (y_m - ay) * ex_ey:
                inside = not inside
        return inside

    @property
    def convex(self) -> bool:
        """True when the walkable area is convex (a convex boundary, no obstacles)."""
        return not self._reflex

    def segment_clear(
        self, ax_m: float, ay_m: float, bx_m: float, by_m: float, margin_m: float
    ) -> bool:
        """Whether every point of the segment a-b is inside the walkable area by ``margin_m``.

        In a convex room the endpoints decide (the eroded area is convex too);
        otherwise the segment is sampled every 5 cm, which is exact to within
        that spacing near a reflex corner.
        """
        if self.signed_distance(ax_m, ay_m) < margin_m:
            return False
        if self.signed_distance(bx_m, by_m) < margin_m:
            return False
        if not self._reflex:
            return True
        steps = int(hypot(bx_m - ax_m, by_m - ay_m) / 0.05)
        for i in range(1, steps):
            f = i / steps
            if self.signed_distance(ax_m + (bx_m - ax_m) * f, ay_m + (by_m - ay_m) * f) < margin_m:
                return False
        return True

    def signed_distance(self, x_m: float, y_m: float) -> float:
        """Distance (m) to the nearest wall or obstacle edge: > 0 walkable, < 0 outside."""
        inside = False
        best = math.inf
        for ax, ay, ex, ey, il, ex_ey, _nx, _ny, by in self._edges:
            dx = x_m - ax
            dy = y_m - ay
            if ((ay > y_m) != (by > y_m)) and dx < dy * ex_ey:
                inside = not inside
            t = (dx * ex + dy * ey) * il
            if t <= 0.0:
                d2 = dx * dx + dy * dy
            elif t >= 1.0:
                qx = dx - ex
                qy = dy - ey
                d2 = qx * qx + qy * qy
            else:
                qx = dx - t * ex
                qy = dy - t * ey
                d2 = qx * qx + qy * qy
            if d2 < best:  # noqa: PLR1730 (a builtin call costs more in this hot loop)
                best = d2
        d = math.sqrt(best)
        return d if inside else -d

    def _nearest(self, x_m: float, y_m: float) -> tuple[float, float, float, bool, int]:
        """(px, py, unsigned distance, inside, edge index) of the nearest edge point."""
        inside = False
        best = math.inf
        best_px = best_py = 0.0
        best_i = 0
        for i, (ax, ay, ex, ey, il, ex_ey, _nx, _ny, by) in enumerate(self._edges):
            dx = x_m - ax
            dy = y_m - ay
            if ((ay > y_m) != (by > y_m)) and dx < dy * ex_ey:
                inside = not inside
            t = (dx * ex + dy * ey) * il
            t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
            px = ax + t * ex
            py = ay + t * ey
            d2 = (x_m - px) ** 2 + (y_m - py) ** 2
            if d2 < best:
                best, best_px, best_py, best_i = d2, px, py, i
        return best_px, best_py, math.sqrt(best), inside, best_i

    def nearest_wall_point(self, x_m: float, y_m: float) -> tuple[float, float, float]:
        """``(px, py, distance_m)``: nearest point on any boundary or obstacle edge."""
        px, py, d, _inside, _i = self._nearest(x_m, y_m)
        return px, py, d

    def clamp_inside(self, x_m: float, y_m: float, margin_m: float) -> Point:
        """The point itself if it is walkable by at least ``margin_m``, else the
        nearest point that is (used to keep the robot's goal inside the room).

        First one push along the signed-distance gradient by the missing
        clearance: signed distance is 1-Lipschitz, so when that lands inside
        by the margin it is the nearest such point (the common case next to
        one wall). Otherwise (corners, narrow gaps) the nearest point lies
        where two offset walls meet, so every such candidate is checked
        (offset edge lines, and circles of radius ``margin_m`` about reflex
        corners): exact, at O(edges^3) cost. If no point has that clearance
        the result is ``center_xy``, the most inside point there is.
        """
        sd = self.signed_distance(x_m, y_m)
        if sd >= margin_m:
            return (x_m, y_m)
        px, py, d, inside, i = self._nearest(x_m, y_m)
        sd = d if inside else -d
        if d > 1e-9:
            gx = (x_m - px) / d
            gy = (y_m - py) / d
            if not inside:
                gx, gy = -gx, -gy
        else:
            gx, gy = self._edges[i][6], self._edges[i][7]
        step = margin_m - sd + _CLAMP_SLACK_M
        x = x_m + gx * step
        y = y_m + gy * step
        if self.signed_distance(x, y) >= margin_m:
            return (x, y)
        return self._clamp_exact(x_m, y_m, margin_m)

    def _clamp_exact(self, x_m: float, y_m: float, margin_m: float) -> Point:
        m = margin_m + _CLAMP_SLACK_M
        lines = []  # offset edge lines n . q = c, n the inward unit normal
        for ax, ay, _ex, _ey, _il, _exey, nx, ny, _by in self._edges:
            lines.append((nx, ny, nx * ax + ny * ay + m))
        circles = self._reflex
        candidates: list[Point] = []
        for nx, ny, c in lines:
            t = c - nx * x_m - ny * y_m
            candidates.append((x_m + t * nx, y_m + t * ny))
        for vx, vy in circles:
            dx, dy = x_m - vx, y_m - vy
            r = hypot(dx, dy)
            if r > 1e-12:
                candidates.append((vx + m * dx / r, vy + m * dy / r))
        for a in range(len(lines)):
            n1x, n1y, c1 = lines[a]
            for b in range(a + 1, len(lines)):
                n2x, n2y, c2 = lines[b]
                det = n1x * n2y - n1y * n2x
                if abs(det) > 1e-12:
                    candidates.append(((c1 * n2y - c2 * n1y) / det, (n1x * c2 - n2x * c1) / det))
            for vx, vy in circles:
                t = c1 - n1x * vx - n1y * vy  # foot of the centre on the line, then +- h
                fx, fy = vx + t * n1x, vy + t * n1y
                if t * t <= m * m:
                    h = math.sqrt(m * m - t * t)
                    candidates += [(fx - h * n1y, fy + h * n1x), (fx + h * n1y, fy - h * n1x)]
        for a in range(len(circles)):
            ax, ay = circles[a]
            for b in range(a + 1, len(circles)):
                bx, by = circles[b]
                dx, dy = bx - ax, by - ay
                dd = hypot(dx, dy)
                if 1e-12 < dd <= 2.0 * m:
                    h = math.sqrt(m * m - 0.25 * dd * dd) / dd
                    mx, my = ax + 0.5 * dx, ay + 0.5 * dy
                    candidates += [(mx - h * dy, my + h * dx), (mx + h * dy, my - h * dx)]
        best = self.center_xy
        best_d2 = math.inf
        sd = self.signed_distance
        for cx, cy in candidates:
            d2 = (cx - x_m) ** 2 + (cy - y_m) ** 2
            if d2 < best_d2 and sd(cx, cy) >= margin_m:
                best, best_d2 = (cx, cy), d2
        return best


def room_outline(room: Room) -> dict[str, Any]:
    """The room's walls in P as JSON-ready lists (recording metadata, the ``status``
    topic); :func:`room_from_outline` reads it back."""
    return {
        "name": room.name,
        "boundary": [list(p) for p in room.boundary],
        "obstacles": [[list(p) for p in o.polygon] for o in room.obstacles],
        "center": list(room.center_xy),
    }


def room_from_outline(outline: Mapping[str, Any], name: str, source: str) -> Room:
    """The room of a :func:`room_outline` (from a recording or the ``status`` topic);
    ``name`` if the outline has none, ``source`` says where it came from (errors name
    it as ``"<source> (<name>)"``). Raises :class:`RoomError`."""
    data: dict[str, Any] = {
        "name": str(outline.get("name") or name),
        "boundary": outline["boundary"],
        "obstacles": [
            {"name": f"obstacle {i + 1}", "polygon": polygon}
            for i, polygon in enumerate(outline.get("obstacles") or [])
        ],
    }
    if outline.get("center") is not None:
        data["center"] = outline["center"]
    return room_from_dict(data, source=f"{source} ({data['name']})")


def load_room(path_or_name: str | Path) -> Room:
    """Load a room TOML file; a bare name such as ``"lab-4x4"`` means
    ``assets/rooms/lab-4x4.toml``. Raises :class:`RoomError`."""
    path = resolve_asset("rooms", path_or_name, error=RoomError)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RoomError(f"{path}: cannot read room file: {exc}") from exc
    return room_from_toml(text, source=str(path))


def room_from_toml(text: str, source: str = "<inline>") -> Room:
    """Parse and validate a room file's text. Raises :class:`RoomError` (the fuzzed entry)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RoomError(f"{source}: invalid TOML: {exc}") from exc
    return room_from_dict(data, source=source)


_KEYS = ("name", "description", "boundary", "center", "obstacles")
_OBSTACLE_KEYS = ("name", "polygon")


def room_from_dict(data: Mapping[str, Any], source: str = "<inline>") -> Room:
    """Validate a room mapping (the parsed TOML) and build the :class:`Room`.

    Errors are :class:`RoomError` starting with ``source`` and naming the key,
    e.g. ``boundary[2]`` or ``obstacles[0] ('pillar')``.
    """

    def fail(message: str) -> RoomError:
        return RoomError(f"{source}: {message}")

    if not isinstance(data, Mapping):
        raise fail(f"expected a table of room keys, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_KEYS))
    if unknown:
        raise fail(f"unknown key {unknown[0]!r} (known keys: {', '.join(_KEYS)})")
    default_name = Path(source).stem if source != "<inline>" else "room"
    name = data.get("name", default_name)
    if not isinstance(name, str) or not name:
        raise fail(f"name: expected a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail(f"description: expected a string, got {description!r}")
    if "boundary" not in data:
        raise fail("missing key 'boundary' (a list of [x, y] points in metres)")
    boundary = _polygon(data["boundary"], "boundary", fail)

    obstacles_data = data.get("obstacles", [])
    if not isinstance(obstacles_data, list):
        raise fail("obstacles: expected an array of tables ([[obstacles]])")
    obstacles: list[Obstacle] = []
    for k, item in enumerate(obstacles_data):
        where = f"obstacles[{k}]"
        if not isinstance(item, Mapping):
            raise fail(f"{where}: expected a table with 'name' and 'polygon'")
        unknown = sorted(set(item) - set(_OBSTACLE_KEYS))
        if unknown:
            raise fail(f"{where}: unknown key {unknown[0]!r} (known keys: name, polygon)")
        obstacle_name = item.get("name", f"obstacle-{k}")
        if not isinstance(obstacle_name, str) or not obstacle_name:
            raise fail(f"{where}.name: expected a non-empty string, got {obstacle_name!r}")
        where = f"obstacles[{k}] ({obstacle_name!r})"
        if "polygon" not in item:
            raise fail(f"{where}: missing key 'polygon'")
        polygon = _polygon(item["polygon"], f"{where}.polygon", fail)
        if not _ring_strictly_inside(polygon, boundary):
            raise fail(f"{where}: obstacle is not strictly inside the boundary")
        for j, other in enumerate(obstacles):
            if _rings_touch(polygon, other.polygon):
                raise fail(f"{where}: overlaps or touches obstacles[{j}] ({other.name!r})")
        obstacles.append(Obstacle(obstacle_name, polygon))

    room = Room(name, boundary, tuple(obstacles), (0.0, 0.0), source, description)
    if "center" in data:
        center = _point(data["center"], "center", fail)
        if room.signed_distance(*center) <= 0.0:
            where = next(
                (
                    f"inside obstacle {o.name!r}"
                    for o in room.obstacles
                    if _point_in_ring(*center, o.polygon)
                ),
                "outside the boundary or on a wall",
            )
            raise fail(f"center {list(center)} is outside the walkable area ({where})")
        return Room(name, boundary, tuple(obstacles), center, source, description)
    center = _pole_of_inaccessibility(room)
    found = Room(name, boundary, tuple(obstacles), center, source, description)
    found._clearance[0] = found.signed_distance(*center)  # the pole: max_clearance_m()
    return found


def _point(value: Any, where: str, fail: Any) -> Point:
    ok = (
        isinstance(value, Sequence)
        and not isinstance(value, str)
        and len(value) == 2
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        and all(-MAX_COORDINATE_M <= v <= MAX_COORDINATE_M for v in value)  # NaN fails too
    )
    if not ok:
        raise fail(
            f"{where}: expected two finite numbers [x, y] in metres, within "
            f"+/-{MAX_COORDINATE_M:g} m, got {value!r}"[:300]
        )
    return (float(value[0]), float(value[1]))


def _polygon(value: Any, where: str, fail: Any) -> Polygon:
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise fail(f"{where}: expected a list of [x, y] points, got {value!r}")
    points = [_point(p, f"{where}[{i}]", fail) for i, p in enumerate(value)]
    if len(points) > 1 and points[0] == points[-1]:
        points.pop()  # an explicitly closed ring
    if len(points) < 3:
        raise fail(f"{where}: needs at least 3 distinct points, got {len(points)}")
    n = len(points)
    for i in range(n):
        if points[i] == points[(i + 1) % n]:
            raise fail(f"{where}[{(i + 1) % n}]: repeats the previous point {list(points[i])}")
    if all(abs(_cross(points[0], points[1], p)) < 1e-9 for p in points[2:]):
        raise fail(f"{where}: polygon encloses zero area (points are collinear)")
    for i in range(n):
        a, b = points[i], points[(i + 1) % n]
        for j in range(i + 1, n):
            c, d = points[j], points[(j + 1) % n]
            if j == i + 1 or (i == 0 and j == n - 1):
                # Adjacent edges share a vertex; they only intersect elsewhere
                # when they fold back on each other.
                shared, p, q = (b, a, d) if j == i + 1 else (a, b, c)
                if _cross(shared, p, q) == 0.0 and _dot(shared, p, q) > 0.0:
                    raise fail(
                        f"{where}: edges {i} and {j} fold back on each other at {list(shared)}"
                    )
                continue
            if _segments_intersect(a, b, c, d):
                raise fail(
                    f"{where}: polygon is self-intersecting, e.g. a bow-tie (edge {i} "
                    f"{list(a)}->{list(b)} meets edge {j} {list(c)}->{list(d)})"
                )
    if abs(_signed_area(points)) < 1e-9:
        raise fail(f"{where}: polygon encloses zero area")
    return tuple(points)


def _signed_area(ring: Sequence[Point]) -> float:
    n = len(ring)
    return 0.5 * sum(
        ring[i][0] * ring[(i + 1) % n][1] - ring[(i + 1) % n][0] * ring[i][1] for i in range(n)
    )


def _ccw(ring: Sequence[Sequence[float]]) -> Polygon:
    pts = tuple((float(x), float(y)) for x, y in ring)
    return pts if _signed_area(pts) >= 0.0 else tuple(reversed(pts))


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _dot(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[0] - o[0]) + (a[1] - o[1]) * (b[1] - o[1])


def _on_segment(p: Point, a: Point, b: Point) -> bool:
    return min(a[0], b[0]) <= p[0] <= max(a[0], b[0]) and min(a[1], b[1]) <= p[1] <= max(a[1], b[1])


def _segments_intersect(a: Point, b: Point, c: Point, d: Point) -> bool:
    """Closed segments ab and cd share at least one point (touching counts)."""
    d1, d2 = _cross(c, d, a), _cross(c, d, b)
    d3, d4 = _cross(a, b, c), _cross(a, b, d)
    if ((d1 > 0) != (d2 > 0)) and d1 != 0 and d2 != 0 and ((d3 > 0) != (d4 > 0)) and d3 and d4:
        return True
    return (
        (d1 == 0 and _on_segment(a, c, d))
        or (d2 == 0 and _on_segment(b, c, d))
        or (d3 == 0 and _on_segment(c, a, b))
        or (d4 == 0 and _on_segment(d, a, b))
    )


def _point_in_ring(x: float, y: float, ring: Sequence[Point]) -> bool:
    inside = False
    n = len(ring)
    for i in range(n):
        (ax, ay), (bx, by) = ring[i], ring[(i + 1) % n]
        if (ay > y) != (by > y) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


def _edges_meet(p: Sequence[Point], q: Sequence[Point]) -> bool:
    return any(
        _segments_intersect(p[i], p[(i + 1) % len(p)], q[j], q[(j + 1) % len(q)])
        for i in range(len(p))
        for j in range(len(q))
    )


def _ring_strictly_inside(inner: Sequence[Point], outer: Sequence[Point]) -> bool:
    return not _edges_meet(inner, outer) and _point_in_ring(*inner[0], outer)


def _rings_touch(p: Sequence[Point], q: Sequence[Point]) -> bool:
    return _edges_meet(p, q) or _point_in_ring(*p[0], q) or _point_in_ring(*q[0], p)


def _pole_of_inaccessibility(room: Room) -> Point:
    """The walkable point farthest from every edge, by grid search (see module doc)."""
    xmin, ymin, xmax, ymax = room.bounds
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    h = max(xmax - xmin, ymax - ymin) / 64.0
    # Samples symmetric about the bounds centre, so symmetric rooms get their exact centre.
    nx = int((xmax - xmin) / (2.0 * h))
    ny = int((ymax - ymin) / (2.0 * h))
    sd = room.signed_distance
    best = max(
        (
            (sd(cx + i * h, cy + j * h), cx + i * h, cy + j * h)
            for j in range(-ny, ny + 1)
            for i in range(-nx, nx + 1)
        ),
        key=lambda s: s[0],
    )
    for _ in range(3):
        h /= 4.0
        _, bx, by = best
        best = max(
            (
                (sd(bx + i * h, by + j * h), bx + i * h, by + j * h)
                for j in range(-4, 5)
                for i in range(-4, 5)
            ),
            key=lambda s: s[0],
        )
    if best[0] <= 0.0:
        raise RoomError(f"{room.source}: no walkable point found for the centre")
    return (best[1], best[2])
