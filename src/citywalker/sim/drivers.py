"""Agents that move on their own: a path follower (the recording walker and the expert robot) and a car.

`PathFollower` walks a `Path` as a controlled ORCA agent of the crowd, so it weaves around pedestrians by itself;
static obstacles on its path (construction zones, benches, trees) are avoided, with a `clearance` gap, by a
lateral-offset profile planned once along the path (offsets change at most `SLOPE` metres per metre, so it
swerves early and smoothly). It waits at the curb while the crossing ahead is red or will turn red before it
could cross (`planner.must_wait`; `red_waits` logs the spans of waiting while the light is red). With
`push_every_s` > 0 it is pushed off its path now and then (DART-style noise injection for expert data, off by
default): the carrot drifts sideways at `PUSH_RATE` to a random offset of up to `push_m`,
then is released, and the follower steers back to its path by itself — recorded futures that lead from
off-path places back onto the path, seen by the camera.

`HeadRig` turns a walker's ground motion into a web-video camera: eye height, vertical head bob at the step
frequency, lateral sway and roll at the stride frequency, and slow look-around yaw and pitch. `CarDriver` follows
lane centres of the road grid, turning at intersections and stopping for red/yellow vehicle signals.
Coordinates are world metres (x east, y north); headings radians from north, clockwise.
"""

from __future__ import annotations

import math

import numpy as np

from citywalker.sim.camera import camera_pose
from citywalker.sim.crowd import STRIDE_M, Crowd
from citywalker.sim.planner import Path, must_wait
from citywalker.sim.world import World

SLOPE = 0.35  # max change of the lateral offset per metre along the path
PUSH_RATE = 0.45  # m/s, how fast a push moves the carrot sideways
PUSH_QUIET_M = 8.0  # no push starts this close to the end of the path
OFFSETS = np.round(np.arange(-1.9, 1.91, 0.1), 2)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def lateral_profile(
    world: World, path: Path, radius: float, preferred: float = 0.0, clearance: float = 0.2, step: float = 0.25
) -> tuple:
    """Offsets (metres, + = right of the direction of travel) along `path` that keep a disc of `radius` at least
    `clearance` from static obstacles and on the walkable area. Returns (s samples, offsets).

    The gap holds at the offsets each sample needs; the slope-limited ramps between them are not checked again, so
    where a swerve ramps back past an obstacle on its other side (a curb-strip tree beside a construction zone) the
    gap can shrink there: to 0.6 m with a clearance of 0.8 m in the test city."""
    s = np.arange(0.0, path.length + step, step)
    need = np.zeros_like(s)
    margin = radius + clearance
    for i, si in enumerate(s):
        p = path.at(si)
        h = path.heading_at(si)
        right = np.array([math.cos(h), -math.sin(h)])

        def free(o: float, p=p, right=right) -> bool:
            q = p + o * right
            return world.walkable(q[0], q[1]) and world.nearest_obstacle(q[0], q[1], margin) is None

        if free(preferred):
            need[i] = preferred
            continue
        options = sorted(OFFSETS, key=lambda o: abs(o - preferred))
        need[i] = next((o for o in options if free(float(o))), preferred)
    dev = need - preferred
    # smooth: each sample takes the strongest deviation reachable with the slope limit (a "tent" envelope)
    big = np.abs(dev) > 1e-9
    out = np.zeros_like(dev)
    if big.any():
        idx = np.nonzero(big)[0]
        reach = np.abs(dev[idx])[None, :] - SLOPE * np.abs(s[:, None] - s[idx][None, :])
        best = np.argmax(reach, axis=1)
        val = reach[np.arange(len(s)), best]
        out = np.where(val > 0, np.sign(dev[idx][best]) * val, 0.0)
    return s, out + preferred


class PathFollower:
    """Follows `path` at `speed` as a controlled crowd agent. Call `plan(t)`, then `crowd.step`, then `update()`."""

    def __init__(
        self,
        world: World,
        crowd: Crowd,
        path: Path,
        speed: float,
        radius: float,
        preferred_offset: float = 0.0,
        clearance: float = 0.2,
        push_every_s: float = 0.0,
        push_m: float = 1.2,
        rng: np.random.Generator | None = None,
    ):
        if push_every_s < 0 or push_m < 0 or (push_every_s > 0 and rng is None):
            raise ValueError("PathFollower: push_every_s and push_m must be ≥ 0, and pushes need an rng")
        self.world = world
        self.crowd = crowd
        self.path = path
        self.speed = speed
        self.radius = radius
        self.prof_s, self.prof_o = lateral_profile(world, path, radius, preferred_offset, clearance)
        p0 = path.at(0.0)
        self.agent = crowd.add_controlled(p0[0], p0[1], radius, speed * 1.3)
        self.s = 0.0
        self.heading = path.heading_at(0.0)
        self.pos = p0.copy()
        self.vel = np.zeros(2)
        self.waiting = False
        self.distance = 0.0
        self.push_every_s, self.push_m, self.rng = push_every_s, push_m, rng
        self.push = 0.0  # metres the carrot is pushed to the right of the path now (negative: left)
        self.push_goal = 0.0  # where the current push is heading (0: no push)
        self.push_spans: list[list[float]] = []  # [start, release] seconds of each push's drift
        self.red_waits: list[list[float]] = []  # [start, end] seconds of each wait at a crossing while it shows red
        self._red_open = False
        self._t_last: float | None = None

    @property
    def pushes(self) -> int:
        return len(self.push_spans)

    def offset_at(self, s: float) -> float:
        return float(np.interp(s, self.prof_s, self.prof_o))

    def target_at(self, s: float) -> np.ndarray:
        return self.path.at(s) + self.offset_at(s) * self._right(s)

    @property
    def done(self) -> bool:
        return self.path.length - self.s < 0.5

    def plan(self, t: float) -> None:
        """Set the preferred velocity for the next crowd step (zero while waiting at a red crossing)."""
        self.waiting = must_wait(self.world, self.path, self.s, t, self.speed)
        self._log_red_wait(t)
        dt = 0.0 if self._t_last is None else max(0.0, t - self._t_last)
        self._t_last = t
        if self.waiting or self.done:
            self.crowd.set_pref(self.agent, 0.0, 0.0)
            return
        s_c = min(self.s + 1.2, self.path.length)
        carrot = self.target_at(s_c)
        if self.push_every_s > 0:
            carrot = carrot + self._push(t, dt, s_c) * self._right(s_c)
        d = carrot - self.pos
        n = float(np.hypot(*d))
        remaining = self.path.length - self.s
        v = d / n * min(self.speed, max(remaining, 0.3)) if n > 1e-6 else np.zeros(2)
        self.crowd.set_pref(self.agent, float(v[0]), float(v[1]))

    def _log_red_wait(self, t: float) -> None:
        """Extend `red_waits` while the follower waits at a crossing whose light is red."""
        ahead = self.path.crossing_ahead(self.s) if self.waiting else None
        red = ahead is not None and self.world.crossing_state(ahead[2], t) == "red"
        if red and self._red_open:
            self.red_waits[-1][1] = t
        elif red:
            self.red_waits.append([t, t])
        self._red_open = red

    def _right(self, s: float) -> np.ndarray:
        """Unit vector to the right of the path's direction at arc length s."""
        h = self.path.heading_at(s)
        return np.array([math.cos(h), -math.sin(h)])

    def _push(self, t: float, dt: float, s_c: float) -> float:
        """Advance the push by dt seconds to time t; returns the carrot's sideways push (metres, + = right).

        A push starts at random (rate 1 / `push_every_s`, never within `PUSH_QUIET_M` of the end), grows at
        `PUSH_RATE` towards ±U(0.5, 1) · `push_m`, and is released (back to 0 at once) when reached, or early
        when the pushed carrot would leave the walkable area or touch a static obstacle. `push_spans` logs each
        drift from its start to its release."""
        assert self.rng is not None
        if self.push_goal == 0.0:
            if self.path.length - self.s > PUSH_QUIET_M and self.rng.random() < dt / self.push_every_s:
                side = 1.0 if self.rng.random() < 0.5 else -1.0
                self.push_goal = side * float(self.rng.uniform(0.5, 1.0)) * self.push_m
                self.push_spans.append([t, t])
            return 0.0
        self.push_spans[-1][1] = t
        step = PUSH_RATE * dt
        new = self.push + float(np.clip(self.push_goal - self.push, -step, step))
        q = self.target_at(s_c) + new * self._right(s_c)
        clear = self.world.nearest_obstacle(q[0], q[1], self.radius + 0.2) is None
        if not (clear and self.world.walkable(q[0], q[1])) or abs(new - self.push_goal) < 1e-9:
            self.push = self.push_goal = 0.0
            return 0.0
        self.push = new
        return self.push

    def update(self, dt: float) -> None:
        """Read the agent's new position after the crowd step; advance arc length and heading."""
        new = self.crowd.agent_position(self.agent)
        step = new - self.pos
        self.distance += float(np.hypot(*step))
        self.vel = step / dt if dt > 0 else np.zeros(2)
        self.pos = new
        self.s = max(self.s, self.path.project(new, self.s, window=3.0))
        speed = float(np.hypot(*self.vel))
        if speed > 0.15:
            target = math.atan2(self.vel[0], self.vel[1])
        else:
            target = self.path.heading_at(self.s)
        self.heading = _wrap(self.heading + min(1.0, 4.0 * dt) * _wrap(target - self.heading))


class HeadRig:
    """First-person camera of a walking person (see the module docstring); deterministic given its rng."""

    def __init__(self, rng: np.random.Generator, eye_height: float, pitch_deg: float = -4.0):
        self.eye = eye_height
        self.pitch0 = math.radians(pitch_deg)
        self.phase = float(rng.uniform(0, 2 * math.pi))
        # slow look-around: sums of sinusoids with random periods (seconds) and phases
        self.yaw_waves = [
            (float(rng.uniform(4, 9)), float(rng.uniform(0, 6.3)), math.radians(float(rng.uniform(2, 5))))
        ]
        self.yaw_waves.append(
            (float(rng.uniform(11, 25)), float(rng.uniform(0, 6.3)), math.radians(float(rng.uniform(3, 8))))
        )
        self.pitch_waves = [(float(rng.uniform(5, 13)), float(rng.uniform(0, 6.3)), math.radians(1.5))]
        self.z_smooth: float | None = None

    def pose(
        self, t: float, x: float, y: float, ground_z: float, heading: float, moved: float, dt: float
    ) -> np.ndarray:
        """Camera-to-world pose at time t for a walker at (x, y) who moved `moved` metres during the last dt."""
        self.phase = (self.phase + 2 * math.pi * moved / STRIDE_M) % (2 * math.pi)
        walking = min(1.0, moved / max(dt, 1e-6) / 1.0)
        if self.z_smooth is None:
            self.z_smooth = ground_z
        self.z_smooth += min(1.0, dt / 0.25) * (ground_z - self.z_smooth)  # stepping off a curb is not a jump
        bob = walking * 0.028 * math.cos(2 * self.phase)
        sway = walking * 0.02 * math.sin(self.phase)
        roll = walking * math.radians(0.7) * math.sin(self.phase)
        yaw = heading + sum(a * math.sin(2 * math.pi * t / p + ph) for p, ph, a in self.yaw_waves)
        pitch = self.pitch0 + sum(a * math.sin(2 * math.pi * t / p + ph) for p, ph, a in self.pitch_waves)
        pitch += walking * math.radians(0.4) * math.sin(2 * self.phase)
        right = np.array([math.cos(heading), -math.sin(heading)])
        cx, cy = np.array([x, y]) + sway * right
        return camera_pose(cx, cy, self.z_smooth + self.eye + bob, yaw, pitch, roll)


class CarDriver:
    """Drives the right-hand lane of the road grid, choosing a turn at each intersection; stops on red/yellow.

    The car is not part of the crowd (drivers video only): pedestrians keep to sidewalks and green crossings.
    """

    LANE_M = 2.4  # lane centre from the road centre line

    def __init__(self, world: World, rng: np.random.Generator, speed: float = 9.0):
        self.world = world
        self.rng = rng
        self.speed = speed
        self.k = int(rng.integers(1, world.bx))  # start on north–south road k, heading north from intersection m
        self.m = int(rng.integers(0, world.by))
        self.dir = (0, 1)
        self.v = 0.0
        self._new_leg()
        self.s = float(rng.uniform(0, self.leg.length * 0.5))
        self.pos = self.leg.at(self.s)
        self.heading = self.leg.heading_at(self.s)

    def _centre(self, k: int, m: int) -> np.ndarray:
        w = self.world
        return np.array([(w.road_x[k, 0] + w.road_x[k, 1]) / 2, (w.road_y[m, 0] + w.road_y[m, 1]) / 2])

    def _new_leg(self, start: np.ndarray | None = None) -> None:
        """The lane from the current intersection to the next one in direction self.dir; a turn cuts the corner
        from `start` (where the previous leg ended) to the exit of the intersection."""
        dx, dy = self.dir
        a = self._centre(self.k, self.m)
        b = self._centre(self.k + dx, self.m + dy)
        right = np.array([dy, -dx], dtype=np.float64) * self.LANE_M
        half = self.world.cfg.road_width_m / 2
        exit_ = a + right + np.array([dx, dy], dtype=np.float64) * (half + 1.0)
        pts = [a + right, exit_, b + right] if start is None else [start, exit_, b + right]
        self.leg = Path(np.array(pts))
        self.stop_s = self.leg.length - half - 3.0  # stop line before the next intersection box

    def _next_dir(self) -> tuple[int, int]:
        k, m = self.k + self.dir[0], self.m + self.dir[1]
        dx, dy = self.dir
        options = [(dx, dy), (-dy, dx), (dy, -dx)]  # straight, left, right
        ok = [(a, b) for a, b in options if 0 <= k + a <= self.world.bx and 0 <= m + b <= self.world.by]
        weights = np.array([3.0 if o == (dx, dy) else 1.0 for o in ok])
        return ok[int(self.rng.choice(len(ok), p=weights / weights.sum()))]

    def step(self, t: float, dt: float) -> None:
        k, m = self.k + self.dir[0], self.m + self.dir[1]
        axis = "ns" if self.dir[0] == 0 else "ew"
        state = self.world.lights.vehicle_state(k, m, axis, t)
        limit = self.speed
        if state != "green" and self.s < self.stop_s:
            gap = self.stop_s - self.s
            limit = min(limit, max(0.0, math.sqrt(2 * 2.5 * max(gap - 0.5, 0.0))))
        self.v += float(np.clip(limit - self.v, -4.0 * dt, 2.0 * dt))
        self.s += self.v * dt
        if self.s >= self.leg.length:
            over = self.s - self.leg.length
            end = self.leg.at(self.leg.length)
            self.dir = self._next_dir()
            self.k, self.m = k, m
            self._new_leg(end)
            self.s = over
        self.pos = self.leg.at(self.s)
        target = self.leg.heading_at(self.s)
        self.heading = _wrap(self.heading + min(1.0, 2.5 * dt) * _wrap(target - self.heading))
