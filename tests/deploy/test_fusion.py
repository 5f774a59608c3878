"""The Kalman fusion against ground truth, with the simulator's phone-GPS receiver (white noise + a drifting
Gauss–Markov bias, 1 Hz, dropouts) and a drifting, mis-scaled odometry."""

import math

import numpy as np
import pytest
from gps_fix import GEO, Fix, steady_sideways_walk

from citywalker.deploy.fusion import FusedEstimator, GpsEstimator, OdometryEstimator, Sensors, build_estimator
from citywalker.geometry import wrap_angle


def walk(seconds=300.0, dt=0.1, seed=0):
    """Truth, odometry, GPS fixes (the simulator's receiver model, default settings) and compass readings of a
    1 m/s walk with turns."""
    from citywalker.sim.config import GpsConfig
    from citywalker.sim.gps import GpsModel

    rng = np.random.default_rng(seed)
    n = int(seconds / dt)
    h = 0.7 + np.cumsum(0.25 * np.sin(np.arange(n) * dt / 9.0) * dt)
    xy = np.cumsum(np.stack([np.sin(h), np.cos(h)], 1) * 1.0 * dt, axis=0)
    # odometry in its own frame (starts at 0, heading 0): 3 % long, heading drifting 0.3°/s
    oh = h - h[0] + np.arange(n) * dt * math.radians(0.3)
    step = np.r_[0.0, np.linalg.norm(np.diff(xy, axis=0), axis=1)] * 1.03
    oxy = np.cumsum(np.stack([np.sin(oh), np.cos(oh)], 1) * step[:, None], axis=0)
    gps = GpsModel(GpsConfig(), GEO, rng)  # white 2.5 m + Gauss–Markov bias 2 m / 60 s, 1 Hz, 5 % dropouts
    fixes, fix = [], None
    for i in range(n):
        fix = gps.update(i * dt, xy[i]) or fix
        fixes.append(fix)
    compass = wrap_angle(h + rng.normal(0, math.radians(8), n))
    return xy, h, oxy, oh, fixes, compass


def run(estimator, data, dt=0.1):
    """Estimates (N, 3) east, north, heading; NaN before the first fix."""
    xy, h, oxy, oh, fixes, compass = data
    out = []
    for i in range(len(xy)):
        p = estimator.update(Sensors(i * dt, fixes[i], (oxy[i, 0], oxy[i, 1], oh[i]), float(compass[i])))
        out.append([np.nan] * 3 if p is None else [p.east, p.north, p.heading])
    return np.array(out)


def errors(est, xy, lag=40):
    """RMSE of positions, and of the 4-s displacements (what the policy's history sees), metres."""
    abs_err = np.linalg.norm(est[:, :2] - xy, axis=1)
    rel = np.linalg.norm((est[lag:, :2] - est[:-lag, :2]) - (xy[lag:] - xy[:-lag]), axis=1)
    return math.sqrt(np.nanmean(abs_err**2)), math.sqrt(np.nanmean(rel**2))


def test_fusion_beats_raw_gps_with_the_sim_noise_model():
    res = {"gps": [], "fused": [], "odometry": []}
    heading_errs = []
    for seed in range(3):  # the GPS bias drifts over a minute: average a few walks
        data = walk(seed=seed)
        xy, h = data[0], data[1]
        for name in res:
            est = run(build_estimator(name, GEO), data)
            res[name].append(errors(est, xy))
            if name == "fused":
                heading_errs.append(np.degrees(np.nanmean(np.abs(wrap_angle(est[100:, 2] - h[100:])))))
    (gps_abs, gps_rel), (fus_abs, fus_rel), (odo_abs, _) = (np.mean(res[k], axis=0) for k in res)
    # raw GPS wanders by metres; the fused history is nearly as smooth as odometry and stays anchored
    assert gps_abs > 3.0 and gps_rel > 3.0
    assert fus_abs < 0.75 * gps_abs
    assert fus_rel < 0.2 * gps_rel
    assert fus_abs < odo_abs  # odometry alone drifts away over 300 m
    assert max(heading_errs) < 5.0


def test_a_gps_jump_is_gated_then_accepted_if_it_persists():
    est = FusedEstimator(GEO)
    at = lambda e, n: GEO.to_latlon(np.array([e, n]))  # noqa: E731
    est.update(Sensors(0.0, Fix(0.0, *at(0, 0), 4.0), (0.0, 0.0, 0.0), 0.0))
    for i in range(1, 6):  # standing still, consistent fixes
        est.update(Sensors(float(i), Fix(float(i), *at(0, 0), 4.0), (0.0, 0.0, 0.0), 0.0))
    p = est.update(Sensors(6.0, Fix(6.0, *at(40, 0), 4.0), (0.0, 0.0, 0.0), 0.0))
    assert abs(p.east) < 0.5 and est.outliers == 1  # a 40 m multipath jump is refused
    for i in range(7, 7 + est.config.max_rejections + 1):
        p = est.update(Sensors(float(i), Fix(float(i), *at(40, 0), 4.0), (0.0, 0.0, 0.0), 0.0))
    assert p.east > 20.0  # it persists: the robot really is elsewhere


def test_estimators_wait_for_a_first_fix_and_name_missing_odometry():
    est = build_estimator("fused", GEO)
    assert est.update(Sensors(0.0, None, (0.0, 0.0, 0.0), None)) is None
    with pytest.raises(ValueError, match="no odometry"):
        est.update(Sensors(1.0, None, None, None))
    with pytest.raises(KeyError, match="known"):
        build_estimator("lidar", GEO)


def test_gps_estimator_heading_from_track_and_fix_time():
    est = GpsEstimator(GEO)
    at = lambda e, n: GEO.to_latlon(np.array([e, n]))  # noqa: E731
    est.update(Sensors(0.0, Fix(0.0, *at(0, 0), None), None, None))
    p = est.update(Sensors(1.5, Fix(1.0, *at(1.0, 1.0), None), None, None))
    assert p.heading == pytest.approx(math.pi / 4)  # north-east
    assert p.t == 1.0  # dated at the fix, so the watchdog sees its age


def test_a_known_start_anchors_the_filter():
    at = lambda e, n: GEO.to_latlon(np.array([e, n]))  # noqa: E731
    est = FusedEstimator(GEO, start=(10.0, 20.0), start_sigma=0.5)
    p = est.update(Sensors(0.0, Fix(0.0, *at(16.0, 20.0), 4.8), (0.0, 0.0, 0.0), 0.0))  # a fix 6 m off
    # σ_fix = 4.8 / 1.515 = 3.17 m vs 0.5 m: the fix moves the estimate by 6 · 0.25 / (0.25 + 10.04) = 0.15 m
    assert p.east == pytest.approx(10.0 + 6.0 * 0.25 / (0.25 + (4.8 / 1.515) ** 2), abs=1e-6)
    odo = OdometryEstimator(GEO, start=(10.0, 20.0))
    assert odo.update(Sensors(0.0, None, (0.0, 0.0, 0.0), math.pi / 2)).xy.tolist() == [10.0, 20.0]
    p = odo.update(Sensors(1.0, None, (0.0, 2.0, 0.0), math.pi / 2))  # 2 m "forward" = east
    assert p.xy == pytest.approx([12.0, 20.0]) and p.heading == pytest.approx(math.pi / 2)


def test_the_drifting_gps_error_in_the_state_and_map_matching_cut_the_error():
    """Started where the robot stands, on three 300 m walks with the simulator's receiver (most of its error drifts
    over a minute): the filter that carries the drift in its state halves the position error of the one that takes
    each fix as independent, and holding it to the route (here the walked path, sampled every 5 m) cuts it again."""
    from citywalker.deploy.fusion import FusionConfig, MapMatchedEstimator

    res = {"fused": [], "drift": [], "matched": []}
    for seed in range(3):
        data = walk(seed=seed)
        xy = data[0]
        start, route = tuple(xy[0]), xy[::50]
        ests = {
            "fused": FusedEstimator(GEO, start=start),
            "drift": FusedEstimator(GEO, FusionConfig(gps_bias_tau_s=60.0), start=start),
            "matched": MapMatchedEstimator(GEO, route, start=start),
        }
        for name, est in ests.items():
            res[name].append(errors(run(est, data), xy)[0])
    fused, drift, matched = (float(np.mean(res[k])) for k in res)
    assert drift < 0.7 * fused and matched < 0.6 * drift


def test_map_matching_keeps_a_steady_sideways_gps_error_off_the_estimate():
    """Walking north along the route with exact odometry while every fix is 6 m east: the independent-fix filter
    follows the fixes east, map-matching holds the estimate on the route line and still places it along it."""
    from citywalker.deploy.fusion import MapMatchedEstimator

    route = np.array([[0.0, 0.0], [0.0, 200.0]])
    fused, matched = FusedEstimator(GEO, start=(0.0, 0.0)), MapMatchedEstimator(GEO, route, start=(0.0, 0.0))
    pf, pm = steady_sideways_walk(fused, matched)
    assert pf.east > 3.0  # the white-noise filter has moved most of the way to the biased fixes
    assert abs(pm.east) < 0.5 and pm.north == pytest.approx(60.0, abs=1.0)
