"""Routes: GPS waypoints read from CSV, GPX or GeoJSON, converted to local metres, and the sub-goal tracker.

A route is what a navigation app gives the robot: a list of WGS-84 points, the last one the goal. The runtime
works in local metres (east, north) around a `GeoReference` (by default the first waypoint); every conversion
goes through `citywalker.geometry.GeoReference`.

`RouteTracker` holds the current sub-goal. It advances when the policy predicts arrival *and* the robot is
within `arrival_radius` metres of the sub-goal (a false positive far away must not skip a waypoint), or when
the robot is within `reach_radius` regardless of the prediction. The route succeeds when the last waypoint is
reached that way (the paper's criterion: arrival predicted within 5 m of the final target). With
`target_lookahead_m` the planner is handed a point that far ahead along the leg to the sub-goal (`target()`),
and `Route.simplified` drops the waypoints along straight legs: the policy was trained with targets 10–50 steps
away, not the 2–10 m of a densely sampled route.
"""

from __future__ import annotations

import csv
import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from citywalker.errors import CitywalkerError
from citywalker.geometry import GeoReference


class RouteError(CitywalkerError, ValueError):
    """A route file that cannot be read; the message names the file and the problem."""


@dataclass(frozen=True)
class Route:
    """GPS waypoints and their local coordinates.

    Attributes:
        latlon: (N, 2) WGS-84 degrees (lat, lon), N ≥ 1; the last point is the goal.
        geo: the local tangent frame; `local` is expressed in it.
    """

    latlon: np.ndarray
    geo: GeoReference

    @classmethod
    def from_latlon(cls, points, geo: GeoReference | None = None, source: str = "route") -> Route:
        """Build from [(lat, lon), ...]; `geo` defaults to the first point. Validates ranges."""
        arr = np.asarray(points, dtype=np.float64)
        if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
            raise RouteError(f"{source}: expected a non-empty list of (lat, lon) pairs, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise RouteError(f"{source}: waypoints contain NaN or infinite values")
        bad = np.flatnonzero((np.abs(arr[:, 0]) > 90) | (np.abs(arr[:, 1]) > 180))
        if len(bad):
            i = int(bad[0])
            raise RouteError(f"{source}: waypoint {i} ({arr[i, 0]}, {arr[i, 1]}) is outside lat ±90 / lon ±180")
        return cls(latlon=arr, geo=geo or GeoReference(float(arr[0, 0]), float(arr[0, 1])))

    @property
    def local(self) -> np.ndarray:
        """(N, 2) waypoints in metres (east, north) around `geo`."""
        return self.geo.to_local(self.latlon[:, 0], self.latlon[:, 1])

    @property
    def length(self) -> float:
        """Length in metres of the polyline through the waypoints."""
        return float(np.linalg.norm(np.diff(self.local, axis=0), axis=1).sum()) if len(self.latlon) > 1 else 0.0

    def __len__(self) -> int:
        return len(self.latlon)

    def simplified(self, tolerance_m: float) -> Route:
        """The route without the waypoints that lie within `tolerance_m` of the line through the kept ones
        (Douglas–Peucker on the local metres; the first and last points always stay). Navigation apps and the
        simulator put points every few metres along a straight street; the policy was trained with targets
        10–50 steps away, so such points are no sub-goals worth stopping for — the corners are."""
        if tolerance_m < 0:
            raise ValueError(f"Route.simplified: tolerance_m must be ≥ 0, got {tolerance_m}")
        keep = _douglas_peucker(self.local, tolerance_m)
        return Route(latlon=self.latlon[keep], geo=self.geo)


def _douglas_peucker(points: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices (sorted) of the points Douglas–Peucker keeps at `tolerance` metres."""
    n = len(points)
    if n <= 2:
        return np.arange(n)
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = points[i], points[j]
        ab = b - a
        rel = points[i + 1 : j] - a
        length = float(np.hypot(*ab))
        if length < 1e-9:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        else:
            dist = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / length
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            m = i + 1 + k
            keep[m] = True
            stack += [(i, m), (m, j)]
    return np.flatnonzero(keep)


# --------------------------------------------------------------------------------------------- readers


def load_route(path: str | Path, geo: GeoReference | None = None) -> Route:
    """Read a route from `.csv` (columns lat, lon — header names `lat`/`latitude`, `lon`/`lng`/`longitude`, or
    two headerless columns), `.gpx` (route points, else track points, else waypoints) or `.geojson`/`.json`
    (a LineString / MultiPoint / Point features; GeoJSON order is lon, lat)."""
    path = Path(path)
    if not path.exists():
        raise RouteError(f"{path}: no such route file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        points = _read_csv(path)
    elif suffix == ".gpx":
        points = _read_gpx(path)
    elif suffix in (".geojson", ".json"):
        points = _read_geojson(path)
    else:
        raise RouteError(f"{path}: unknown route format {suffix!r}; use .csv, .gpx or .geojson")
    return Route.from_latlon(points, geo=geo, source=str(path))


_LAT_NAMES = ("lat", "latitude")
_LON_NAMES = ("lon", "lng", "long", "longitude")


def _read_csv(path: Path) -> list[tuple[float, float]]:
    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise RouteError(f"{path}: empty CSV")
    header = [c.strip().lower() for c in rows[0]]
    ilat = next((header.index(n) for n in _LAT_NAMES if n in header), None)
    ilon = next((header.index(n) for n in _LON_NAMES if n in header), None)
    if ilat is not None and ilon is not None:
        body, first_line = rows[1:], 2
    elif ilat is None and ilon is None:
        ilat, ilon, body, first_line = 0, 1, rows, 1
    else:
        raise RouteError(f"{path}: header {rows[0]} names only one of lat / lon")
    out = []
    for i, r in enumerate(body):
        try:
            out.append((float(r[ilat]), float(r[ilon])))
        except (ValueError, IndexError):
            raise RouteError(f"{path}: line {i + first_line}: cannot read lat/lon from {r}") from None
    return out


def _read_gpx(path: Path) -> list[tuple[float, float]]:
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RouteError(f"{path}: not valid GPX/XML ({e})") from None
    for tag in ("rtept", "trkpt", "wpt"):
        nodes = [n for n in root.iter() if n.tag.rsplit("}", 1)[-1] == tag]
        if nodes:
            try:
                return [(float(n.attrib["lat"]), float(n.attrib["lon"])) for n in nodes]
            except (KeyError, ValueError):
                raise RouteError(f"{path}: a <{tag}> lacks numeric lat/lon attributes") from None
    raise RouteError(f"{path}: no <rtept>, <trkpt> or <wpt> points")


def _read_geojson(path: Path) -> list[tuple[float, float]]:
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise RouteError(f"{path}: not valid JSON ({e})") from None

    def coords_of(geom: dict) -> list:
        kind = geom.get("type")
        if kind in ("LineString", "MultiPoint"):
            return list(geom["coordinates"])
        if kind == "Point":
            return [geom["coordinates"]]
        if kind == "MultiLineString":
            return [c for line in geom["coordinates"] for c in line]
        raise RouteError(f"{path}: unsupported geometry type {kind!r}")

    kind = data.get("type") if isinstance(data, dict) else None
    if kind == "FeatureCollection":
        pts = [c for feat in data.get("features", []) if feat.get("geometry") for c in coords_of(feat["geometry"])]
    elif kind == "Feature":
        pts = coords_of(data["geometry"])
    elif kind is not None:
        pts = coords_of(data)
    else:
        raise RouteError(f"{path}: not a GeoJSON object (no 'type')")
    try:
        return [(float(c[1]), float(c[0])) for c in pts]  # GeoJSON positions are [lon, lat, (alt)]
    except (TypeError, IndexError, ValueError):
        raise RouteError(f"{path}: coordinates are not [lon, lat] numbers") from None


# --------------------------------------------------------------------------------------------- tracker


@dataclass
class RouteTracker:
    """Keeps the current sub-goal of a route and decides when to move on.

    Attributes:
        waypoints: (N, 2) local metres (east, north); the last one is the goal.
        arrival_radius: metres; a predicted arrival counts only this close to the sub-goal (sanity check).
        reach_radius: metres; closer than this the sub-goal counts as reached even without a prediction
            (0 disables it: only the policy's arrival decides, as in the paper).
        arrival_threshold: probability above which the policy's arrival flag counts as "arrived".
        subgoal_arrival_radius: metres; the same gate for the sub-goals before the last (None: `arrival_radius`).
            The arrival head is trained to fire up to 10 label steps before its target, so with a 5 m gate the
            robot moved on to the next sub-goal 5 m before a corner and cut the corner into the building on the
            inside of a right turn.
        target_lookahead_m: metres; when set, `target()` is the point this far ahead of the robot along the
            leg to the current sub-goal (never past it) instead of the sub-goal itself. The policy was trained
            with targets 10–50 steps ahead; a sub-goal 2–10 m away is outside that range.
    """

    waypoints: np.ndarray
    arrival_radius: float = 5.0
    reach_radius: float = 1.5
    arrival_threshold: float = 0.5
    subgoal_arrival_radius: float | None = None
    target_lookahead_m: float | None = None
    index: int = 0
    done: bool = False
    rejected_arrivals: int = field(default=0)

    def __post_init__(self) -> None:
        self.waypoints = np.asarray(self.waypoints, dtype=np.float64)
        if self.waypoints.ndim != 2 or self.waypoints.shape[1] != 2 or len(self.waypoints) == 0:
            raise ValueError(f"RouteTracker: waypoints must be (N, 2) metres, got {self.waypoints.shape}")
        if self.reach_radius > self.arrival_radius:
            raise ValueError("RouteTracker: reach_radius must not exceed arrival_radius")
        sub = self.subgoal_arrival_radius
        if sub is not None and not self.reach_radius <= sub <= self.arrival_radius:
            raise ValueError("RouteTracker: subgoal_arrival_radius must lie between reach_radius and arrival_radius")
        if self.target_lookahead_m is not None and self.target_lookahead_m <= 0:
            raise ValueError("RouteTracker: target_lookahead_m must be > 0 (or None: the sub-goal itself)")

    @classmethod
    def for_route(cls, route: Route, **kwargs) -> RouteTracker:
        return cls(route.local, **kwargs)

    @property
    def goal(self) -> np.ndarray:
        """(2,) the current sub-goal in local metres."""
        return self.waypoints[self.index]

    @property
    def is_last(self) -> bool:
        return self.index == len(self.waypoints) - 1

    def target(self, position: np.ndarray) -> np.ndarray:
        """(2,) where the planner should head: the sub-goal, or with `target_lookahead_m` the point that far
        ahead of `position`'s projection on the leg from the previous waypoint to the sub-goal."""
        goal = self.goal
        if self.target_lookahead_m is None or self.index == 0:
            return goal
        start = self.waypoints[self.index - 1]
        leg = goal - start
        length = float(np.hypot(*leg))
        if length < 1e-9:
            return goal
        along = float(np.dot(np.asarray(position, dtype=np.float64) - start, leg)) / length
        ahead = max(along, 0.0) + self.target_lookahead_m
        return goal if ahead >= length else start + leg * (ahead / length)

    def ahead(self) -> np.ndarray:
        """(K, 2) the route still to walk: from the waypoint before the current sub-goal to the goal."""
        return self.waypoints[max(self.index - 1, 0) :]

    def distance(self, position: np.ndarray) -> float:
        """Metres from `position` (east, north) to the current sub-goal."""
        return float(np.linalg.norm(np.asarray(position, dtype=np.float64) - self.goal))

    def update(self, position: np.ndarray, arrival_prob: float | None) -> bool:
        """Feed the latest position (metres east, north) and the policy's arrival probability (None when the
        policy has none). Returns True when the sub-goal changed or the route finished on this call."""
        if self.done:
            return False
        if not np.all(np.isfinite(position)):
            raise ValueError(f"RouteTracker.update: position must be finite, got {position}")
        d = self.distance(position)
        predicted = arrival_prob is not None and math.isfinite(arrival_prob) and arrival_prob >= self.arrival_threshold
        gate = self.arrival_radius
        if not self.is_last and self.subgoal_arrival_radius is not None:
            gate = self.subgoal_arrival_radius
        reached = (predicted and d <= gate) or d <= self.reach_radius
        if predicted and not reached:
            self.rejected_arrivals += 1
        if not reached:
            return False
        if self.is_last:
            self.done = True
        else:
            self.index += 1
        return True
