"""The closed-loop environment: a robot with a camera, GPS, compass and odometry in the simulated city.

```python
env = Env(SimConfig())                         # one city per config seed; renderer and crowd built once
obs = env.reset(seed=0, scenario="left")      # or route=[(lat, lon), ...]
obs, done, info = env.step(v=1.0, omega=0.2)  # m/s, rad/s (positive turns left, counter-clockwise from above)
env.episode                                   # EpisodeRecord: outcome, trajectory, collisions, red lights, ...
```
Each step holds (v, ω) for 1 / control_hz seconds, integrated in 50 ms sub-steps; pedestrians move in the same
sub-steps and treat the robot as an ORCA agent. An episode ends on success (within `SUCCESS_RADIUS_M` of the final
waypoint), collision (buildings, props, pedestrians), leaving the walkable area (sidewalks and zebra crossings), or
timeout. Entering a crossing on red is counted, not ended (`red_light_crossings`); so is every red phase the
robot meets at a light-controlled crossing of its route — within `APPROACH_M` of its band, not yet on it, while
it shows red (`red_light_encounters`; a robot that stops short of the curb has met it too): a violation rate is
taken over the routes that met red, since a route whose light happened to be green proves nothing.

Frames: ground truth is in the world frame (x east, y north, heading radians from north, clockwise); odometry is
in the agent frame of the episode start (x right, y forward, heading from +y towards +x, as in
`citywalker.geometry`), and drifts when `SimConfig.odometry_drift` > 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from citywalker.geometry import GeoReference, to_agent_frame, wrap_angle
from citywalker.sim.camera import camera_pose, intrinsics_of
from citywalker.sim.config import SimConfig
from citywalker.sim.crowd import PED_RADIUS, Crowd
from citywalker.sim.gps import GpsFix, GpsModel
from citywalker.sim.planner import ROUTE_KINDS, Path, RoutePlanner, crossings_along
from citywalker.sim.renderer import Renderer
from citywalker.sim.textures import load as load_textures
from citywalker.sim.world import CROSSWALK, SIDEWALK, World

SUCCESS_RADIUS_M = 5.0
SUBSTEP_S = 0.05
CROWD_DT_S = 0.1
ROUTE_SPACING_M = 10.0
CROWD_EXTRA = 25  # pedestrians added along the route in the "crowd" scenario
APPROACH_M = 10.0  # on a crossing's approach: within this distance of its band, before stepping on it


@dataclass(frozen=True)
class Observation:
    """What the robot senses at time t (seconds since reset)."""

    t: float
    frame: np.ndarray  # (H, W, 3) uint8 RGB
    gps: GpsFix | None  # None between updates and on dropouts
    odometry: tuple[float, float, float]  # x right, y forward (m), heading (rad, clockwise) in the start frame
    compass: float  # radians from north, clockwise, in [0, 2π)


@dataclass(frozen=True)
class RobotState:
    """Ground-truth robot pose: world metres (x east, y north), heading radians from north, clockwise."""

    x: float
    y: float
    heading: float


@dataclass
class EpisodeRecord:
    """What happened in one episode. `trajectory` is (N, 4): t, x east, y north (m), heading (rad from north).

    `red_lights`: one {t, crossing} per entry onto a crossing on red. `red_phases`: one {t, crossing, waited_s,
    entered_on} per red phase met at a crossing of the route (t: when it was met; waited_s: seconds spent at
    that curb while red; entered_on: the light's state when the robot stepped on the crossing, None if it never
    did)."""

    seed: int
    scenario: str | None
    route: list[tuple[float, float]]
    route_length: float
    outcome: str | None = None  # success | collision | timeout | off_walkable; None while running
    trajectory: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    collisions: list[dict[str, Any]] = field(default_factory=list)
    red_light_crossings: int = 0
    red_lights: list[dict[str, Any]] = field(default_factory=list)
    red_light_encounters: int = 0
    red_phases: list[dict[str, Any]] = field(default_factory=list)
    time: float = 0.0
    path_length: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able summary (trajectory as a list of rows)."""
        return {
            "seed": self.seed,
            "scenario": self.scenario,
            "route": [list(p) for p in self.route],
            "route_length": self.route_length,
            "outcome": self.outcome,
            "time": self.time,
            "path_length": self.path_length,
            "collisions": self.collisions,
            "red_light_crossings": self.red_light_crossings,
            "red_lights": self.red_lights,
            "red_light_encounters": self.red_light_encounters,
            "red_phases": self.red_phases,
            "trajectory": self.trajectory.round(4).tolist(),
        }


class Env:
    """A closed-loop episode runner over one simulated city (see the module docstring)."""

    def __init__(self, cfg: SimConfig | None = None, render: bool = True):
        self.cfg = cfg or SimConfig()
        self.cfg.validate()
        self.world = World.generate(self.cfg.city, self.cfg.seed)
        self.planner = RoutePlanner(self.world)
        self.geo: GeoReference = self.world.geo
        self.intrinsics = intrinsics_of(self.cfg.camera)
        self.renderer = (
            Renderer(self.world, self.cfg.look, load_textures(self.cfg.look.textures, self.cfg.seed))
            if render
            else None
        )
        self.crowd = Crowd(self.world, self.planner, CROWD_DT_S)
        self.episode: EpisodeRecord | None = None
        self._route_xy = np.zeros((0, 2))
        self._robot_agent = -1

    # ------------------------------------------------------------------ episode
    @property
    def route(self) -> list[tuple[float, float]]:
        """The episode's GPS waypoints (lat, lon), ≤ 10 m apart, last = the goal."""
        return [(float(a), float(b)) for a, b in self.geo.to_latlon(self._route_xy)]

    @property
    def route_xy(self) -> np.ndarray:
        """(M, 2) the route waypoints in world metres."""
        return self._route_xy.copy()

    @property
    def pose(self) -> RobotState:
        return RobotState(self._x, self._y, self._h)

    @property
    def t(self) -> float:
        return self._t

    def camera_pose(self) -> np.ndarray:
        """Camera-to-world 4×4 (OpenCV axes) of the robot camera now."""
        c = self.cfg.camera
        z = self.world.ground_z(self._x, self._y) + c.height_m
        return camera_pose(self._x, self._y, z, self._h, math.radians(c.pitch_deg))

    def reset(
        self,
        seed: int = 0,
        scenario: str | None = "forward",
        route: list[tuple[float, float]] | None = None,
        walk_speed: float = 1.0,
    ) -> Observation:
        """Start an episode: a scenario route drawn with `seed`, or the given GPS route (start = first point).
        `walk_speed` (m/s): the speed a drawn crossing route is timed for (`RoutePlanner.scenario`)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.cfg.seed, int(seed), 0xE9]))
        if route is not None:
            if len(route) < 2:
                raise ValueError("a route needs at least two (lat, lon) waypoints")
            xy = self.geo.to_local(np.array([p[0] for p in route]), np.array([p[1] for p in route]))
            path = crossings_along(self.world, Path(xy))
            scenario = None
            self._route_xy = np.asarray(xy, dtype=np.float64)
        else:
            if scenario not in ROUTE_KINDS:
                raise ValueError(f"unknown scenario {scenario!r}; choose from {', '.join(ROUTE_KINDS)}")
            path = self.planner.scenario(scenario, rng, walk_speed)
            self._route_xy = path.waypoints(ROUTE_SPACING_M)
        self.path = path
        self._x, self._y = (float(v) for v in path.points[0])
        self._h = path.heading_at(0.0)
        self._t = 0.0
        self._rng = rng
        self.crowd.reset()
        start = np.array([self._x, self._y])
        self.crowd.spawn(rng, self.cfg.pedestrians, clear_of=start)
        if scenario == "crowd":
            self.crowd.spawn_along(rng, path, CROWD_EXTRA, clear_of=start)
        self._robot_agent = self.crowd.add_external(self._x, self._y, self.cfg.robot_radius_m)
        self.gps = GpsModel(self.cfg.gps, self.geo, rng)
        self._start = (np.array([self._x, self._y]), self._h)
        self._odo = np.zeros(3)
        self._crossing: int | None = None
        self._met: dict[int, dict[str, Any]] = {}  # crossing → its red-phase record
        self._entered: set[int] = set()
        timeout = self.cfg.timeout_s or 30.0 + path.length / 0.4
        self._timeout = timeout
        self.episode = EpisodeRecord(int(seed), scenario, self.route, float(path.length))
        self.episode.trajectory = np.array([[0.0, self._x, self._y, self._h]])
        return self._observe()

    def step(self, v: float, omega: float) -> tuple[Observation, bool, dict[str, Any]]:
        """Hold (v m/s, ω rad/s; ω > 0 turns left) for one control period. Returns (obs, done, info)."""
        ep = self.episode
        if ep is None:
            raise RuntimeError("call reset() before step()")
        if ep.outcome is not None:
            raise RuntimeError(f"the episode has ended ({ep.outcome}); call reset()")
        v = float(np.clip(v, -self.cfg.max_speed_mps, self.cfg.max_speed_mps))
        omega = float(np.clip(omega, -self.cfg.max_omega_rps, self.cfg.max_omega_rps))
        period = 1.0 / self.cfg.control_hz
        n_sub = max(1, int(math.ceil(period / SUBSTEP_S - 1e-9)))
        dt = period / n_sub
        crowd_clock = 0.0
        events: list[dict[str, Any]] = []
        for _ in range(n_sub):
            h_mid = self._h - omega * dt / 2  # ω > 0 is counter-clockwise: the clockwise heading decreases
            dx, dy = v * dt * math.sin(h_mid), v * dt * math.cos(h_mid)
            self._x += dx
            self._y += dy
            self._h = float(wrap_angle(self._h - omega * dt))
            self._t += dt
            ep.path_length += abs(v) * dt
            self._integrate_odometry(v * dt, -omega * dt)
            self.crowd.set_external(self._robot_agent, self._x, self._y, dx / dt, dy / dt)
            crowd_clock += dt
            if crowd_clock >= CROWD_DT_S - 1e-9:
                self.crowd.step(self._t, crowd_clock, self._rng)
                crowd_clock = 0.0
            outcome = self._check(events, dt)
            if outcome is not None:
                ep.outcome = outcome
                break
        if ep.outcome is None and self._t >= self._timeout - 1e-9:
            ep.outcome = "timeout"
        ep.time = self._t
        ep.trajectory = np.vstack([ep.trajectory, [self._t, self._x, self._y, self._h]])
        obs = self._observe()
        goal = self._route_xy[-1]
        info = {
            "outcome": ep.outcome,
            "distance_to_goal": float(math.hypot(goal[0] - self._x, goal[1] - self._y)),
            "events": events,
            "pose": self.pose,
        }
        return obs, ep.outcome is not None, info

    # ------------------------------------------------------------------ internals
    def _check(self, events: list[dict[str, Any]], dt: float) -> str | None:
        ep = self.episode
        assert ep is not None
        x, y, r = self._x, self._y, self.cfg.robot_radius_m
        hit = self.world.nearest_obstacle(x, y, r)
        if hit is None:
            peds = self.crowd.positions()
            if len(peds):
                d = np.hypot(peds[:, 0] - x, peds[:, 1] - y)
                i = int(np.argmin(d))
                if d[i] < r + PED_RADIUS:
                    hit = ("pedestrian", float(d[i] - r - PED_RADIUS))
        if hit is not None:
            rec = {"t": round(self._t, 3), "x": x, "y": y, "with": hit[0]}
            ep.collisions.append(rec)
            events.append({"collision": rec})
            return "collision"
        surf = self.world.surface(x, y)
        ci = self.world.crossing_index(x, y) if surf == CROSSWALK else None
        self._red_phases(x, y, ci, events, dt)
        if ci is not None and ci != self._crossing and self.world.crossing_state(ci, self._t) == "red":
            ep.red_light_crossings += 1
            rec = {"t": round(self._t, 3), "crossing": ci}
            ep.red_lights.append(rec)
            events.append({"red_light": rec})
        self._crossing = ci
        if surf not in (SIDEWALK, CROSSWALK):
            events.append({"off_walkable": surf})
            return "off_walkable"
        goal = self._route_xy[-1]
        if math.hypot(goal[0] - x, goal[1] - y) <= SUCCESS_RADIUS_M:
            return "success"
        return None

    def _red_phases(self, x: float, y: float, on: int | None, events: list[dict[str, Any]], dt: float) -> None:
        """Meet red phases at the route's crossings not yet stepped on; note the light when stepping on one."""
        ep = self.episode
        assert ep is not None
        for _, _, c in self.path.crossings:
            if c in self._entered:
                continue
            state = self.world.crossing_state(c, self._t)
            near = on == c or self.world.crossings[c].rect.distance(x, y) <= APPROACH_M
            if state == "red" and near:
                rec = self._met.get(c)
                if rec is None:
                    rec = self._met[c] = {"t": round(self._t, 3), "crossing": c, "waited_s": 0.0, "entered_on": None}
                    ep.red_phases.append(rec)
                    ep.red_light_encounters += 1
                    events.append({"red_phase": rec})
                if on != c:
                    rec["waited_s"] = round(rec["waited_s"] + dt, 3)
            if on == c:
                self._entered.add(c)
                if c in self._met:
                    self._met[c]["entered_on"] = state

    def _integrate_odometry(self, ds: float, dh: float) -> None:
        """Dead reckoning in the start frame: forward distance ds, clockwise heading change dh."""
        drift = self.cfg.odometry_drift
        if drift > 0:
            ds *= 1.0 + drift * float(self._rng.standard_normal())
            dh *= 1.0 + drift * float(self._rng.standard_normal())
        h = self._odo[2] + dh / 2
        self._odo[0] += ds * math.sin(h)
        self._odo[1] += ds * math.cos(h)
        self._odo[2] = float(wrap_angle(self._odo[2] + dh))

    def _observe(self) -> Observation:
        frame = self.render()
        fix = self.gps.update(self._t, np.array([self._x, self._y]))
        sigma = math.radians(self.cfg.compass_sigma_deg)
        compass = (self._h + (sigma * float(self._rng.standard_normal()) if sigma > 0 else 0.0)) % (2 * math.pi)
        return Observation(
            self._t, frame, fix, (float(self._odo[0]), float(self._odo[1]), float(self._odo[2])), compass
        )

    def render(self) -> np.ndarray:
        """The robot camera's current view (H, W, 3) uint8; black when the env was built with render=False."""
        c = self.cfg.camera
        if self.renderer is None:
            return np.zeros((c.height, c.width, 3), np.uint8)
        return self.renderer.render(
            self.camera_pose(), self.intrinsics, c.width, c.height, self._t, self.crowd.instances(self.world)
        )

    def red_crossing_near(self, max_m: float) -> bool:
        """Whether a crossing of the route that the robot has not yet stepped on lies within `max_m` metres of it
        and shows red now (the truth a stop at red is judged by)."""
        return any(
            c not in self._entered
            and self.world.crossings[c].rect.distance(self._x, self._y) <= max_m
            and self.world.crossing_state(c, self._t) == "red"
            for _, _, c in self.path.crossings
        )

    def render_at(self, x: float, y: float, heading: float) -> np.ndarray:
        """The robot camera's view (H, W, 3) uint8 from another pose (world metres, heading from north,
        clockwise), now, with the crowd where it is: e.g. the images of a route's topological map."""
        saved = self._x, self._y, self._h
        self._x, self._y, self._h = float(x), float(y), float(heading)
        try:
            return self.render()
        finally:
            self._x, self._y, self._h = saved

    def odometry_truth(self) -> tuple[float, float, float]:
        """Drift-free odometry: the true pose in the start frame (x right, y forward, heading clockwise)."""
        p0, h0 = self._start
        xy = to_agent_frame(np.array([self._x, self._y]), p0, h0)
        return float(xy[0]), float(xy[1]), float(wrap_angle(self._h - h0))

    def close(self) -> None:
        if self.renderer is not None:
            self.renderer.release()
            self.renderer = None
