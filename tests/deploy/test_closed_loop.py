"""One closed-loop run as CI does it: a tiny policy and the straight baseline, 2 short episodes each."""

import json

import numpy as np
import pytest
from tiny_policy import save_tiny_policy

from citywalker.cli import main
from citywalker.deploy.closed_loop import ClosedLoopConfig, EpisodeResult, run_episode
from citywalker.deploy.closed_loop_report import error_walked, headline_table, markdown_table, summarise
from citywalker.deploy.navigator import build_planner
from citywalker.stats import rate_interval, share_interval


@pytest.mark.slow
def test_closed_loop_command_runs_reports_and_resumes(tiny_ckpt, tmp_path, capsys):
    out = tmp_path / "cl"
    argv = ["closed-loop", "--checkpoint", str(tiny_ckpt), "--episodes", "2", "--gps-noise", "1.0"]
    argv += ["--max-time", "6", "--pedestrians", "10", "--plot-episodes", "1", "--out", str(out)]
    assert main(argv) == 0
    summary = json.loads((out / "closed_loop.json").read_text())
    rows = {(r["planner"], r["group"]): r for r in summary["summary"]}
    assert set(rows) == {(p, g) for p in ("policy", "straight") for g in ("forward", "left", "all")}
    assert rows[("policy", "all")]["episodes"] == 2
    eps = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert len(eps) == 4 and {e["scenario"] for e in eps} == {"forward", "left"}
    for e in eps:
        traj = np.array(e["trajectory"])
        assert traj[-1, 0] == pytest.approx(e["time"]) and e["time"] <= 6.0 + 1e-6
        # the simulator's path length is the integral of the commanded speed: ≥ the straight-line displacement
        assert e["path_length"] >= np.hypot(*(traj[-1, 1:] - traj[0, 1:])) - 1e-6
        assert 50.0 <= e["route_length"] <= 110.0
    straight = [e for e in eps if e["planner"] == "straight"]
    assert all(e["path_length"] > 2.0 for e in straight)  # the baseline walks towards its sub-goal
    assert (out / "closed_loop.png").stat().st_size > 10_000
    assert "| planner | GPS σ (m) |" in (out / "closed_loop.md").read_text()
    capsys.readouterr()
    assert main(argv) == 0  # everything done: the re-run only re-reads and re-reports
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 4
    assert "closed-loop: success" in capsys.readouterr().out
    # a resume with another model, or other settings, would report one model's episodes under another's name
    other = save_tiny_policy(tmp_path / "other.ckpt", seed=1)
    swapped = [str(other) if a == str(tiny_ckpt) else a for a in argv]
    for changed, says in ((swapped, "checkpoint"), ([*argv, "--cruise-speed", "0.8"], "cruise_speed_mps: 1.0 → 0.8")):
        assert main(changed) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and says in err[0] and "another --out" in err[0], err
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 4  # nothing was added


def _ep(planner, scenario, outcome, t, path, route=80.0, collisions=0, red=0):
    return EpisodeResult(planner, 2.5, scenario, 0, outcome, collisions, red, t, path, route, 1.0, 10, 1.0, 0)


def test_summary_hand_worked():
    rs = [
        _ep("policy", "forward", "success", 100.0, 88.0),
        _ep("policy", "forward", "collision", 30.0, 20.0, collisions=1),
        _ep("policy", "left", "success", 120.0, 96.0, red=2),
        _ep("straight", "left", "timeout", 230.0, 150.0),
    ]
    rows = {(r["planner"], r["group"]): r for r in summarise(rs)}
    a = rows[("policy", "all")]
    assert a["episodes"] == 3 and a["success_rate"] == pytest.approx(2 / 3)
    assert a["collision_rate"] == pytest.approx(1 / 3) and a["red_light_crossings"] == pytest.approx(2 / 3)
    assert a["time_to_goal"] == pytest.approx(110.0)  # successes only
    assert a["path_length_ratio"] == pytest.approx((88 / 80 + 96 / 80) / 2)
    assert rows[("policy", "forward")]["success_rate"] == 0.5
    assert rows[("straight", "all")]["time_to_goal"] is None
    md = markdown_table(summarise(rs))
    assert "| policy | 2.5 | all | 3 | 67 % | 33 % | 0.67 | 0 / 0 | 110.0 | 1.15 |" in md


def test_red_lights_and_pedestrians_hand_worked():
    """Red lights are judged over the episodes that met a red phase; contacts per km over the distance walked."""
    rs = [
        _ep("policy", "crossing", "success", 90.0, 70.0),  # green all the way: proves nothing
        _ep("policy", "crossing", "success", 95.0, 80.0, red=1),
        _ep("policy", "crossing", "success", 110.0, 80.0),
        _ep("policy", "crowd", "collision", 20.0, 20.0, collisions=1),
    ]
    rs[1].red_light_encounters, rs[1].red_light_violations = 1, 1
    rs[2].red_light_encounters, rs[2].red_wait_s = 1, 21.0
    rs[3].collided_with = "pedestrian"
    rows = {(r["planner"], r["group"]): r for r in summarise(rs)}
    cross, a = rows[("policy", "crossing")], rows[("policy", "all")]
    assert cross["red_light"]["k"] == 1 and cross["red_light"]["n"] == 2 and cross["red_light"]["rate"] == 0.5
    assert cross["red_light"]["ci"] == pytest.approx(share_interval(1, 2)) and cross["red_wait_s"] == 10.5
    assert a["km"] == pytest.approx(0.25) and a["contacts_per_km"] == pytest.approx(4.0)
    assert a["contacts_per_km_ci"] == pytest.approx(rate_interval(1, 0.25))
    assert a["pedestrian_contact"]["rate"] == 0.25 and a["success"]["ci"] == pytest.approx(share_interval(3, 4))
    assert rows[("policy", "crowd")]["red_light"]["rate"] is None
    head = headline_table(summarise(rs))
    lo, hi = share_interval(3, 4)
    assert f"| policy | 2.5 | 4 | 75 % ({100 * lo:.0f}–{100 * hi:.0f}) | 2 | 50 % (" in head


def test_share_of_the_error_walked_by_hand():
    """Walking north along a route while the estimate is off sideways: a robot that keeps its belief on the line
    walks all of the error (1), one that keeps to the line whatever it believes walks none (0), one halfway ½."""
    errors = np.array([1.0, -2.0, 0.5, 1.5])  # the estimate's error to the east, metres

    def ep(walk_share):
        r = _ep("policy", "forward", "success", 10.0, 10.0)
        north = np.arange(len(errors), dtype=float)
        truth_east = -walk_share * errors
        r.route = [[0.0, 0.0], [0.0, 100.0]]
        r.trajectory = np.column_stack([north, truth_east, north]).tolist()
        r.estimate = np.column_stack([truth_east + errors, north]).tolist()
        return r

    for share in (1.0, 0.0, 0.5):
        assert error_walked([ep(share)]) == pytest.approx(share)
    still = _ep("policy", "forward", "success", 10.0, 10.0)
    still.route, still.trajectory, still.estimate = [[0, 0], [0, 9]], [[0, 0, 1], [1, 0, 2]], [[0, 1], [0, 2]]
    assert error_walked([still]) is None  # a perfect estimate tells nothing


def _quiet_robot(city=5):
    from citywalker.deploy.robot import SimRobot
    from citywalker.sim import Env

    from ..sim.conftest import small_config

    cfg = ClosedLoopConfig(city_seeds=(city,))
    sim = small_config(seed=city, pedestrians=0, compass_sigma_deg=5.0, odometry_drift=0.02)
    return SimRobot(Env(sim, render=False), cfg.robot_at(0.0, city)), cfg


def test_the_expert_waits_at_red_where_the_floor_crosses():
    """On crossing routes (each timed to reach its light on red) the expert planner stands at the curb until green
    and reaches the goal; the straight floor walks on over the red."""
    robot, cfg = _quiet_robot()
    try:
        for name in ("expert", "straight"):
            planner = build_planner(name, {}, cfg.robot)
            for seed in range(2):
                r = run_episode(robot, planner, cfg, name, 0.0, "crossing", seed)
                assert r.outcome == "success" and r.red_light_encounters == 1 and r.city == 5
                if name == "expert":
                    assert r.red_light_violations == 0 and r.red_light_crossings == 0 and r.red_wait_s > 10.0
                else:
                    assert r.red_light_violations == 1 and r.red_light_crossings == 1
    finally:
        robot.env.close()


@pytest.mark.slow
def test_the_stop_layer_holds_the_floor_at_red():
    """The straight floor with the red-light stop layer on its own camera, on a crossing route that meets red:
    it stops a few metres short of the crossing (not far back, where a short green would leave it at the curb when
    the next red begins), steps on at green (not stopping again on the road when the light turns while
    it crosses) and reaches the goal; it held only while red, and for its hold time after."""
    import dataclasses

    from citywalker.deploy.robot import SimRobot
    from citywalker.deploy.safety import RedLightStop
    from citywalker.sim import Env

    from ..sim.conftest import small_config

    cfg = ClosedLoopConfig(city_seeds=(5,), plan_hz=2.0)
    sim = small_config(seed=5, pedestrians=0, compass_sigma_deg=5.0, odometry_drift=0.02)
    sim = dataclasses.replace(sim, gps=cfg.robot_at(0.0, 5).sim.gps)  # a perfect GPS: the layer is on trial
    robot = SimRobot(Env(sim), cfg.robot_at(0.0, 5))
    try:
        guard = RedLightStop(cfg.red_light_stop, robot.env.intrinsics, robot.env.cfg.camera.height_m)
        planner = build_planner("straight", {}, cfg.robot)
        r = run_episode(robot, planner, cfg, "straight+stop", 0.0, "crossing", 0, guard=guard)
        traj = np.asarray(r.trajectory)
        still = np.hypot(*np.diff(traj[:, 1:3], axis=0).T) < 1e-6  # the steps it stood through
        x, y = traj[1:][still][:, 1:3].mean(axis=0)  # where it stood: one place, the hold at red
        (crossing,) = {c for _, _, c in robot.env.path.crossings}
        to_curb = robot.env.world.crossings[crossing].rect.distance(x, y)
    finally:
        robot.env.close()
    assert r.outcome == "success" and r.red_light_encounters == 1 and r.red_light_violations == 0
    assert r.guard_stop_s > 5.0 and r.guard_false_stop_s <= cfg.red_light_stop.hold_s + 1.0 / sim.control_hz
    assert 0.0 < to_curb <= 4.5, f"stopped {to_curb:.1f} m before the crossing"


def test_the_benchmark_holds_the_position_to_the_episode_route_by_default():
    """Walking north along the route with exact odometry while every fix is 6 m east: the benchmark's default
    estimator stays on the route (and still places the robot along it); the independent-fix filter follows the
    fixes."""
    from dataclasses import replace

    from gps_fix import GEO, steady_sideways_walk

    from citywalker.deploy.closed_loop import episode_estimator
    from citywalker.deploy.route import Route

    route = Route(latlon=np.array(GEO.to_latlon(np.array([[0.0, 0.0], [0.0, 200.0]]))), geo=GEO)
    cfg = ClosedLoopConfig()
    matched, fused = episode_estimator(cfg, route), episode_estimator(replace(cfg, position_source="fused"), route)
    pm, pf = steady_sideways_walk(matched, fused)
    assert abs(pm.east) < 0.5 and pm.north == pytest.approx(60.0, abs=1.0)
    assert pf.east > 3.0
