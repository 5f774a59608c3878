"""City generation, planner routes, lights and GPS: facts checked against hand-worked values or the model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from citywalker.geometry import GeoReference
from citywalker.sim import GpsConfig, GpsModel
from citywalker.sim.lights import ALL_RED_S, YELLOW_S, LightSchedule
from citywalker.sim.meshes import city_mesh
from citywalker.sim.planner import RED_ARRIVAL_S, ROUTE_KINDS, RoutePlanner, crossings_along
from citywalker.sim.world import CROSSWALK, LOT, ROAD, SIDEWALK, World

from .conftest import small_config


def test_same_seed_same_city_bit_for_bit():
    cfg = small_config().city
    a, b = city_mesh(World.generate(cfg, 3)), city_mesh(World.generate(cfg, 3))
    assert a.shape == b.shape and a.tobytes() == b.tobytes()
    c = city_mesh(World.generate(cfg, 4))
    assert a.shape != c.shape or a.tobytes() != c.tobytes()


def test_surfaces_of_a_block_and_its_crossing():
    w = World.generate(small_config().city, 1)
    blk = w.block(1, 1)
    r, sw = blk.rect, w.sw
    assert w.surface(r.x0 + sw / 2, (r.y0 + r.y1) / 2) == SIDEWALK
    assert w.surface(*blk.lot.center) == LOT
    road_x = (w.road_x[1, 0] + w.road_x[1, 1]) / 2
    assert w.surface(road_x, (r.y0 + r.y1) / 2) == ROAD  # mid-block: no crossing
    assert w.surface(road_x, r.y0 + sw / 2) == CROSSWALK  # in line with the south sidewalk
    for p in w.props:
        if p.collides and p.kind not in ("car",):
            assert w.surface(p.x, p.y) in (SIDEWALK, CROSSWALK, LOT), p


@pytest.mark.parametrize("name", ROUTE_KINDS)
def test_scenario_routes(name):
    w = World.generate(small_config().city, 2)
    planner = RoutePlanner(w)
    rng = np.random.default_rng(0)
    for _ in range(3):
        path = planner.scenario(name, rng)
        assert 50.0 <= path.length <= 100.0 + 1e-6
        wps = path.waypoints(10.0)
        assert np.linalg.norm(np.diff(wps, axis=0), axis=1).max() <= 10.0 + 1e-9
        samples = [path.at(s) for s in np.linspace(0, path.length, 80)]
        assert all(w.walkable(*p) for p in samples)
        turn = math.degrees(
            abs((path.heading_at(path.length) - path.heading_at(0) + math.pi) % (2 * math.pi) - math.pi)
        )
        if name == "left" or name == "right":
            assert abs(turn - 90) < 1e-6
            # the sign of the heading change: left turns decrease the clockwise heading
            dh = (path.heading_at(path.length) - path.heading_at(0) + math.pi) % (2 * math.pi) - math.pi
            assert (dh < 0) == (name == "left")
        elif name in ("forward", "crossing", "crowd", "detour"):
            assert turn < 1e-6
        if name == "crossing":
            assert len(path.crossings) == 1
            s_in, s_out, ci = path.crossings[0]
            assert w.surface(*path.at((s_in + s_out) / 2)) == CROSSWALK
            assert w.crossing_index(*path.at((s_in + s_out) / 2)) == ci
        if name == "detour":  # passes within the closed construction zone
            zones = [w.props[i] for i in w.zones]
            assert min(min(z.distance(*p) for p in samples) for z in zones) < 0.0


@pytest.mark.parametrize("speed", [1.0, 1.1])
def test_crossing_routes_reach_their_light_early_in_a_red_phase(speed):
    """A walker setting off at t = 0 at the route's speed reaches the curb 1–8 s after its light turned red: by
    the schedule's own states, red at arrival and green 8 s before it (the red lasts 25 s)."""
    w = World.generate(small_config().city, 5)
    planner = RoutePlanner(w)
    rng = np.random.default_rng(1)
    lo, hi = RED_ARRIVAL_S
    for _ in range(12):
        path = planner.scenario("crossing", rng, walk_speed=speed)
        s_in, _, ci = path.crossings[0]
        arrive = s_in / speed
        states = [w.crossing_state(ci, arrive - dt) for dt in np.arange(0.0, lo, 0.25)]
        assert set(states) == {"red"}
        assert w.crossing_state(ci, arrive - hi - 0.01) == "green"
        # the curb: the road's edge, where the crosswalk begins
        assert w.surface(*path.at(s_in - 0.05)) != CROSSWALK and w.surface(*path.at(s_in + 0.05)) == CROSSWALK


def test_crossing_routes_drawn_for_any_arrival_reach_their_light_on_green_too():
    """`crossing_arrival="any"` (training runs) spreads the arrival over the cycle: by the schedule's own states,
    about 15 of 40 s green, so both states come up; the default timing never arrives on green."""
    w = World.generate(small_config().city, 5)
    planner = RoutePlanner(w)
    states = {"red": set(), "any": set()}
    for arrival, seen in states.items():
        rng = np.random.default_rng(2)
        for _ in range(16):
            path = planner.scenario("crossing", rng, crossing_arrival=arrival)
            s_in, _, ci = path.crossings[0]
            seen.add(w.crossing_state(ci, s_in / 1.0))
    assert states["red"] == {"red"} and {"red", "green"} <= states["any"]
    with pytest.raises(ValueError, match="crossing_arrival"):
        planner.scenario("crossing", np.random.default_rng(0), crossing_arrival="green")


def test_crossings_along_a_route_given_as_points():
    """The crossings of a route known only by its points are found again where the planner put them."""
    w = World.generate(small_config().city, 2)
    path = RoutePlanner(w).scenario("crossing", np.random.default_rng(4))
    found = crossings_along(w, type(path)(path.points)).crossings
    assert len(found) == 1 and found[0][2] == path.crossings[0][2]
    assert found[0][0] == pytest.approx(path.crossings[0][0], abs=0.25)
    assert found[0][1] == pytest.approx(path.crossings[0][1], abs=0.25)


def test_light_cycle_by_hand():
    sched = LightSchedule(40.0, np.zeros((2, 2)))
    green = 20.0 - YELLOW_S - ALL_RED_S  # 15 s
    assert sched.vehicle_state(0, 0, "ew", 0.0) == "green"
    assert sched.vehicle_state(0, 0, "ew", green + 0.5) == "yellow"
    assert sched.vehicle_state(0, 0, "ew", green + YELLOW_S + 0.5) == "red"
    assert sched.vehicle_state(0, 0, "ns", 21.0) == "green"
    assert sched.vehicle_state(0, 0, "ns", 5.0) == "red"
    # pedestrians walking east–west go with east–west traffic, never against north–south green
    for t in np.arange(0, 40, 0.25):
        if sched.pedestrian_state(0, 0, "ew", t) == "green":
            assert sched.vehicle_state(0, 0, "ns", t) == "red"
    assert sched.green_left(0, 0, "ew", 5.0) == pytest.approx(green - 5.0)
    assert sched.red_s == pytest.approx(25.0)
    # red begins where the green ends: ew at 15 s, ns half a cycle later (35 s); an offset of 10 s moves both back
    assert sched.red_start(0, 0, "ew") == pytest.approx(15.0) and sched.red_start(0, 0, "ns") == pytest.approx(35.0)
    shifted = LightSchedule(40.0, np.full((2, 2), 10.0))
    assert shifted.red_start(1, 1, "ew") == pytest.approx(5.0) and shifted.red_start(1, 1, "ns") == pytest.approx(25.0)
    for sch, axis in ((sched, "ew"), (shifted, "ns")):
        t0 = sch.red_start(1, 1, axis)
        assert sch.pedestrian_state(1, 1, axis, t0 - 0.01) == "green"
        assert sch.pedestrian_state(1, 1, axis, t0 + 0.01) == "red"
        assert sch.pedestrian_state(1, 1, axis, t0 + sch.red_s - 0.01) == "red"


def test_gps_noise_statistics_match_the_model():
    cfg = GpsConfig(sigma_m=2.0, bias_sigma_m=1.5, bias_tau_s=20.0, rate_hz=1.0, dropout_prob=0.1)
    geo = GeoReference(40.0, -74.0)
    model = GpsModel(cfg, geo, np.random.default_rng(5))
    truth = np.array([30.0, -12.0])
    errs, times, n_updates = [], [], 40000
    for k in range(n_updates):
        fix = model.update(float(k), truth)
        if fix is not None:
            errs.append(geo.to_local(fix.lat, fix.lon) - truth)
            times.append(fix.t)
    errs = np.asarray(errs)
    total = math.hypot(cfg.sigma_m, cfg.bias_sigma_m)
    assert abs(len(errs) / n_updates - 0.9) < 0.01  # dropouts
    assert np.abs(errs.mean(axis=0)).max() < 0.15
    assert errs.std(axis=0) == pytest.approx([total, total], rel=0.05)
    # lag-1 correlation between consecutive (undropped) fixes: only the bias carries over, with a = exp(-1/τ)
    t = np.asarray(times)
    nxt = np.nonzero(np.diff(t) == 1.0)[0]
    rho = np.mean([np.corrcoef(errs[nxt, d], errs[nxt + 1, d])[0, 1] for d in (0, 1)])
    assert rho == pytest.approx(math.exp(-1 / cfg.bias_tau_s) * cfg.bias_sigma_m**2 / total**2, abs=0.03)
    assert model.accuracy == pytest.approx(1.515 * total)


def test_gps_update_rate():
    model = GpsModel(GpsConfig(rate_hz=2.0, dropout_prob=0.0), GeoReference(40.0, -74.0), np.random.default_rng(0))
    got = [t for t in np.arange(0, 5, 0.1) if model.update(float(t), np.zeros(2)) is not None]
    assert np.allclose(np.diff(got), 0.5, atol=0.06) and len(got) == 10
