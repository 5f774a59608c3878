"""Closed-loop episodes, the crowd, and determinism."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from citywalker.geometry import GeoReference
from citywalker.sim import Env
from citywalker.sim.crowd import PED_RADIUS, Crowd
from citywalker.sim.env import APPROACH_M
from citywalker.sim.planner import RoutePlanner
from citywalker.sim.world import World

from .conftest import small_config


def pursue(env: Env, speed: float = 1.2, max_steps: int = 2000):
    """Drive along the route with ground-truth pure pursuit until the episode ends."""
    wps, wi = env.route_xy, 0
    for _ in range(max_steps):
        p = env.pose
        while wi < len(wps) - 1 and math.hypot(wps[wi][0] - p.x, wps[wi][1] - p.y) < 2.0:
            wi += 1
        d = wps[wi] - [p.x, p.y]
        err = (math.atan2(d[0], d[1]) - p.heading + math.pi) % (2 * math.pi) - math.pi
        obs, done, info = env.step(speed, -2.0 * err)  # clockwise error → turn left (ω > 0) when err < 0
        if done:
            return obs, info
    raise AssertionError("episode did not end")


@pytest.fixture(scope="module")
def quiet() -> Env:
    """No pedestrians, no rendering: fast episodes for outcome checks."""
    e = Env(small_config(pedestrians=0), render=False)
    yield e
    e.close()


def test_reset_observation_contract(env):
    obs = env.reset(seed=2, scenario="left")
    c = env.cfg.camera
    assert obs.frame.shape == (c.height, c.width, 3) and obs.frame.dtype == np.uint8
    assert obs.t == 0.0 and obs.odometry == (0.0, 0.0, 0.0)
    assert obs.gps is None or isinstance(obs.gps.lat, float)
    assert isinstance(env.geo, GeoReference)
    route = env.route
    assert len(route) >= 2 and all(len(p) == 2 for p in route)
    assert 50 <= env.episode.route_length <= 100
    xy = env.geo.to_local(np.array([p[0] for p in route]), np.array([p[1] for p in route]))
    assert np.allclose(xy, env.route_xy, atol=1e-6)
    assert 0 <= obs.compass < 2 * math.pi and abs(obs.compass - env.pose.heading % (2 * math.pi)) < 1e-9


def test_same_seed_same_frames_and_poses(env):
    def run():
        env.reset(seed=5, scenario="crowd")
        h = hashlib.sha256()
        for i in range(15):
            obs, done, _ = env.step(1.0, 0.1 * math.sin(i))
            h.update(obs.frame.tobytes())
            h.update(env.camera_pose().tobytes())
        return h.hexdigest(), env.crowd.positions().copy()

    a, b = run(), run()
    assert a[0] == b[0] and np.array_equal(a[1], b[1])
    other = Env(small_config(camera=env.cfg.camera))  # a second city from the same config is the same city
    try:
        other.reset(seed=5, scenario="crowd")
        h = hashlib.sha256()
        for i in range(15):
            obs, _, _ = other.step(1.0, 0.1 * math.sin(i))
            h.update(obs.frame.tobytes())
            h.update(other.camera_pose().tobytes())
        assert h.hexdigest() == a[0]
    finally:
        other.close()


def test_step_kinematics_and_odometry(quiet):
    quiet.reset(seed=1, scenario="forward")
    p0 = quiet.pose
    quiet.step(0.0, 0.5)  # turn left on the spot for one control period
    dt = 1.0 / quiet.cfg.control_hz
    assert quiet.pose.heading == pytest.approx(((p0.heading - 0.5 * dt + math.pi) % (2 * math.pi)) - math.pi)
    quiet.step(1.0, 0.0)
    x, y, h = quiet.episode.trajectory[-1, 1:]
    dxy = math.hypot(x - p0.x, y - p0.y)
    assert dxy == pytest.approx(1.0 * dt, rel=1e-6)
    odo = quiet._observe().odometry
    assert np.allclose(odo, quiet.odometry_truth(), atol=1e-9)
    assert odo[0] < 0 and odo[2] < 0  # turned left: moved to the left (x < 0), heading counter-clockwise


def test_success_when_following_the_route(quiet):
    quiet.reset(seed=3, scenario="right")
    _, info = pursue(quiet)
    ep = quiet.episode
    assert ep.outcome == "success" and info["distance_to_goal"] <= 5.0
    assert ep.collisions == [] and ep.trajectory.shape[1] == 4
    assert ep.path_length == pytest.approx(
        np.linalg.norm(np.diff(ep.trajectory[:, 1:3], axis=0), axis=1).sum(), rel=0.01
    )


def _clear_approach(world):
    """A start on the sidewalk 2.5 m in front of a building face that stands on the lot's edge, heading straight
    at the face, with no prop within 1 m of the line: driving on must end in a collision with that building."""
    for b in world.buildings:
        for blk in world.blocks:
            lot, c = blk.lot, b.rect
            faces = [
                (c.y0 - lot.y0, ((c.x0 + c.x1) / 2, c.y0 - 2.5), 0.0),  # south face, heading north
                (lot.y1 - c.y1, ((c.x0 + c.x1) / 2, c.y1 + 2.5), math.pi),
                (c.x0 - lot.x0, (c.x0 - 2.5, (c.y0 + c.y1) / 2), math.pi / 2),  # west face, heading east
                (lot.x1 - c.x1, (c.x1 + 2.5, (c.y0 + c.y1) / 2), -math.pi / 2),
            ]
            for gap, (x, y), heading in faces:
                if abs(gap) > 1e-6 or not lot.contains((c.x0 + c.x1) / 2, (c.y0 + c.y1) / 2):
                    continue
                line = [(x + math.sin(heading) * d, y + math.cos(heading) * d) for d in np.arange(0.0, 2.6, 0.1)]
                hits = [world.nearest_obstacle(px, py, 1.0) for px, py in line]
                if world.surface(x, y) == "sidewalk" and all(h is None or h[0] == "building" for h in hits):
                    return x, y, heading
    raise AssertionError("no clear approach to a building face in this city")


def test_collision_with_a_building(quiet):
    quiet.reset(seed=0, scenario="forward")
    x, y, heading = _clear_approach(quiet.world)
    quiet._x, quiet._y, quiet._h = x, y, heading
    for _ in range(50):
        _, done, info = quiet.step(1.0, 0.0)
        if done:
            break
    assert quiet.episode.outcome == "collision" and quiet.episode.collisions[-1]["with"] == "building"
    # it stopped where its disc first touched the face: 2.5 m − its radius ahead, within one step of 0.2 m
    moved = math.hypot(quiet.pose.x - x, quiet.pose.y - y)
    assert 2.5 - quiet.cfg.robot_radius_m - 0.21 <= moved <= 2.5 - quiet.cfg.robot_radius_m + 1e-6


def test_off_walkable_on_the_road(quiet):
    quiet.reset(seed=0, scenario="forward")
    w = quiet.world
    p = quiet.pose
    # turn towards the road: away from the lot the sidewalk belongs to
    lot = min((b.lot for b in w.blocks), key=lambda r: r.distance(p.x, p.y))
    cx, cy = lot.center
    quiet._h = math.atan2(p.x - cx, p.y - cy)
    for _ in range(200):
        _, done, info = quiet.step(1.0, 0.0)
        if done:
            break
    assert quiet.episode.outcome in ("off_walkable", "collision")
    assert w.surface(quiet.pose.x, quiet.pose.y) != "sidewalk" or quiet.episode.outcome == "collision"


def test_red_light_crossings_are_counted():
    """Cross at once, whatever the light: the count equals the lights' state on entering the crosswalk.

    At 20 Hz control one step is one physics sub-step, so the test sees the same entry instant as the env."""
    quiet = Env(small_config(pedestrians=0, control_hz=20.0), render=False)
    reds = 0
    for seed in range(12):
        quiet.reset(seed=seed, scenario="crossing")
        s_in, _, ci = quiet.path.crossings[0]
        entered_on = None
        for _ in range(4000):
            before = quiet.world.crossing_index(quiet.pose.x, quiet.pose.y)
            obs, done, info = quiet.step(1.3, _steer(quiet))
            now = quiet.world.crossing_index(quiet.pose.x, quiet.pose.y)
            if now == ci and before != ci and entered_on is None:
                entered_on = quiet.world.crossing_state(ci, quiet.t)
            if done:
                break
        assert quiet.episode.outcome == "success"
        assert quiet.episode.red_light_crossings == (1 if entered_on == "red" else 0)
        reds += quiet.episode.red_light_crossings
    assert reds >= 1


def test_red_phases_met_on_crossing_routes():
    """Every crossing route meets a red phase at its curb (the route is timed for it). A robot that walks on
    regardless steps on at red: a violation, also counted as a red-light crossing. One that waits at the curb
    while the schedule says red steps on at green: the same phase met, no violation, and the seconds it waited
    are those from its arrival within the approach distance to the light's change (each within one step)."""
    quiet = Env(small_config(pedestrians=0, control_hz=20.0), render=False)
    for seed in range(4):
        for wait in (False, True):
            quiet.reset(seed=seed, scenario="crossing")
            s_in, _, ci = quiet.path.crossings[0]
            band = quiet.world.crossings[ci].rect
            arrived = green = None
            for _ in range(4000):
                p = quiet.pose
                near = band.distance(p.x, p.y) <= APPROACH_M and quiet.world.crossing_index(p.x, p.y) is None
                red = quiet.world.crossing_state(ci, quiet.t) == "red"
                if near and red and arrived is None:
                    arrived = quiet.t
                if arrived is not None and green is None and not red:
                    green = quiet.t
                stop = wait and near and red
                _, done, _ = quiet.step(0.0 if stop else 1.0, _steer(quiet))
                if done:
                    break
            ep = quiet.episode
            assert ep.outcome == "success" and ep.red_light_encounters == 1 and len(ep.red_phases) == 1
            rec = ep.red_phases[0]
            assert rec["crossing"] == ci and rec["t"] == pytest.approx(arrived, abs=0.051)
            if wait:
                assert rec["entered_on"] == "green" and ep.red_light_crossings == 0
                assert rec["waited_s"] == pytest.approx(green - arrived, abs=0.11)
            else:
                assert rec["entered_on"] == "red" and ep.red_light_crossings == 1
                assert rec["waited_s"] < APPROACH_M / 1.0 + 0.11  # it only walked through the approach
    quiet.close()


def test_no_red_phase_without_a_crossing():
    quiet = Env(small_config(pedestrians=0), render=False)
    quiet.reset(seed=3, scenario="right")
    pursue(quiet)
    assert quiet.episode.red_light_encounters == 0 and quiet.episode.red_phases == []
    quiet.close()


def _steer(env: Env) -> float:
    p = env.pose
    s = env.path.project(np.array([p.x, p.y]))
    c = env.path.at(min(s + 2.0, env.path.length))
    err = (math.atan2(c[0] - p.x, c[1] - p.y) - p.heading + math.pi) % (2 * math.pi) - math.pi
    return -2.0 * err


def test_timeout():
    env = Env(small_config(pedestrians=0, timeout_s=2.0), render=False)
    env.reset(seed=0, scenario="forward")
    steps = 0
    done = False
    while not done:
        _, done, _ = env.step(0.0, 0.0)
        steps += 1
    assert env.episode.outcome == "timeout" and steps == 10


def test_pedestrians_never_inside_buildings_and_avoid_the_robot():
    cfg = small_config()
    world = World.generate(cfg.city, cfg.seed)
    planner = RoutePlanner(world)
    rng = np.random.default_rng(0)
    crowd = Crowd(world, planner, 0.1)
    crowd.spawn(rng, 150)
    # a robot standing on a busy sidewalk: the middle of the west side of block (1, 1)
    r = world.block(1, 1).rect
    robot = np.array([r.x0 + world.sw / 2, (r.y0 + r.y1) / 2])
    agent = crowd.add_external(robot[0], robot[1], 0.35)
    crowd.spawn_along(rng, planner.path_through([(1, 1, "sw"), (1, 1, "nw")]), 30)
    lots = np.array([[b.lot.x0, b.lot.y0, b.lot.x1, b.lot.y1] for b in world.blocks])
    closest = np.inf
    for k in range(400):
        crowd.set_external(agent, robot[0], robot[1], 0.0, 0.0)
        crowd.step(k * 0.1, 0.1, rng)
        pos = crowd.positions()
        inside = (
            (pos[:, None, 0] > lots[None, :, 0])
            & (pos[:, None, 0] < lots[None, :, 2])
            & (pos[:, None, 1] > lots[None, :, 1])
            & (pos[:, None, 1] < lots[None, :, 3])
        )
        assert not inside.any(), f"step {k}: a pedestrian inside a building lot"
        closest = min(closest, float(np.hypot(*(pos - robot).T).min()))
    assert closest >= 0.35 + PED_RADIUS - 0.05
