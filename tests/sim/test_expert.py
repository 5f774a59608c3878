"""The expert data's recovery examples (pushes off the path) and the pedestrians' berth around the robot, checked
against the simulator's ground truth in a small city without rendering."""

from __future__ import annotations

import math

import numpy as np
import pytest

from citywalker.sim import CityConfig, SimConfig
from citywalker.sim.crowd import Crowd
from citywalker.sim.drivers import PathFollower
from citywalker.sim.planner import RoutePlanner
from citywalker.sim.world import World

DT = 0.1


@pytest.fixture(scope="module")
def city():
    cfg = SimConfig(seed=7, city=CityConfig(blocks_x=3, blocks_y=3, construction_zones=3))
    world = World.generate(cfg.city, cfg.seed)
    planner = RoutePlanner(world)
    return world, planner, Crowd(world, planner, DT)


def _walk(city, push_every_s: float, seed: int = 3):
    """A forward route walked by the expert in an empty city: per 0.1 s step the lateral deviation (m) from the
    expert's own planned line (path + its obstacle offsets) and whether a push was under way (checked against
    the follower's own log of push spans)."""
    world, planner, crowd = city
    rng = np.random.default_rng(seed)
    path = planner.scenario("forward", rng)
    crowd.reset()
    f = PathFollower(world, crowd, path, 1.1, 0.3, push_every_s=push_every_s, rng=rng)
    dev, pushing, times = [], [], []
    t = 0.0
    while not f.done and t < 200.0:
        times.append(t)
        f.plan(t)
        crowd.step(t, DT, rng)
        f.update(DT)
        t += DT
        h = path.heading_at(f.s)
        right = np.array([math.cos(h), -math.sin(h)])
        dev.append(float((f.pos - f.target_at(f.s)) @ right))
        pushing.append(f.push_goal != 0.0)
    times_ = np.array(times)
    logged = np.zeros(len(times_), dtype=bool)
    for start, release in f.push_spans:
        logged |= (times_ >= start - 1e-9) & (times_ < release - 1e-9)
    np.testing.assert_array_equal(logged, pushing)
    return f, np.array(dev), np.array(pushing)


def test_pushed_expert_leaves_its_path_and_always_comes_back(city):
    plain, dev0, _ = _walk(city, 0.0)
    assert plain.done and plain.pushes == 0 and np.abs(dev0).max() < 0.15
    f, dev, pushing = _walk(city, 4.0)
    assert f.done, "a pushed expert still reaches the goal"
    assert f.pushes >= 3 and np.abs(dev).max() > 0.4  # real off-path states
    releases = np.flatnonzero(pushing[:-1] & ~pushing[1:]) + 1
    n = int(5.0 / DT)
    quiet = [i for i in releases if i + n <= len(dev) and not pushing[i : i + n].any()]  # no new push within 5 s
    assert len(quiet) >= 2
    for i in quiet:
        # what a label of 5 steps (5 s) from the release sees: the walked future leads back onto the planned line
        assert np.abs(dev[i + n - 10 : i + n]).max() < 0.2, f"not back on the path 4–5 s after the release at {i}"


def test_pushes_need_an_rng():
    with pytest.raises(ValueError, match="rng"):
        PathFollower(None, None, None, 1.0, 0.3, push_every_s=5.0)  # type: ignore[arg-type]


@pytest.mark.slow
def test_pedestrians_keep_clear_of_a_robot_that_does_not_dodge():
    """Routes of the closed-loop city where pedestrians overtaking from behind (right, crossing) or coming head-on
    (crowd) ran into the straight-to-target robot, which never dodges: with the berth nobody touches it."""
    import dataclasses

    from citywalker.deploy.closed_loop import ClosedLoopConfig
    from citywalker.deploy.controller import Controller
    from citywalker.deploy.fusion import build_estimator
    from citywalker.deploy.navigator import StraightPlanner
    from citywalker.deploy.robot import SimRobot
    from citywalker.deploy.route import Route, RouteTracker
    from citywalker.deploy.runtime import Runtime
    from citywalker.sim.env import Env

    env = Env(dataclasses.replace(ClosedLoopConfig().robot_at(0.0).sim, seed=777), render=False)
    robot = SimRobot(env)
    for scenario, seed in (("right", 2), ("crossing", 3), ("crowd", 17)):
        robot.reset(seed=seed, scenario=scenario)
        route = Route.from_latlon(robot.route, robot.geo)
        tracker = RouteTracker.for_route(route)
        est = build_estimator("fused", robot.geo, start=tuple(route.local[0]))
        rt = Runtime(robot, StraightPlanner(1.0), est, tracker, Controller(), plan_hz=2.0)
        while not robot.done and not tracker.done:
            rt.step()
        hits = [c["with"] for c in env.episode.collisions]
        assert "pedestrian" not in hits, f"{scenario} seed {seed}: {env.episode.outcome} {env.episode.collisions}"


def test_a_predicted_arrival_moves_on_from_a_corner_only_close_to_it():
    """Sub-goals before the last need the arrival prediction within `subgoal_arrival_radius` (2.5 m); the goal keeps
    `arrival_radius` (5 m)."""
    from citywalker.deploy.route import RouteTracker

    tr = RouteTracker(np.array([[0.0, 10.0], [10.0, 10.0]]), subgoal_arrival_radius=2.5)
    assert not tr.update(np.array([0.0, 6.0]), 0.9) and tr.index == 0  # 4 m before the corner: not yet
    assert tr.update(np.array([0.0, 8.0]), 0.9) and tr.index == 1  # 2 m
    assert tr.update(np.array([6.0, 10.0]), 0.9) and tr.done  # 4 m from the goal: arrived
    with pytest.raises(ValueError, match="subgoal_arrival_radius"):
        RouteTracker(np.zeros((2, 2)), subgoal_arrival_radius=6.0)


def _planned_gap(world, path, s, offsets) -> np.ndarray:
    """Per sample: distance from the expert's planned line (path + offset) to the nearest solid prop's surface."""
    out = []
    for si, o in zip(s, offsets, strict=True):
        h = path.heading_at(si)
        q = path.at(si) + o * np.array([math.cos(h), -math.sin(h)])
        out.append(min(p.distance(q[0], q[1]) for p in world.solid_props()))
    return np.array(out)


def test_expert_keeps_its_clearance_round_a_construction_zone(city):
    """The planned line passes the zone (and its cones) with the asked gap between the 0.3 m disc and the props:
    at 0.2 m it only just clears, at 0.5 m and at the demo's 0.8 m it swerves further each time; away from
    obstacles it stays on the route. At 0.8 m the swerve reaches the curb strip, and where a tree stands beside the
    slope-limited way back the gap shrinks to 0.6 m: still more than 0.5 m gives."""
    from citywalker.sim.drivers import lateral_profile

    world, planner, _ = city
    path = planner.scenario("detour", np.random.default_rng(0))
    gaps = {}
    least_gap = {0.2: 0.1, 0.5: 0.4, 0.8: 0.55}  # the asked clearance less 0.1 m; at 0.8 m the ramp past a tree
    for clearance, floor in least_gap.items():
        s, off = lateral_profile(world, path, 0.3, clearance=clearance)
        gap = _planned_gap(world, path, s, off) - 0.3
        assert gap.min() >= floor, f"clearance {clearance}: the line comes within {gap.min():.2f} m"
        gaps[clearance] = (gap.min(), np.abs(off).max())
        assert np.mean(np.abs(off) < 1e-9) > 0.5  # most of the route needs no swerve
    assert gaps[0.5][1] > gaps[0.2][1] + 0.2  # the wider berth is a bigger swerve
    assert gaps[0.8][1] > gaps[0.5][1] + 0.2


def test_a_lane_offset_walks_beside_the_route_and_swerves_round_furniture(city):
    """A walker's personal lane: with a preferred offset of 1.2 m (left) the planned line runs 1.2 m off the route
    wherever that is free, and leaves it only to keep the clearance from trees, benches and the like on it."""
    from citywalker.sim.drivers import lateral_profile

    world, planner, _ = city
    rng = np.random.default_rng(5)
    for _ in range(3):
        path = planner.scenario("forward", rng)
        s, off = lateral_profile(world, path, 0.3, preferred=-1.2, clearance=0.5)
        gap = _planned_gap(world, path, s, off) - 0.3
        assert gap.min() >= 0.4
        on_lane = np.abs(off + 1.2) < 1e-9
        assert on_lane.mean() > 0.3  # trees stand every 7–14 m along the curb: many swerves
        assert np.all(off >= -1.2 - 1e-9)  # swerves go back towards the route, never past the lane
