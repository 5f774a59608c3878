"""Routes over the sidewalk network: a graph of block corners joined by sidewalk sides and zebra crossings.

Nodes are the corners of each block's sidewalk centreline (half a sidewalk width in from the curb); edges are the
four sides of every block and the crossings between neighbouring blocks. A `Path` is a dense polyline in world
metres (x east, y north) that knows where it enters and leaves each crossing, so walkers can wait at red lights.
Scenario routes (forward, left, right, crossing, crowd, detour) are 50–100 m long, as in the paper's tests.
A crossing route is timed against its crossing's light: a walker who sets off at t = 0 at the route's walking speed
reaches the curb `RED_ARRIVAL_S` seconds into a red phase, so the route tests waiting at red, not luck (drawn
freely, a third of such routes reached their light on green and a walker that ignores lights passed them).
"""

from __future__ import annotations

import bisect
import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from citywalker.config import ConfigError
from citywalker.sim.world import World

CORNERS = ("sw", "se", "ne", "nw")  # counter-clockwise around a block
ROUTE_KINDS = ("forward", "left", "right", "crossing", "crowd", "detour")  # what a route asks of the walker
RED_ARRIVAL_S = (1.0, 8.0)  # a crossing route's walker reaches the curb this far into a red phase (uniform, s)
CROSSING_ARRIVALS = ("red", "any")
"""when a crossing route's walker reaches the curb: timed into red (a test of waiting), or anywhere in the cycle
(training runs that also show the curb at green, where a walker walks on: what makes a learned stop read the lamp)"""
APPROACH_S = (15.0, 60.0)  # range of a crossing route's approach to its crossing (metres)
Node = tuple[int, int, str]


@dataclass
class Path:
    """A polyline (N, 2) in world metres with the crossings it uses: (s_enter, s_exit, crossing index)."""

    points: np.ndarray
    crossings: list[tuple[float, float, int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points, dtype=np.float64).reshape(-1, 2)
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
        self.points = pts[keep]
        seg = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        # plain-float copies: walkers query one point at a time, where numpy's per-call overhead dominates
        self._s = self.s.tolist()
        self._p = self.points.tolist()
        self._h = [math.atan2(b[0] - a[0], b[1] - a[1]) for a, b in zip(self._p[:-1], self._p[1:], strict=True)] or [
            0.0
        ]

    @property
    def length(self) -> float:
        return self._s[-1]

    def _seg(self, s: float) -> int:
        return min(max(bisect.bisect_right(self._s, s) - 1, 0), max(len(self._s) - 2, 0))

    def at(self, s: float) -> np.ndarray:
        """Point at arc length `s` (clamped to the ends)."""
        s = min(max(float(s), 0.0), self.length)
        if len(self._p) == 1:
            return np.array(self._p[0])
        i = self._seg(s)
        seg = self._s[i + 1] - self._s[i]
        f = 0.0 if seg <= 0 else (s - self._s[i]) / seg
        (ax, ay), (bx, by) = self._p[i], self._p[i + 1]
        return np.array([ax + f * (bx - ax), ay + f * (by - ay)])

    def heading_at(self, s: float) -> float:
        """Heading (radians from north, clockwise) of the segment at arc length `s`."""
        return self._h[self._seg(min(max(float(s), 0.0), self.length))]

    def project(self, p: np.ndarray, s_hint: float | None = None, window: float = 15.0) -> float:
        """Arc length of the point of the path nearest to `p` (searching ±window around s_hint when given)."""
        px, py = float(p[0]), float(p[1])
        if s_hint is None:
            lo, hi = 0, len(self._p) - 2
        else:
            lo, hi = self._seg(s_hint - window), self._seg(s_hint + window)
        best, best_s = math.inf, 0.0 if s_hint is None else float(s_hint)
        for i in range(lo, hi + 1):
            (ax, ay), (bx, by) = self._p[i], self._p[i + 1]
            dx, dy = bx - ax, by - ay
            den = dx * dx + dy * dy
            f = 0.0 if den <= 1e-12 else min(max(((px - ax) * dx + (py - ay) * dy) / den, 0.0), 1.0)
            qx, qy = ax + f * dx - px, ay + f * dy - py
            d = qx * qx + qy * qy
            si = self._s[i] + f * math.sqrt(den)
            if s_hint is not None and abs(si - s_hint) > window:
                continue
            if d < best:
                best, best_s = d, si
        return best_s

    def prepend(self, p: np.ndarray) -> Path:
        """This path with the point `p` put in front (crossing arc lengths shift accordingly)."""
        shift = float(np.linalg.norm(self.points[0] - np.asarray(p, dtype=np.float64)))
        return Path(
            np.vstack([np.asarray(p, dtype=np.float64)[None], self.points]),
            [(a + shift, b + shift, c) for a, b, c in self.crossings],
        )

    def crossing_ahead(self, s: float, near: tuple[float, float] = (-0.2, 1.0)) -> tuple[float, float, int] | None:
        """The crossing (s_enter, s_exit, index) whose curb lies between `near[0]` and `near[1]` metres ahead of
        arc length `s` (a walker standing at that curb), or None."""
        return next(((a, b, c) for a, b, c in self.crossings if near[0] < a - s < near[1]), None)

    def waypoints(self, spacing: float = 10.0) -> np.ndarray:
        """(M, 2) route waypoints: every corner of the polyline plus points so that none is > spacing apart."""
        out = [self.points[0]]
        for i in range(1, len(self.points)):
            a, b = self.points[i - 1], self.points[i]
            n = max(1, int(math.ceil(np.linalg.norm(b - a) / spacing - 1e-9)))
            out.extend(a + (b - a) * k / n for k in range(1, n + 1))
        return np.asarray(out)


class RoutePlanner:
    """Shortest paths and scenario routes on the sidewalk graph of one `World`."""

    def __init__(self, world: World):
        self.world = world
        self.half = world.sw / 2
        self.edges: dict[Node, list[tuple[Node, float, int | None]]] = {}
        for b in world.blocks:
            for a, c in zip(CORNERS, CORNERS[1:] + CORNERS[:1], strict=True):
                self._add((b.i, b.j, a), (b.i, b.j, c), None)
        for key, ci in world.crossing_at.items():
            axis, k, m, end = key
            if axis == "v":  # road k between block columns k-1 and k, block row m
                ca, cb = ("se", "sw") if end == "s" else ("ne", "nw")
                self._add((k - 1, m, ca), (k, m, cb), ci)
            else:  # road k between block rows k-1 and k, block column m
                ca, cb = ("nw", "sw") if end == "w" else ("ne", "se")
                self._add((m, k - 1, ca), (m, k, cb), ci)

    def _add(self, a: Node, b: Node, crossing: int | None) -> None:
        d = float(np.linalg.norm(self.node_xy(a) - self.node_xy(b)))
        self.edges.setdefault(a, []).append((b, d, crossing))
        self.edges.setdefault(b, []).append((a, d, crossing))

    def node_xy(self, n: Node) -> np.ndarray:
        r = self.world.block(n[0], n[1]).rect
        x = r.x0 + self.half if n[2] in ("sw", "nw") else r.x1 - self.half
        y = r.y0 + self.half if n[2] in ("sw", "se") else r.y1 - self.half
        return np.array([x, y])

    # ------------------------------------------------------------------ paths from node sequences
    def path_through(self, nodes: list[Node], start: np.ndarray | None = None, end: np.ndarray | None = None) -> Path:
        """Polyline through `nodes`, optionally starting/ending at points on the first/last edge."""
        pts = [self.node_xy(n) for n in nodes]
        crossings = []
        s = 0.0
        for a, b in zip(nodes[:-1], nodes[1:], strict=True):
            d, ci = next((d, c) for (n, d, c) in self.edges[a] if n == b)
            if ci is not None:
                crossings.append((s + self.half, s + d - self.half, ci))
            s += d
        if start is not None:
            shift = float(np.linalg.norm(pts[0] - start))
            pts[0] = np.asarray(start, dtype=np.float64)
            crossings = [(a - shift, b - shift, c) for a, b, c in crossings]
        if end is not None:
            pts[-1] = np.asarray(end, dtype=np.float64)
        return Path(np.asarray(pts), crossings)

    def shortest(self, a: Node, b: Node) -> list[Node]:
        """Dijkstra over the sidewalk graph; raises ValueError when b cannot be reached."""
        dist = {a: 0.0}
        prev: dict[Node, Node] = {}
        heap = [(0.0, a)]
        while heap:
            d, n = heapq.heappop(heap)
            if n == b:
                break
            if d > dist.get(n, math.inf):
                continue
            for m, w, _ in self.edges[n]:
                nd = d + w
                if nd < dist.get(m, math.inf):
                    dist[m], prev[m] = nd, n
                    heapq.heappush(heap, (nd, m))
        if b not in dist:
            raise ValueError(f"no sidewalk route from {a} to {b}")
        out = [b]
        while out[-1] != a:
            out.append(prev[out[-1]])
        return out[::-1]

    def side_at(self, p: np.ndarray, max_dist: float = 3.0) -> tuple[Node, Node] | None:
        """The block side (node pair along a sidewalk) nearest to `p`, or None when p is not on a sidewalk side."""
        p = np.asarray(p, dtype=np.float64)
        ax, i = self.world._locate(float(p[0]), self.world.road_x)
        ay, j = self.world._locate(float(p[1]), self.world.road_y)
        if ax != "block" or ay != "block":
            return None
        ring = list(zip(CORNERS, CORNERS[1:] + CORNERS[:1], strict=True))
        best = min(ring, key=lambda e: _seg_dist(p, self.node_xy((i, j, e[0])), self.node_xy((i, j, e[1]))))
        a, b = (i, j, best[0]), (i, j, best[1])
        return (a, b) if _seg_dist(p, self.node_xy(a), self.node_xy(b)) <= max_dist else None

    def nearest_node(self, p: np.ndarray) -> Node:
        p = np.asarray(p, dtype=np.float64)
        return min(self.edges, key=lambda n: float(np.linalg.norm(self.node_xy(n) - p)))

    def plan(self, start: np.ndarray, goal: np.ndarray) -> Path:
        """A sidewalk path from the node nearest `start` to the node nearest `goal`, ending exactly at both."""
        nodes = self.shortest(self.nearest_node(start), self.nearest_node(goal))
        pts = [np.asarray(start, dtype=np.float64)]
        path = self.path_through(nodes)
        shift = float(np.linalg.norm(path.points[0] - pts[0]))
        crossings = [(a + shift, b + shift, c) for a, b, c in path.crossings]
        return Path(np.vstack([pts, path.points, [np.asarray(goal, dtype=np.float64)]]), crossings)

    def random_walk(self, rng: np.random.Generator, start: Node, n_edges: int, first: Node | None = None) -> list[Node]:
        """A node sequence wandering `n_edges` edges without immediate U-turns (crossing with probability ~½)."""
        nodes = [start] if first is None else [start, first]
        while len(nodes) < n_edges + 1:
            here = nodes[-1]
            options = [m for m, _, _ in self.edges[here] if len(nodes) < 2 or m != nodes[-2]]
            nodes.append(options[int(rng.integers(0, len(options)))])
        return nodes

    # ------------------------------------------------------------------ scenario routes
    def scenario(
        self, name: str, rng: np.random.Generator, walk_speed: float = 1.0, crossing_arrival: str = "red"
    ) -> Path:
        """A 50–100 m route of the named scenario, drawn with `rng` (see module docstring); `walk_speed` (m/s)
        is the speed a crossing route is timed for, `crossing_arrival` (`CROSSING_ARRIVALS`) when in the light's
        cycle its walker reaches the curb."""
        if crossing_arrival not in CROSSING_ARRIVALS:
            raise ValueError(
                f"crossing_arrival must be one of {', '.join(CROSSING_ARRIVALS)}, got {crossing_arrival!r}"
            )
        if name not in ROUTE_KINDS:
            raise ValueError(f"unknown scenario {name!r}; choose from {', '.join(ROUTE_KINDS)}")
        if not walk_speed > 0:
            raise ValueError(f"walk_speed must be positive m/s, got {walk_speed}")
        draw = getattr(self, f"_{name}")
        for _ in range(200):
            path = self._crossing(rng, walk_speed, crossing_arrival) if name == "crossing" else draw(rng)
            if path is not None and 50.0 <= path.length <= 100.0 + 1e-6:
                return path
        raise ConfigError(f"could not draw a {name!r} route in this city (blocks too small?)")

    def _side(self, rng: np.random.Generator, with_zone: bool | None = False) -> tuple[Node, Node]:
        """A random directed block side (a → b); with_zone picks sides with (True) or without (False) a zone."""
        zone_sides = self._zone_sides()
        while True:
            b = self.world.blocks[int(rng.integers(0, len(self.world.blocks)))]
            k = int(rng.integers(0, 4))
            a, c = CORNERS[k], CORNERS[(k + 1) % 4]
            pair = ((b.i, b.j, a), (b.i, b.j, c))
            has = frozenset(pair) in zone_sides
            if with_zone is None or has == with_zone:
                return pair if rng.random() < 0.5 else (pair[1], pair[0])

    def _zone_sides(self) -> set[frozenset]:
        """Block sides (as unordered node pairs) that hold a construction zone."""
        out = set()
        ring = list(zip(CORNERS, CORNERS[1:] + CORNERS[:1], strict=True))
        for zi in self.world.zones:
            z = self.world.props[zi]
            p = np.array([z.x, z.y])
            for b in self.world.blocks:
                if b.rect.contains(z.x, z.y):
                    best = min(
                        (((b.i, b.j, c1), (b.i, b.j, c2)) for c1, c2 in ring),
                        key=lambda e: _seg_dist(p, self.node_xy(e[0]), self.node_xy(e[1])),
                    )
                    out.add(frozenset(best))
        return out

    def _forward(self, rng: np.random.Generator, with_zone: bool = False) -> Path | None:
        a, b = self._side(rng, with_zone)
        pa, pb = self.node_xy(a), self.node_xy(b)
        side = float(np.linalg.norm(pb - pa))
        length = float(rng.uniform(50.0, 100.0))
        if side < length + 4.0:
            return None
        s0 = float(rng.uniform(2.0, side - length - 2.0))
        u = (pb - pa) / side
        return Path(np.array([pa + u * s0, pa + u * (s0 + length)]))

    def _detour(self, rng: np.random.Generator) -> Path | None:
        if not self.world.zones:
            raise ConfigError("this city has no construction zones (city.construction_zones = 0): no detour routes")
        return self._forward(rng, with_zone=True)

    def _crowd(self, rng: np.random.Generator) -> Path | None:
        return self._forward(rng)

    def _turn(self, rng: np.random.Generator, left: bool) -> Path | None:
        a, b = self._side(rng)
        # going counter-clockwise around a block keeps it on the left: the turn at the corner is a left turn
        ia, ib = CORNERS.index(a[2]), CORNERS.index(b[2])
        ccw = (ib - ia) % 4 == 1
        if ccw != left:
            a, b = b, a
            ia, ib = ib, ia
        step = 1 if left else -1
        c = (b[0], b[1], CORNERS[(ib + step) % 4])
        if frozenset((b, c)) in self._zone_sides():
            return None  # only detour routes go through construction zones
        pa, pb, pc = self.node_xy(a), self.node_xy(b), self.node_xy(c)
        l1max, l2max = float(np.linalg.norm(pb - pa)) - 2.0, float(np.linalg.norm(pc - pb)) - 2.0
        l1 = float(rng.uniform(20.0, min(60.0, l1max)))
        l2 = float(rng.uniform(max(50.0 - l1, 15.0), min(100.0 - l1, l2max))) if l2max > 15 else 0.0
        if l2 <= 0 or l1 <= 0:
            return None
        start = pb + (pa - pb) / np.linalg.norm(pa - pb) * l1
        end = pb + (pc - pb) / np.linalg.norm(pc - pb) * l2
        return Path(np.array([start, pb, end]))

    def _left(self, rng: np.random.Generator) -> Path | None:
        return self._turn(rng, left=True)

    def _right(self, rng: np.random.Generator) -> Path | None:
        return self._turn(rng, left=False)

    def _crossing(self, rng: np.random.Generator, walk_speed: float = 1.0, arrival: str = "red") -> Path | None:
        """Along a block side, over the crossing at its end and on along the next side; the start is placed so
        that a walker at `walk_speed` from t = 0 reaches the curb `RED_ARRIVAL_S` into a red phase (`arrival`
        "red"), or at a uniformly drawn point of the light's cycle ("any")."""
        a, b = self._side(rng)
        pa, pb = self.node_xy(a), self.node_xy(b)
        u = (pb - pa) / np.linalg.norm(pb - pa)
        across = [(m, d, c) for m, d, c in self.edges[b] if c is not None]
        ahead = [(m, d, c) for m, d, c in across if np.dot(self.node_xy(m) - pb, u) > 0.9 * d]
        if not ahead:
            return None
        m, d, ci = ahead[0]
        nxt = [n for n, _, c in self.edges[m] if c is None and np.dot(self.node_xy(n) - self.node_xy(m), u) > 1.0]
        if not nxt or frozenset((m, nxt[0])) in self._zone_sides():
            return None
        pm, pn = self.node_xy(m), self.node_xy(nxt[0])
        lights, cr = self.world.lights, self.world.crossings[ci]
        into = RED_ARRIVAL_S if arrival == "red" else (0.0, lights.cycle_s)
        arrive = lights.red_start(*cr.intersection, cr.walk_axis) + float(rng.uniform(*into))
        # approach lengths whose curb (half a sidewalk past the node) is reached at `arrive` + n cycles
        options = [(arrive + n * lights.cycle_s) * walk_speed - self.half for n in range(8)]
        l1 = next((x for x in options if APPROACH_S[0] <= x <= APPROACH_S[1]), None)
        if l1 is None:
            return None
        l2max = float(np.linalg.norm(pn - pm)) - 2.0
        lo, hi = max(50.0 - l1 - d, 5.0), min(100.0 - l1 - d, l2max)
        if hi <= lo or l1 > float(np.linalg.norm(pb - pa)) - 2.0:
            return None
        l2 = float(rng.uniform(lo, hi))
        start, end = pb - u * l1, pm + u * l2
        return Path(np.array([start, pb, pm, end]), [(l1 + self.half, l1 + d - self.half, ci)])


def crossings_along(world: World, path: Path, step: float = 0.25) -> Path:
    """`path` with the crossings it walks over, found by sampling it every `step` metres (for routes given as
    points, whose crossings no planner recorded): (s_enter, s_exit, index) per run of samples on one crossing."""
    found: list[tuple[float, float, int]] = []
    current: int | None = None
    for s in np.arange(0.0, path.length + step, step):
        s = min(float(s), path.length)
        p = path.at(s)
        c = world.crossing_index(float(p[0]), float(p[1]))
        if c is not None and c != current:
            found.append((s, s, c))
        elif c is not None:
            found[-1] = (found[-1][0], s, c)
        current = c
    return Path(path.points, found)


def must_wait(
    world: World, path: Path, s: float, t: float, speed: float, near: tuple[float, float] = (-0.2, 1.0)
) -> bool:
    """Whether a walker at arc length `s` of `path` waits at time t at the curb of the crossing ahead (within
    `near` metres of it, `Path.crossing_ahead`): while its light is red, or its green ends before the walker,
    at `speed` m/s, could be across with a second to spare."""
    ahead = path.crossing_ahead(s, near)
    if ahead is None:
        return False
    s_in, s_out, ci = ahead
    cr = world.crossings[ci]
    return world.lights.green_left(*cr.intersection, cr.walk_axis, t) < (s_out - s_in) / speed + 1.0


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    ab = b - a
    f = float(np.clip(np.dot(p - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
    return float(np.linalg.norm(a + f * ab - p))
