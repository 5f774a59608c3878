"""The procedural city: a street grid of blocks, roads, sidewalks, zebra crossings, signals, buildings and props.

World frame: x = east, y = north, z = up, metres; (0, 0) is `CityConfig.origin_lat/lon`. Headings are radians
from north, clockwise (forward = (sin h, cos h)). Everything here is plain data drawn from one seeded generator,
so one seed gives the same city bit for bit; the renderer, crowd, planner and collision checks all read it.

Layout along each axis: road 0, block 0, road 1, …, block n−1, road n. A block's outer ring of width
`sidewalk_width_m` is raised sidewalk (curb height `CURB_M`); its inner lot holds buildings (or a park) and is
never walkable. Crossings lie on the roads in line with the sidewalks, one at each end of every block side that
faces an inner road.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from citywalker.geometry import GeoReference
from citywalker.sim.config import CityConfig
from citywalker.sim.lights import LightSchedule

CURB_M = 0.15

ROAD, SIDEWALK, CROSSWALK, LOT, OUTSIDE = "road", "sidewalk", "crosswalk", "lot", "outside"


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] × [y0, y1] in world metres."""

    x0: float
    y0: float
    x1: float
    y1: float

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        return self.x0 - margin <= x <= self.x1 + margin and self.y0 - margin <= y <= self.y1 + margin

    def distance(self, x: float, y: float) -> float:
        """Euclidean distance from a point to the rectangle (0 inside)."""
        dx = max(self.x0 - x, 0.0, x - self.x1)
        dy = max(self.y0 - y, 0.0, y - self.y1)
        return math.hypot(dx, dy)

    @property
    def center(self) -> tuple[float, float]:
        return (self.x0 + self.x1) / 2, (self.y0 + self.y1) / 2

    def ccw(self) -> list[tuple[float, float]]:
        """Corners counter-clockwise seen from above (the order ORCA needs for obstacles)."""
        return [(self.x0, self.y0), (self.x1, self.y0), (self.x1, self.y1), (self.x0, self.y1)]


@dataclass
class Building:
    rect: Rect
    height: float
    facade: int  # index into textures.FACADES
    tint: tuple[float, float, float]


@dataclass
class Prop:
    """Street furniture or an obstacle. `shape` "circle" uses radius; "box" uses half sizes along and across yaw."""

    kind: str  # tree | bench | bollard | bin | lamp | cone | barrier | car | zone
    x: float
    y: float
    yaw: float  # radians from north, clockwise; a box's length runs along the yaw direction
    shape: str
    radius: float = 0.0
    half_len: float = 0.0
    half_wid: float = 0.0
    height: float = 1.0
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    collides: bool = True  # False for props that only show (parked cars are on the road, off the walkable area)

    def footprint(self) -> list[tuple[float, float]]:
        """Polygon (counter-clockwise) of the footprint; circles become octagons."""
        if self.shape == "circle":
            return [
                (self.x + self.radius * math.cos(a), self.y + self.radius * math.sin(a))
                for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)
            ]
        f = (math.sin(self.yaw), math.cos(self.yaw))
        r = (math.cos(self.yaw), -math.sin(self.yaw))
        pts = []
        for sl, sw in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
            pts.append(
                (
                    self.x + sl * self.half_len * f[0] + sw * self.half_wid * r[0],
                    self.y + sl * self.half_len * f[1] + sw * self.half_wid * r[1],
                )
            )
        return _ccw(pts)

    def distance(self, x: float, y: float) -> float:
        """Distance from a point to the footprint (≤ 0 inside)."""
        if self.shape == "circle":
            return math.hypot(x - self.x, y - self.y) - self.radius
        dx, dy = x - self.x, y - self.y
        along = dx * math.sin(self.yaw) + dy * math.cos(self.yaw)
        across = dx * math.cos(self.yaw) - dy * math.sin(self.yaw)
        qx, qy = abs(along) - self.half_len, abs(across) - self.half_wid
        outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
        return outside + min(max(qx, qy), 0.0)


def _ccw(pts: list[tuple[float, float]]) -> list[tuple[float, float]]:
    area = sum(pts[i][0] * pts[(i + 1) % len(pts)][1] - pts[(i + 1) % len(pts)][0] * pts[i][1] for i in range(len(pts)))
    return pts if area > 0 else pts[::-1]


@dataclass
class Crossing:
    """A zebra crossing. `rect` is the painted band; walkers cross along `walk_axis` ("ew" or "ns")."""

    index: int
    rect: Rect
    walk_axis: str
    intersection: tuple[int, int]
    ends: tuple[tuple[float, float], tuple[float, float]]  # sidewalk centreline points at both curbs


@dataclass
class Signal:
    """A signal head: a box [x ± half_w] facing `facing` (radians from north), lamps from top to bottom."""

    kind: str  # pedestrian | vehicle
    x: float
    y: float
    z0: float
    z1: float
    facing: float
    intersection: tuple[int, int]
    axis: str  # walk axis (pedestrian) or driving axis (vehicle)
    half_w: float = 0.18


@dataclass
class Block:
    i: int
    j: int
    rect: Rect  # curb line
    lot: Rect  # building line
    park: bool = False


@dataclass
class World:
    """A generated city. Build with `World.generate(cfg, seed)`."""

    cfg: CityConfig
    seed: int
    road_x: np.ndarray  # (bx + 1, 2) [x0, x1] of each north–south road
    road_y: np.ndarray  # (by + 1, 2) [y0, y1] of each east–west road
    blocks: list[Block]
    buildings: list[Building]
    props: list[Prop]
    crossings: list[Crossing]
    signals: list[Signal]
    lights: LightSchedule
    crossing_at: dict[tuple, int] = field(default_factory=dict)
    zones: list[int] = field(default_factory=list)  # indices into props of construction zones

    # ------------------------------------------------------------------ basic facts
    @property
    def bx(self) -> int:
        return len(self.road_x) - 1

    @property
    def by(self) -> int:
        return len(self.road_y) - 1

    @property
    def sw(self) -> float:
        return self.cfg.sidewalk_width_m

    @property
    def bounds(self) -> Rect:
        return Rect(
            float(self.road_x[0, 0]), float(self.road_y[0, 0]), float(self.road_x[-1, 1]), float(self.road_y[-1, 1])
        )

    @property
    def geo(self) -> GeoReference:
        return GeoReference(self.cfg.origin_lat, self.cfg.origin_lon)

    def block(self, i: int, j: int) -> Block:
        return self.blocks[j * self.bx + i]

    # ------------------------------------------------------------------ surface queries
    def _locate(self, v: float, roads: np.ndarray) -> tuple[str, int]:
        """('road', k) or ('block', i) or ('out', -1) along one axis."""
        if v < roads[0, 0] or v > roads[-1, 1]:
            return "out", -1
        k = int(np.searchsorted(roads[:, 0], v, side="right")) - 1
        if v <= roads[k, 1]:
            return "road", k
        return "block", k

    def surface(self, x: float, y: float) -> str:
        """What lies at (x, y): road | sidewalk | crosswalk | lot | outside."""
        ax, ix = self._locate(x, self.road_x)
        ay, iy = self._locate(y, self.road_y)
        if ax == "out" or ay == "out":
            return OUTSIDE
        if ax == "block" and ay == "block":
            return LOT if self.block(ix, iy).lot.contains(x, y) else SIDEWALK
        return CROSSWALK if self.crossing_index(x, y) is not None else ROAD

    def crossing_index(self, x: float, y: float) -> int | None:
        """Index of the crossing whose band contains (x, y), or None."""
        ax, ix = self._locate(x, self.road_x)
        ay, iy = self._locate(y, self.road_y)
        keys = []
        if ax == "road" and ay == "block":
            keys = [("v", ix, iy, "s"), ("v", ix, iy, "n")]
        elif ay == "road" and ax == "block":
            keys = [("h", iy, ix, "w"), ("h", iy, ix, "e")]
        for key in keys:
            c = self.crossing_at.get(key)
            if c is not None and self.crossings[c].rect.contains(x, y):
                return c
        return None

    def walkable(self, x: float, y: float) -> bool:
        return self.surface(x, y) in (SIDEWALK, CROSSWALK)

    def ground_z(self, x: float, y: float) -> float:
        """Height of the walking surface: curb height on blocks, 0 on roads."""
        ax, _ = self._locate(x, self.road_x)
        ay, _ = self._locate(y, self.road_y)
        return CURB_M if ax == "block" and ay == "block" else 0.0

    def crossing_state(self, c: int, t: float) -> str:
        cr = self.crossings[c]
        return self.lights.pedestrian_state(*cr.intersection, cr.walk_axis, t)

    def signal_state(self, s: Signal, t: float) -> str:
        if s.kind == "pedestrian":
            return self.lights.pedestrian_state(*s.intersection, s.axis, t)
        return self.lights.vehicle_state(*s.intersection, s.axis, t)

    # ------------------------------------------------------------------ obstacles
    def lots(self) -> list[Rect]:
        return [b.lot for b in self.blocks]

    def solid_props(self) -> list[Prop]:
        return [p for p in self.props if p.collides]

    def nearest_obstacle(self, x: float, y: float, radius: float) -> tuple[str, float] | None:
        """The first static obstacle (building or prop) that a disc of `radius` at (x, y) touches, or None.

        Returns (what, distance-to-surface). Parks in lots count as off-walkable, not as obstacles.
        """
        for b in self.buildings:
            d = b.rect.distance(x, y)
            if d < radius:
                return "building", d
        for p in self._props_near(x, y):
            d = p.distance(x, y)
            if d < radius:
                return p.kind, d
        return None

    def _props_near(self, x: float, y: float) -> list[Prop]:
        key = (int(math.floor(x / 10.0)), int(math.floor(y / 10.0)))
        out = []
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                out.extend(self._prop_grid.get((key[0] + dx, key[1] + dy), ()))
        return out

    def __post_init__(self) -> None:
        self._prop_grid: dict[tuple[int, int], list[Prop]] = {}
        for p in self.props:
            if not p.collides:
                continue
            ext = max(p.radius, p.half_len, p.half_wid)
            for gx in range(int(math.floor((p.x - ext) / 10.0)), int(math.floor((p.x + ext) / 10.0)) + 1):
                for gy in range(int(math.floor((p.y - ext) / 10.0)), int(math.floor((p.y + ext) / 10.0)) + 1):
                    self._prop_grid.setdefault((gx, gy), []).append(p)

    # ------------------------------------------------------------------ generation
    @classmethod
    def generate(cls, cfg: CityConfig, seed: int) -> World:
        """Draw a city from `seed` (numpy PCG64); nothing else influences the result."""
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5C17]))
        rw, sw = cfg.road_width_m, cfg.sidewalk_width_m
        road_x = _roads(rng, cfg.blocks_x, cfg.block_min_m, cfg.block_max_m, rw)
        road_y = _roads(rng, cfg.blocks_y, cfg.block_min_m, cfg.block_max_m, rw)
        blocks, buildings, props = [], [], []
        for j in range(cfg.blocks_y):
            for i in range(cfg.blocks_x):
                rect = Rect(float(road_x[i, 1]), float(road_y[j, 1]), float(road_x[i + 1, 0]), float(road_y[j + 1, 0]))
                lot = Rect(rect.x0 + sw, rect.y0 + sw, rect.x1 - sw, rect.y1 - sw)
                park = bool(rng.random() < 0.12) and 0 < i < cfg.blocks_x - 1
                blocks.append(Block(i, j, rect, lot, park))
                if park:
                    props.extend(_park_trees(rng, lot))
                else:
                    buildings.extend(_buildings(rng, lot))
        crossings, crossing_at = _crossings(road_x, road_y, cfg)
        signals = _signals(crossings, road_x, road_y)
        props.extend(Prop("pole", s.x, s.y, 0.0, "circle", radius=0.08, height=s.z1) for s in signals)
        offsets = rng.uniform(0, cfg.light_cycle_s, size=(len(road_x), len(road_y)))
        lights = LightSchedule(cfg.light_cycle_s, offsets)
        zone_ids: list[int] = []
        sides = [(b, side) for b in blocks for side in "snwe"]
        order = rng.permutation(len(sides))[: cfg.construction_zones]
        zone_sides = {(sides[o][0].i, sides[o][0].j, sides[o][1]) for o in order}
        for b in blocks:
            for side in "snwe":
                placed = _side_props(rng, b, side, sw, zone=(b.i, b.j, side) in zone_sides)
                for p in placed:
                    if p.kind == "zone":
                        zone_ids.append(len(props))
                    props.append(p)
        props.extend(_parked_cars(rng, road_x, road_y, cfg))
        return cls(
            cfg, int(seed), road_x, road_y, blocks, buildings, props, crossings, signals, lights, crossing_at, zone_ids
        )

    def backdrop(self) -> list[Building]:
        """Tall boxes beyond the outer roads so the horizon shows a city, not a void (visual only)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 0xBAC]))
        b = self.bounds
        out = []
        depth = 25.0
        for side in range(4):
            span = (b.x0 - depth, b.x1 + depth) if side < 2 else (b.y0, b.y1)
            pos = span[0]
            while pos < span[1]:
                w = float(rng.uniform(15, 35))
                h = float(rng.uniform(12, 45))
                hi = min(pos + w, span[1])
                if side == 0:
                    r = Rect(pos, b.y0 - depth, hi, b.y0 - 1.0)
                elif side == 1:
                    r = Rect(pos, b.y1 + 1.0, hi, b.y1 + depth)
                elif side == 2:
                    r = Rect(b.x0 - depth, pos, b.x0 - 1.0, hi)
                else:
                    r = Rect(b.x1 + 1.0, pos, b.x1 + depth, hi)
                out.append(Building(r, h, int(rng.integers(0, 4)), _tint(rng)))
                pos = hi
        return out


def _roads(rng: np.random.Generator, n: int, lo: float, hi: float, rw: float) -> np.ndarray:
    sizes = rng.uniform(lo, hi, size=n)
    out = np.zeros((n + 1, 2))
    x = 0.0
    for k in range(n + 1):
        out[k] = (x, x + rw)
        x += rw + (sizes[k] if k < n else 0.0)
    return np.round(out, 3)


def _tint(rng: np.random.Generator) -> tuple[float, float, float]:
    base = rng.uniform(0.75, 1.05)
    return tuple(float(np.clip(base * rng.uniform(0.9, 1.1), 0.5, 1.1)) for _ in range(3))  # type: ignore[return-value]


def _split(rng: np.random.Generator, lo: float, hi: float, wmin: float, wmax: float) -> list[tuple[float, float]]:
    out, x = [], lo
    while hi - x > wmax:
        w = float(rng.uniform(wmin, wmax))
        if hi - (x + w) < wmin:
            break
        out.append((x, x + w))
        x += w
    out.append((x, hi))
    return out


def _buildings(rng: np.random.Generator, lot: Rect) -> list[Building]:
    """Fill a lot with buildings: two rows (north and south) of frontages 12–30 m wide, varied height and facade."""
    out = []
    ymid = float(rng.uniform(0.4, 0.6)) * (lot.y1 - lot.y0) + lot.y0
    tall = float(rng.uniform(0.6, 1.4))
    for y0, y1 in ((lot.y0, ymid), (ymid, lot.y1)):
        for x0, x1 in _split(rng, lot.x0, lot.x1, 12.0, 30.0):
            h = float(np.clip(rng.gamma(4.0, 4.5) * tall + 6.0, 7.0, 60.0))
            out.append(Building(Rect(x0, y0, x1, y1), round(h, 2), int(rng.integers(0, 5)), _tint(rng)))
    return out


def _park_trees(rng: np.random.Generator, lot: Rect) -> list[Prop]:
    n = int((lot.x1 - lot.x0) * (lot.y1 - lot.y0) / 150)
    xs = rng.uniform(lot.x0 + 2, lot.x1 - 2, n)
    ys = rng.uniform(lot.y0 + 2, lot.y1 - 2, n)
    return [
        Prop("tree", float(x), float(y), 0.0, "circle", radius=0.3, height=float(rng.uniform(5, 9)), collides=False)
        for x, y in zip(xs, ys, strict=True)
    ]


def _side_geometry(b: Block, side: str, sw: float) -> tuple[tuple[float, float], tuple[float, float], float, float]:
    """Curb-line start point, unit direction along the side, side length, and the inward normal sign.

    Returns (origin at the curb corner, direction, length, yaw of the direction); inward = towards the lot.
    """
    r = b.rect
    if side == "s":
        return (r.x0, r.y0), (1.0, 0.0), r.x1 - r.x0, math.pi / 2
    if side == "n":
        return (r.x0, r.y1), (1.0, 0.0), r.x1 - r.x0, math.pi / 2
    if side == "w":
        return (r.x0, r.y0), (0.0, 1.0), r.y1 - r.y0, 0.0
    return (r.x1, r.y0), (0.0, 1.0), r.y1 - r.y0, 0.0


def _inward(side: str) -> tuple[float, float]:
    return {"s": (0.0, 1.0), "n": (0.0, -1.0), "w": (1.0, 0.0), "e": (-1.0, 0.0)}[side]


def _side_props(rng: np.random.Generator, b: Block, side: str, sw: float, zone: bool) -> list[Prop]:
    """Furniture along one block side, in the strip 0.4–1.2 m from the curb, plus an optional construction zone.

    The zone closes the building-side 55 % of the sidewalk over 6–10 m, so walkers must pass on the curb side.
    """
    (ox, oy), (dx, dy), length, yaw = _side_geometry(b, side, sw)
    nx, ny = _inward(side)
    out: list[Prop] = []
    keep_clear = sw + 3.0  # corners and crossings stay free
    zone_span = None
    if zone:
        zlen = float(rng.uniform(6.0, 10.0))
        s0 = float(rng.uniform(keep_clear + 8, length - keep_clear - 8 - zlen))
        zone_span = (s0 - 3.0, s0 + zlen + 3.0)
        depth = 0.55 * sw
        c_s, c_n = s0 + zlen / 2, sw - depth / 2  # centre: along the side, and inwards from the curb
        cx, cy = ox + c_s * dx + c_n * nx, oy + c_s * dy + c_n * ny
        out.append(
            Prop("zone", cx, cy, yaw, "box", half_len=zlen / 2, half_wid=depth / 2, height=1.0, tint=(1.0, 0.45, 0.1))
        )
        for s in (s0 - 0.8, s0 + zlen + 0.8):
            for frac in (0.35, 0.7):
                n_in = sw - depth * frac
                out.append(
                    Prop(
                        "cone", ox + s * dx + n_in * nx, oy + s * dy + n_in * ny, 0.0, "circle", radius=0.18, height=0.7
                    )
                )
    s = keep_clear + float(rng.uniform(0, 6))
    while s < length - keep_clear:
        if zone_span and zone_span[0] - 1 < s < zone_span[1] + 1:
            s = zone_span[1] + 1.5
            continue
        off = float(rng.uniform(0.6, 1.0))
        px, py = ox + s * dx + off * nx, oy + s * dy + off * ny
        u = rng.random()
        if u < 0.55:
            out.append(Prop("tree", px, py, 0.0, "circle", radius=0.3, height=float(rng.uniform(5.0, 8.5))))
        elif u < 0.7:
            out.append(Prop("bench", px + 0.1 * nx, py + 0.1 * ny, yaw, "box", half_len=0.8, half_wid=0.3, height=0.5))
        elif u < 0.82:
            out.append(Prop("bin", px, py, 0.0, "circle", radius=0.3, height=0.9))
        elif u < 0.92:
            out.append(Prop("lamp", px, py, 0.0, "circle", radius=0.12, height=5.5))
        else:
            for k in range(3):
                out.append(
                    Prop(
                        "bollard",
                        px + (k - 1) * 1.2 * dx,
                        py + (k - 1) * 1.2 * dy,
                        0.0,
                        "circle",
                        radius=0.12,
                        height=0.9,
                    )
                )
        s += float(rng.uniform(7.0, 14.0))
    return out


def _parked_cars(rng: np.random.Generator, road_x: np.ndarray, road_y: np.ndarray, cfg: CityConfig) -> list[Prop]:
    """Cars parked along the curbs of inner roads, clear of intersections and crossings (visual; not walkable)."""
    out: list[Prop] = []
    sw = cfg.sidewalk_width_m
    colours = [
        (0.8, 0.1, 0.1),
        (0.15, 0.2, 0.6),
        (0.85, 0.85, 0.85),
        (0.1, 0.1, 0.1),
        (0.5, 0.5, 0.55),
        (0.9, 0.8, 0.2),
    ]

    def lane(road: np.ndarray, cross: np.ndarray, vertical: bool) -> None:
        for k in range(1, len(road) - 1):
            for edge, sign in ((road[k, 0], 1.0), (road[k, 1], -1.0)):
                c = edge + sign * 1.1  # car centre 1.1 m from the curb
                for j in range(len(cross) - 1):
                    lo, hi = cross[j, 1] + sw + 2.0, cross[j + 1, 0] - sw - 2.0
                    s = lo + float(rng.uniform(0, 8))
                    while s + 4.6 < hi:
                        if rng.random() < 0.5:
                            x, y = (c, s + 2.3) if vertical else (s + 2.3, c)
                            yaw = 0.0 if vertical else math.pi / 2
                            col = colours[int(rng.integers(0, len(colours)))]
                            out.append(
                                Prop(
                                    "car",
                                    x,
                                    y,
                                    yaw,
                                    "box",
                                    half_len=2.2,
                                    half_wid=0.9,
                                    height=1.45,
                                    tint=col,
                                    collides=False,
                                )
                            )
                        s += float(rng.uniform(5.5, 9.0))

    lane(road_x, road_y, vertical=True)
    lane(road_y, road_x, vertical=False)
    return out


def _crossings(road_x: np.ndarray, road_y: np.ndarray, cfg: CityConfig) -> tuple[list[Crossing], dict[tuple, int]]:
    sw = cfg.sidewalk_width_m
    out: list[Crossing] = []
    at: dict[tuple, int] = {}
    half = sw / 2
    by, bx = len(road_y) - 1, len(road_x) - 1
    for k in range(1, bx):  # inner north–south roads, walked across east–west
        x0, x1 = float(road_x[k, 0]), float(road_x[k, 1])
        for j in range(by):
            for end, (ya, yb), inter in (
                ("s", (road_y[j, 1], road_y[j, 1] + sw), (k, j)),
                ("n", (road_y[j + 1, 0] - sw, road_y[j + 1, 0]), (k, j + 1)),
            ):
                ya, yb = float(ya), float(yb)
                yc = (ya + yb) / 2
                rect = Rect(x0, ya + 0.4, x1, yb - 0.4)
                at[("v", k, j, end)] = len(out)
                out.append(Crossing(len(out), rect, "ew", inter, ((x0 - half, yc), (x1 + half, yc))))
    for l in range(1, by):  # noqa: E741 - inner east–west roads, walked across north–south
        y0, y1 = float(road_y[l, 0]), float(road_y[l, 1])
        for i in range(bx):
            for end, (xa, xb), inter in (
                ("w", (road_x[i, 1], road_x[i, 1] + sw), (i, l)),
                ("e", (road_x[i + 1, 0] - sw, road_x[i + 1, 0]), (i + 1, l)),
            ):
                xa, xb = float(xa), float(xb)
                xc = (xa + xb) / 2
                rect = Rect(xa + 0.4, y0, xb - 0.4, y1)
                at[("h", l, i, end)] = len(out)
                out.append(Crossing(len(out), rect, "ns", inter, ((xc, y0 - half), (xc, y1 + half))))
    return out, at


def _signals(crossings: list[Crossing], road_x: np.ndarray, road_y: np.ndarray) -> list[Signal]:
    """Pedestrian heads at both ends of every crossing (facing across the road); vehicle heads at inner corners."""
    out: list[Signal] = []
    for c in crossings:
        (ax, ay), (bx, by) = c.ends
        k, l = c.intersection  # noqa: E741
        if c.walk_axis == "ew":
            # poles on the curb, on the intersection side of the band
            ys = c.rect.y0 - 0.3 if abs(c.rect.y0 - road_y[l, 1]) < abs(c.rect.y1 - road_y[l, 0]) else c.rect.y1 + 0.3
            out.append(Signal("pedestrian", c.rect.x0 - 0.5, ys, 2.3, 2.9, math.pi / 2, c.intersection, "ew"))
            out.append(Signal("pedestrian", c.rect.x1 + 0.5, ys, 2.3, 2.9, -math.pi / 2, c.intersection, "ew"))
        else:
            xs = c.rect.x0 - 0.3 if abs(c.rect.x0 - road_x[k, 1]) < abs(c.rect.x1 - road_x[k, 0]) else c.rect.x1 + 0.3
            out.append(Signal("pedestrian", xs, c.rect.y0 - 0.5, 2.3, 2.9, 0.0, c.intersection, "ns"))
            out.append(Signal("pedestrian", xs, c.rect.y1 + 0.5, 2.3, 2.9, math.pi, c.intersection, "ns"))
    for k in range(1, len(road_x) - 1):
        for l in range(1, len(road_y) - 1):  # noqa: E741
            x0, x1 = float(road_x[k, 0]), float(road_x[k, 1])
            y0, y1 = float(road_y[l, 0]), float(road_y[l, 1])
            # far-right corner of each approach, facing the oncoming traffic
            out.append(Signal("vehicle", x1 + 0.6, y1 + 0.6, 3.6, 4.6, math.pi, (k, l), "ns"))  # northbound
            out.append(Signal("vehicle", x0 - 0.6, y0 - 0.6, 3.6, 4.6, 0.0, (k, l), "ns"))  # southbound
            out.append(Signal("vehicle", x1 + 0.6, y0 - 0.6, 3.6, 4.6, -math.pi / 2, (k, l), "ew"))  # eastbound
            out.append(Signal("vehicle", x0 - 0.6, y1 + 0.6, 3.6, 4.6, math.pi / 2, (k, l), "ew"))  # westbound
    return out
