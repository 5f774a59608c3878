"""Pedestrians: ORCA agents (pyrvo) that walk the sidewalk network, wait at red lights and avoid each other, the
static obstacles and any externally driven agent (the robot, the recording walker).

Each pedestrian follows its own `Path` (a random walk over the sidewalk graph, extended as it goes) towards a
carrot 1.5 m ahead, offset sideways by a personal lane offset; ORCA turns that preferred velocity into a
collision-free one. Buildings are ORCA obstacles, and after every step anyone found inside a lot is pushed back
out, so nobody is ever inside a building. Positions are world metres (x east, y north).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from citywalker.errors import MissingDependencyError
from citywalker.sim.planner import Path, RoutePlanner, must_wait
from citywalker.sim.renderer import PedestrianInstances
from citywalker.sim.world import World

PED_RADIUS = 0.28
ROBOT_BERTH_M = 0.25
"""extra radius pedestrians give an externally driven agent (the robot) in their ORCA planning. ORCA lets each
of two agents take half of the avoidance, but the robot is driven by its owner and never takes its half: without
the berth pedestrians overtaking from behind walked into its back and oncoming ones grazed it. The collision
check of `citywalker.sim.env` keeps the true radius."""
STRIDE_M = 1.45  # distance per full gait cycle (two steps)
CLEAR_M = 2.0  # no pedestrian is spawned closer than this to the robot's start


def _rvo():
    try:
        import pyrvo
    except ImportError as e:
        raise MissingDependencyError("pedestrians need pyrvo (ORCA): pip install pyrvo") from e
    return pyrvo


@dataclass
class Walker:
    """State of one simulated pedestrian."""

    agent: int
    path: Path
    nodes: list
    s: float
    speed: float
    offset: float
    heading: float
    phase: float
    scale: float
    colours: np.ndarray  # (3, 3) shirt, trousers, skin
    waiting: bool = False


class Crowd:
    """All pedestrians of one episode. `step(t, dt)` advances them; `instances()` gives their render state."""

    def __init__(self, world: World, planner: RoutePlanner, dt: float = 0.1):
        self.world = world
        self.planner = planner
        rvo = _rvo()
        self.sim = rvo.RVOSimulator(dt, 5.0, 10, 2.0, 0.8, PED_RADIUS, 2.0)
        for lot in world.lots():
            self.sim.add_obstacle(lot.ccw())
        for p in world.solid_props():
            # circles as squares of the same radius: ORCA's obstacle tree is built in ~quadratic time in edges
            if p.shape == "circle":
                r = p.radius
                self.sim.add_obstacle([(p.x - r, p.y - r), (p.x + r, p.y - r), (p.x + r, p.y + r), (p.x - r, p.y + r)])
            else:
                self.sim.add_obstacle(p.footprint())
        self.sim.process_obstacles()
        self.walkers: list[Walker] = []
        self.external: dict[int, tuple[float, float, float, float]] = {}
        self._free: list[int] = []  # parked agent ids, reused by later episodes (see reset)
        self._used: list[int] = []
        self._lots = np.array([[r.x0, r.y0, r.x1, r.y1] for r in world.lots()])

    # ------------------------------------------------------------------ population
    def reset(self) -> None:
        """Remove every agent (obstacles stay: they are the city's).

        Agents are parked far outside the city and reused rather than cleared: pyrvo's clear_agents leaves stale
        agents in its neighbour tree, and rebuilding the simulator would redo the obstacle tree (about a second).
        A parked agent has no neighbours, so it cannot influence the agents of the next episode.
        """
        for agent in self._used:
            self.sim.set_agent_position(agent, (1.0e6 + 10.0 * agent, 1.0e6))
            self.sim.set_agent_velocity(agent, (0.0, 0.0))
            self.sim.set_agent_pref_velocity(agent, (0.0, 0.0))
        self._free = sorted(self._free + self._used)
        self._used = []
        self.walkers = []
        self.external = {}

    def _new_agent(self, x: float, y: float, radius: float = PED_RADIUS, max_speed: float = 2.0) -> int:
        agent = self._free.pop(0) if self._free else self.sim.add_agent((float(x), float(y)))
        self.sim.set_agent_position(agent, (float(x), float(y)))
        self.sim.set_agent_velocity(agent, (0.0, 0.0))
        self.sim.set_agent_pref_velocity(agent, (0.0, 0.0))
        self.sim.set_agent_radius(agent, float(radius))
        self.sim.set_agent_max_speed(agent, float(max_speed))
        self._used.append(agent)
        return agent

    def spawn(self, rng: np.random.Generator, n: int, clear_of: np.ndarray | None = None) -> None:
        """Add `n` pedestrians at random free places on the sidewalks, each with its own walk; none closer than
        `CLEAR_M` to the point `clear_of` (where the robot starts: a pedestrian born on it is no contact)."""
        nodes = list(self.planner.edges)
        added = 0
        tries = 0
        while added < n and tries < n * 20:
            tries += 1
            a = nodes[int(rng.integers(0, len(nodes)))]
            side = [m for m, _, c in self.planner.edges[a] if c is None]
            b = side[int(rng.integers(0, len(side)))]
            pa, pb = self.planner.node_xy(a), self.planner.node_xy(b)
            f = float(rng.uniform(0.05, 0.95))
            p = pa + f * (pb - pa)
            if self._spawn_at(rng, p, [a, b], clear_of):
                added += 1

    def spawn_along(self, rng: np.random.Generator, path: Path, n: int, clear_of: np.ndarray | None = None) -> None:
        """Add `n` pedestrians on the sidewalk stretches of `path` (a crowd where the robot goes); `clear_of` as
        in `spawn`."""
        added = tries = 0
        while added < n and tries < n * 20:
            tries += 1
            p = path.at(float(rng.uniform(0, path.length)))
            edge = self.planner.side_at(p)
            if edge is None:
                continue
            if rng.random() < 0.5:
                edge = (edge[1], edge[0])
            if self._spawn_at(rng, p, list(edge), clear_of):
                added += 1

    def _spawn_at(
        self, rng: np.random.Generator, p: np.ndarray, first_edge: list, clear_of: np.ndarray | None = None
    ) -> bool:
        offset = float(rng.uniform(-1.3, 1.3))
        heading_edge = self.planner.node_xy(first_edge[1]) - self.planner.node_xy(first_edge[0])
        h = math.atan2(heading_edge[0], heading_edge[1])
        q = p + offset * np.array([math.cos(h), -math.sin(h)])
        if self.world.nearest_obstacle(q[0], q[1], PED_RADIUS + 0.05) is not None or not self.world.walkable(*q):
            return False
        if clear_of is not None and np.hypot(*(q - clear_of)) < CLEAR_M:
            return False
        if any(np.hypot(*(self.position(w) - q)) < 2 * PED_RADIUS + 0.1 for w in self.walkers[-200:]):
            return False
        nodes = self.planner.random_walk(rng, first_edge[0], 12, first=first_edge[1])
        path = self._path(p, nodes[1:])
        agent = self._new_agent(float(q[0]), float(q[1]))
        skin = np.array([[0.95, 0.8, 0.68], [0.82, 0.62, 0.48], [0.6, 0.42, 0.3], [0.38, 0.26, 0.18]])[
            int(rng.integers(0, 4))
        ]
        colours = np.stack([rng.uniform(0.1, 0.9, 3), rng.uniform(0.05, 0.5, 3) * [1, 1, 1.3], skin])
        self.walkers.append(
            Walker(
                agent,
                path,
                nodes[1:],
                0.0,
                float(rng.uniform(1.05, 1.5)),
                offset,
                h,
                float(rng.uniform(0, 2 * math.pi)),
                float(rng.uniform(0.9, 1.08)),
                colours,
            )
        )
        return True

    def _path(self, start: np.ndarray, nodes: list) -> Path:
        return self.planner.path_through(nodes, start=None).prepend(start)

    def add_external(self, x: float, y: float, radius: float) -> int:
        """An agent moved by its owner (the robot): pedestrians see and avoid it, with `ROBOT_BERTH_M` to spare.
        Returns its agent id."""
        agent = self._new_agent(x, y, radius + ROBOT_BERTH_M, 10.0)
        self.external[agent] = (x, y, 0.0, 0.0)
        return agent

    def set_external(self, agent: int, x: float, y: float, vx: float, vy: float) -> None:
        self.external[agent] = (float(x), float(y), float(vx), float(vy))

    def add_controlled(self, x: float, y: float, radius: float, max_speed: float) -> int:
        """An ORCA agent whose preferred velocity its owner sets (`set_pref`): it avoids everyone itself."""
        return self._new_agent(x, y, radius, max_speed)

    def set_pref(self, agent: int, vx: float, vy: float) -> None:
        self.sim.set_agent_pref_velocity(agent, (float(vx), float(vy)))

    def agent_position(self, agent: int) -> np.ndarray:
        p = self.sim.get_agent_position(agent)
        return np.array([p.x, p.y])

    def agent_velocity(self, agent: int) -> np.ndarray:
        v = self.sim.get_agent_velocity(agent)
        return np.array([v.x, v.y])

    # ------------------------------------------------------------------ dynamics
    def position(self, w: Walker) -> np.ndarray:
        return self.agent_position(w.agent)

    def positions(self) -> np.ndarray:
        """(N, 2) world metres of every pedestrian."""
        if not self.walkers:
            return np.zeros((0, 2))
        return np.array([[p.x, p.y] for p in (self.sim.get_agent_position(w.agent) for w in self.walkers)])

    def step(self, t: float, dt: float, rng: np.random.Generator) -> None:
        """Advance everyone by dt seconds at simulated time t (lights are read at t)."""
        self.sim.set_time_step(float(dt))
        for agent, (x, y, vx, vy) in self.external.items():
            self.sim.set_agent_position(agent, (x, y))
            self.sim.set_agent_velocity(agent, (vx, vy))
            self.sim.set_agent_pref_velocity(agent, (vx, vy))
        before = self.positions()
        for w, pos in zip(self.walkers, before, strict=True):
            self._steer(w, pos, t, rng)
        self.sim.do_step()
        after = self.positions()
        if len(after):
            after = self._push_out_of_lots(after)
        for i, w in enumerate(self.walkers):
            d = after[i] - before[i]
            dist = float(np.hypot(*d))
            w.phase = (w.phase + 2 * math.pi * dist / STRIDE_M) % (2 * math.pi)
            if dist > 0.02 * dt:
                target = math.atan2(d[0], d[1])
                w.heading += 0.3 * (((target - w.heading) + math.pi) % (2 * math.pi) - math.pi)
        for agent, (x, y, _, _) in self.external.items():
            self.sim.set_agent_position(agent, (x, y))

    def _steer(self, w: Walker, pos: np.ndarray, t: float, rng: np.random.Generator) -> None:
        """Set w's preferred velocity towards its carrot; `pos` (2,) is its current position."""
        w.s = w.path.project(pos, w.s, window=4.0)
        if w.path.length - w.s < 15.0:
            self._extend(w, pos, rng)
        w.waiting = must_wait(self.world, w.path, w.s, t, w.speed, near=(-0.3, 1.2))
        if w.waiting:
            self.sim.set_agent_pref_velocity(w.agent, (0.0, 0.0))
            return
        ahead = w.s + 1.5
        carrot = w.path.at(ahead)
        h = w.path.heading_at(ahead)
        on_crossing = any(s_in - 1.0 < ahead < s_out + 1.0 for s_in, s_out, _ in w.path.crossings)
        off = float(np.clip(w.offset, -0.9, 0.9)) if on_crossing else w.offset
        carrot = carrot + off * np.array([math.cos(h), -math.sin(h)])
        d = carrot - pos
        n = float(np.hypot(*d))
        v = d / n * w.speed if n > 1e-6 else np.zeros(2)
        self.sim.set_agent_pref_velocity(w.agent, (float(v[0]), float(v[1])))

    def _extend(self, w: Walker, pos: np.ndarray, rng: np.random.Generator) -> None:
        """Replace a walker's path by the rest of it plus a fresh random walk (keeps arc lengths local)."""
        nodes = self.planner.random_walk(rng, w.nodes[-2], 10, first=w.nodes[-1])
        w.nodes = nodes
        w.path = self._path(pos.copy(), nodes[1:])
        w.s = 0.0

    def _push_out_of_lots(self, pos: np.ndarray) -> np.ndarray:
        """Move anyone whose disc overlaps a lot to the nearest point just outside it."""
        r = PED_RADIUS
        L = self._lots
        x, y = pos[:, 0:1], pos[:, 1:2]
        inside = (x > L[:, 0] - r) & (x < L[:, 2] + r) & (y > L[:, 1] - r) & (y < L[:, 3] + r)
        for i, j in zip(*np.nonzero(inside), strict=True):
            x0, y0, x1, y1 = L[j]
            px, py = pos[i]
            moves = [
                (x0 - r - 0.01 - px, 0.0),
                (x1 + r + 0.01 - px, 0.0),
                (0.0, y0 - r - 0.01 - py),
                (0.0, y1 + r + 0.01 - py),
            ]
            dx, dy = min(moves, key=lambda m: abs(m[0]) + abs(m[1]))
            pos[i] = (px + dx, py + dy)
            self.sim.set_agent_position(self.walkers[i].agent, (float(pos[i, 0]), float(pos[i, 1])))
        return pos

    # ------------------------------------------------------------------ views
    def instances(self, world: World) -> PedestrianInstances:
        """Render state of every pedestrian (feet on the local ground height)."""
        n = len(self.walkers)
        pos = self.positions()
        z = np.array([world.ground_z(x, y) for x, y in pos]) if n else np.zeros(0)
        return PedestrianInstances(
            pos=np.column_stack([pos, z]) if n else np.zeros((0, 3)),
            heading=np.array([w.heading for w in self.walkers]),
            phase=np.array([w.phase for w in self.walkers]),
            amplitude=np.array([0.0 if w.waiting else 0.45 for w in self.walkers]),
            scale=np.array([w.scale for w in self.walkers]),
            colours=np.array([w.colours for w in self.walkers]) if n else np.zeros((0, 3, 3)),
        )


def lerp_instances(a: PedestrianInstances, b: PedestrianInstances, f: float) -> PedestrianInstances:
    """Render state a fraction f ∈ [0, 1] of the way from a to b (same pedestrians; angles the short way round)."""
    if len(a.heading) != len(b.heading):
        return b
    dh = (b.heading - a.heading + math.pi) % (2 * math.pi) - math.pi
    dp = (b.phase - a.phase) % (2 * math.pi)
    return PedestrianInstances(
        pos=a.pos + f * (b.pos - a.pos),
        heading=a.heading + f * dh,
        phase=a.phase + f * dp,
        amplitude=a.amplitude + f * (b.amplitude - a.amplitude),
        scale=b.scale,
        colours=b.colours,
    )
