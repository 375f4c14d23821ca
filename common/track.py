"""Track files (format ``mavline-track/1``): loading, validation, and the route's geometry.

A track file is JSON describing one warehouse floor (see ``common/worlds/README.md``). Units are metres and degrees;
x and y on the floor, z up, yaw counter-clockwise from +x. Built-in worlds live in ``common/worlds/<name>.json``.

Loading never raises anything but :class:`TrackError`, whose message is one line naming the file and the field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "mavline-track/1"
WORLDS_DIR = Path(__file__).resolve().parent / "worlds"
ROLES = ("route", "marking")
OBSTACLE_KINDS = ("rack", "box")
ROUTE_CHOICES = ("left", "straight", "right")  # what the route takes at a branching point, seen along the route


class TrackError(ValueError):
    """A track file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class PaintedLine:
    """One painted stroke: a polyline of centre points (N, 2) in metres."""

    role: str
    points: np.ndarray
    closed: bool
    width_m: float
    rgb: tuple[int, int, int]
    dash_m: tuple[float, float] | None


def dash_intervals(length_m: float, dash_m: tuple[float, float] | None) -> list[tuple[float, float]]:
    """Arc-length intervals [s0, s1] of a line ``length_m`` long that carry paint: all of it, or with ``dash_m``
    (dash, gap) dashes from s = 0 on (the last one cut short where the line ends)."""
    if dash_m is None:
        return [(0.0, length_m)]
    on_m, off_m = dash_m
    intervals, s = [], 0.0
    while s < length_m:
        intervals.append((s, min(s + on_m, length_m)))
        s += on_m + off_m
    return intervals


@dataclass(frozen=True)
class Obstacle:
    """A box standing on the floor: footprint centre (x, y) m, full size (lx, ly, lz) m, yaw in degrees."""

    kind: str
    center: tuple[float, float]
    size: tuple[float, float, float]
    yaw_deg: float


@dataclass(frozen=True)
class Pose2D:
    x: float
    y: float
    yaw_deg: float


@dataclass(frozen=True)
class Track:
    name: str
    description: str
    source_file: str
    floor_extent_m: tuple[float, float, float, float]  # x_min, y_min, x_max, y_max (grown to cover the paint)
    floor_rgb: tuple[int, int, int]
    lines: tuple[PaintedLine, ...]
    start: Pose2D
    obstacles: tuple[Obstacle, ...]
    # The choice at each branching point the route meets (T, Y, X), in the order met; () when the file has none
    # (then the follower's default applies: straight where there is a straight branch, else the left-most).
    route_plan: tuple[str, ...] = ()

    @property
    def route_line(self) -> PaintedLine:
        return next(line for line in self.lines if line.role == "route")

    @property
    def route(self) -> Route:
        return Route(self.route_line.points, self.route_line.closed)

    @property
    def route_end_m(self) -> np.ndarray:
        """(2,) m: where an open route's paint ends, the point a flight must stop over. That is its last point, or,
        for a dashed route whose dash pattern stops in a gap, the end of its last dash: nobody looking at the floor
        can see the route go on past it (mix-4's last dash ends 0.10 m before its last point)."""
        line, route = self.route_line, self.route
        intervals = dash_intervals(route.length_m, None if line.closed else line.dash_m)
        return route.point_at(intervals[-1][1])


class Route:
    """The route as a polyline with arc length: nearest points, progress and cross-track error.

    points: (N, 2) metres. A closed route includes its closing segment.
    """

    def __init__(self, points: np.ndarray, closed: bool) -> None:
        pts = np.asarray(points, dtype=float)
        if closed:
            pts = np.vstack([pts, pts[:1]])
        self.points = pts
        self.closed = closed
        seg = np.diff(pts, axis=0)
        self.seg_start = pts[:-1]
        self.seg_vec = seg
        self.seg_len = np.linalg.norm(seg, axis=1)
        self.cum_s = np.concatenate([[0.0], np.cumsum(self.seg_len)])
        self.length_m = float(self.cum_s[-1])

    def project(self, xy: np.ndarray | tuple[float, float], s_min: float | None = None,
                s_max: float | None = None) -> tuple[float, float]:
        """(arc length s of the nearest route point, distance to it), searching only segments within [s_min, s_max].

        Restricting the search window lets a caller follow the route through places where it crosses itself.
        """
        p = np.asarray(xy, dtype=float)[:2]
        lengths = np.maximum(self.seg_len, 1e-12)
        t = np.clip(np.einsum("ij,ij->i", p - self.seg_start, self.seg_vec) / lengths**2, 0.0, 1.0)
        nearest = self.seg_start + t[:, None] * self.seg_vec
        dist = np.linalg.norm(nearest - p, axis=1)
        s = self.cum_s[:-1] + t * self.seg_len
        if s_min is not None or s_max is not None:
            lo = -math.inf if s_min is None else s_min
            hi = math.inf if s_max is None else s_max
            seg_lo, seg_hi = self.cum_s[:-1], self.cum_s[1:]
            window = (seg_hi >= lo) & (seg_lo <= hi)
            if window.any():
                dist = np.where(window, dist, np.inf)
        i = int(np.argmin(dist))
        return float(s[i]), float(dist[i])

    def point_at(self, s: float) -> np.ndarray:
        """Route point at arc length s (wrapped for a closed route, clamped for an open one)."""
        s = s % self.length_m if self.closed else min(max(s, 0.0), self.length_m)
        i = int(np.clip(np.searchsorted(self.cum_s, s, side="right") - 1, 0, len(self.seg_len) - 1))
        t = (s - self.cum_s[i]) / max(self.seg_len[i], 1e-12)
        return self.seg_start[i] + t * self.seg_vec[i]


class RouteFollower:
    """Tracks progress along a route from successive positions, so a route that crosses itself is not confused.

    Each position is matched only against the part of the route near the previous match (a window of
    ``behind_m`` back and ``ahead_m`` forward of it); the first one is matched against the whole route. Progress
    counts laps on a closed route: it keeps growing past the route's length.
    """

    def __init__(self, route: Route, behind_m: float = 0.5, ahead_m: float = 1.5) -> None:
        self.route = route
        self.behind_m = behind_m
        self.ahead_m = ahead_m
        self.progress_m: float | None = None  # unwrapped arc length (laps included)

    def update(self, xy: tuple[float, float] | np.ndarray) -> tuple[float, float]:
        """Feed one position; returns (progress along the route in m, laps included; cross-track error in m)."""
        route = self.route
        if self.progress_m is None:
            s, xte = route.project(xy)
            if route.closed and s > route.length_m - self.behind_m:
                s -= route.length_m  # just behind the seam of a loop: start the count there, not a lap ahead
            self.progress_m = s
            return s, xte
        last = self.progress_m
        lap_base = math.floor(last / route.length_m) * route.length_m if route.closed else 0.0
        local = last - lap_base
        lo, hi = local - self.behind_m, local + self.ahead_m
        candidates = [route.project(xy, lo, hi)]
        if route.closed and hi > route.length_m:  # the window wraps past the start of the loop
            s, d = route.project(xy, 0.0, hi - route.length_m)
            candidates.append((s + route.length_m, d))
        if route.closed and lo < 0.0:
            s, d = route.project(xy, lo + route.length_m, route.length_m)
            candidates.append((s - route.length_m, d))
        s, xte = min(candidates, key=lambda c: c[1])
        self.progress_m = max(lap_base + s, last - self.behind_m)
        return self.progress_m, xte


# ---------------------------------------------------------------------------------------------------------------
# Loading


def builtin_worlds() -> list[str]:
    return sorted(p.stem for p in WORLDS_DIR.glob("*.json"))


def resolve_world(world: str) -> Path:
    """A built-in world name (e.g. ``env1``) or a path to a track file -> the file's path."""
    if world in builtin_worlds():
        return WORLDS_DIR / f"{world}.json"
    path = Path(world)
    if path.suffix == ".json" or path.exists():
        if not path.is_file():
            raise TrackError(f"{world}: no such track file")
        return path
    raise TrackError(f"unknown world {world!r}: choose one of {', '.join(builtin_worlds())} or give a track file path")


def load_track(world: str | Path) -> Track:
    """Load and validate a track file (a built-in name or a path)."""
    path = resolve_world(str(world))
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise TrackError(f"{path}: cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise TrackError(f"{path}: not valid JSON ({exc})") from None
    return parse_track(data, str(path))


def _fail(source: str, field_name: str, problem: str) -> TrackError:
    return TrackError(f"{source}: field {field_name!r}: {problem}")


def _number(value: Any, source: str, name: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, name, f"expected a finite number, got {value!r}")
    if positive and value <= 0:
        raise _fail(source, name, f"must be > 0, got {value}")
    return float(value)


def _numbers(value: Any, n: int, source: str, name: str, positive: bool = False) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise _fail(source, name, f"expected a list of {n} numbers")
    return tuple(_number(v, source, f"{name}[{i}]", positive) for i, v in enumerate(value))


def _rgb(value: Any, source: str, name: str) -> tuple[int, int, int]:
    if (not isinstance(value, list) or len(value) != 3
            or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 255 for v in value)):
        raise _fail(source, name, "expected [r, g, b] with integers 0..255")
    return (value[0], value[1], value[2])


def _object(value: Any, source: str, name: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(source, name, "expected an object")
    return value


FLOOR_MARGIN_M = 0.5  # floor kept around paint that runs past the declared extent


def _cover_paint(extent: tuple[float, ...], lines: list[PaintedLine]) -> tuple[float, float, float, float]:
    """The floor extent grown, where needed, so that every painted line lies on the floor.

    Paint off the floor could not be seen, so a route that runs past the declared rectangle (env1's last leg does,
    by about 0.5 m) would end early for the camera. Growing the floor keeps the whole route flyable.
    """
    x_min, y_min, x_max, y_max = extent
    for line in lines:
        pad = line.width_m / 2 + FLOOR_MARGIN_M
        lo, hi = line.points.min(axis=0), line.points.max(axis=0)
        if lo[0] < x_min or lo[1] < y_min or hi[0] > x_max or hi[1] > y_max:
            x_min, y_min = min(x_min, lo[0] - pad), min(y_min, lo[1] - pad)
            x_max, y_max = max(x_max, hi[0] + pad), max(y_max, hi[1] + pad)
    return (float(x_min), float(y_min), float(x_max), float(y_max))


def check_route_plan(value: Any, source: str, name: str = "route_plan") -> tuple[str, ...]:
    """A route plan (a list of ``left`` / ``straight`` / ``right``) checked; raises TrackError naming ``name``."""
    if not isinstance(value, (list, tuple)):
        raise _fail(source, name, f"expected a list of {' / '.join(ROUTE_CHOICES)}")
    for i, choice in enumerate(value):
        if choice not in ROUTE_CHOICES:
            raise _fail(source, f"{name}[{i}]", f"expected one of {', '.join(ROUTE_CHOICES)}, got {choice!r}")
    return tuple(value)


def parse_track(data: Any, source: str = "<track>") -> Track:
    """Validate decoded JSON as a track; raises TrackError naming the field."""
    data = _object(data, source, "<top level>")
    if data.get("format") != FORMAT:
        raise _fail(source, "format", f"expected {FORMAT!r}, got {data.get('format')!r}")
    for required in ("name", "floor", "lines", "start"):
        if required not in data:
            raise _fail(source, required, "missing")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise _fail(source, "name", "expected a non-empty string")
    floor = _object(data["floor"], source, "floor")
    extent = _numbers(floor.get("extent_m"), 4, source, "floor.extent_m")
    if extent[0] >= extent[2] or extent[1] >= extent[3]:
        raise _fail(source, "floor.extent_m", "expected [x_min, y_min, x_max, y_max] with min < max")
    floor_rgb = _rgb(floor.get("rgb", [178, 178, 178]), source, "floor.rgb")

    if not isinstance(data["lines"], list) or not data["lines"]:
        raise _fail(source, "lines", "expected a non-empty list")
    lines = []
    for i, raw_line in enumerate(data["lines"]):
        where = f"lines[{i}]"
        raw_line = _object(raw_line, source, where)
        role = raw_line.get("role")
        if role not in ROLES:
            raise _fail(source, f"{where}.role", f"expected one of {ROLES}, got {role!r}")
        raw_points = raw_line.get("points")
        if not isinstance(raw_points, list) or len(raw_points) < 2:
            raise _fail(source, f"{where}.points", "expected a list of at least 2 [x, y] points")
        points = np.array([_numbers(p, 2, source, f"{where}.points[{j}]") for j, p in enumerate(raw_points)])
        closed = raw_line.get("closed", False)
        if not isinstance(closed, bool):
            raise _fail(source, f"{where}.closed", "expected true or false")
        width = _number(raw_line.get("width_m"), source, f"{where}.width_m", positive=True)
        rgb = _rgb(raw_line.get("rgb"), source, f"{where}.rgb")
        dash = raw_line.get("dash_m")
        dash_m = None if dash is None else _numbers(dash, 2, source, f"{where}.dash_m", positive=True)
        lines.append(PaintedLine(role, points, closed, width, rgb, dash_m))  # type: ignore[arg-type]
    extent = _cover_paint(extent, lines)
    routes = [line for line in lines if line.role == "route"]
    if len(routes) != 1:
        raise _fail(source, "lines", f"expected exactly one line with role 'route', found {len(routes)}")
    if Route(routes[0].points, routes[0].closed).length_m <= 0:
        raise _fail(source, "lines", "the route has zero length")

    start_raw = _object(data["start"], source, "start")
    start = Pose2D(
        _number(start_raw.get("x"), source, "start.x"),
        _number(start_raw.get("y"), source, "start.y"),
        _number(start_raw.get("yaw_deg", 0.0), source, "start.yaw_deg"),
    )
    obstacles = []
    raw_obstacles = data.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise _fail(source, "obstacles", "expected a list")
    for i, raw_obstacle in enumerate(raw_obstacles):
        where = f"obstacles[{i}]"
        raw_obstacle = _object(raw_obstacle, source, where)
        kind = raw_obstacle.get("kind")
        if kind not in OBSTACLE_KINDS:
            raise _fail(source, f"{where}.kind", f"expected one of {OBSTACLE_KINDS}, got {kind!r}")
        obstacles.append(Obstacle(
            kind,
            _numbers(raw_obstacle.get("center"), 2, source, f"{where}.center"),  # type: ignore[arg-type]
            _numbers(raw_obstacle.get("size"), 3, source, f"{where}.size", positive=True),  # type: ignore[arg-type]
            _number(raw_obstacle.get("yaw_deg", 0.0), source, f"{where}.yaw_deg"),
        ))
    route_plan = check_route_plan(data.get("route_plan", []), source)
    return Track(
        name=name,
        description=str(data.get("description", "")),
        source_file=source,
        floor_extent_m=extent,  # type: ignore[arg-type]
        floor_rgb=floor_rgb,
        lines=tuple(lines),
        start=start,
        obstacles=tuple(obstacles),
        route_plan=route_plan,
    )
