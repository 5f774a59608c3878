import math

import numpy as np
import pytest

from citywalker.deploy.controller import Controller, ControllerConfig


def line(x, y, n=5):
    """n waypoints evenly spaced from the robot towards (x, y)."""
    return np.linspace(0, 1, n + 1)[1:, None] * np.array([x, y])[None]


CFG = ControllerConfig(max_v=1.0, max_omega=1.0, lookahead=1.0)


def test_straight_ahead_drives_forward_without_turning():
    c = Controller(CFG).track(line(0.0, 4.0), dt=1.0)
    assert c.omega == pytest.approx(0.0)
    assert c.v == pytest.approx(0.8)  # look-ahead waypoint 0.8 m away, reached after 1 s
    c = Controller(CFG).track(line(0.0, 10.0), dt=1.0)
    assert c.v == pytest.approx(1.0)  # 2 m/s requested, clipped to max_v


def test_pure_pursuit_hand_worked():
    # look-ahead = waypoint 2 at (1, 2), reached after 2 s: speed √5 / 2 = 1.12 m/s, clipped to 0.5, × cos α
    cfg = ControllerConfig(max_v=0.5, max_omega=2.0, lookahead=2.0)
    wp = np.array([[0.5, 1.0], [1.0, 2.0], [1.5, 3.0], [2.0, 4.0], [2.5, 5.0]])
    c = Controller(cfg).track(wp, dt=1.0)
    alpha = math.atan2(1.0, 2.0)
    v = 0.5 * math.cos(alpha)
    assert c.target == (1.0, 2.0)
    assert c.v == pytest.approx(v)
    assert c.omega == pytest.approx(-2 * v * math.sin(alpha) / math.sqrt(5))  # right turn → negative ω
    assert c.omega < 0


@pytest.mark.parametrize("x, sign", [(-3.0, +1), (3.0, -1)])
def test_waypoints_beside_turn_towards_them(x, sign):
    c = Controller(CFG).track(line(x, 0.0), dt=1.0)
    assert c.v == 0.0  # 90° off: turn on the spot
    assert math.copysign(1, c.omega) == sign and abs(c.omega) == pytest.approx(1.0)


@pytest.mark.parametrize("x, sign", [(-1.0, +1), (1.0, -1)])
def test_waypoints_behind_turn_the_correct_way(x, sign):
    # waypoint behind and slightly left (x < 0) must turn left (ω > 0). ViNT's arctan(dy/dx) gets it wrong:
    wp = line(x, -4.0)
    c = Controller(CFG).track(wp, dt=1.0)
    assert c.v == 0.0 and math.copysign(1, c.omega) == sign
    # ViNT frame: dx forward, dy left → dx = y, dy = −x; its w = arctan(dy/dx) has the opposite sign here
    dx, dy = wp[-1][1], -wp[-1][0]
    assert math.copysign(1, math.atan(dy / dx)) == -sign


def test_limits_hold_and_curvature_is_kept():
    cfg = ControllerConfig(max_v=2.0, max_omega=0.3, lookahead=0.5, turn_in_place=math.radians(89))
    wp = line(3.0, 3.0)
    c = Controller(cfg).track(wp, dt=1.0)
    assert abs(c.omega) == pytest.approx(0.3) and 0 < c.v <= 2.0
    x, y = c.target
    assert -c.omega / c.v == pytest.approx(2 * x / (x * x + y * y))  # pure-pursuit curvature unchanged
    for wp in [line(0, 50), line(-50, 1), line(0.1, -50), line(20, 20)]:
        c = Controller(cfg).track(wp, dt=1.0)
        assert 0.0 <= c.v <= cfg.max_v and abs(c.omega) <= cfg.max_omega + 1e-12


def test_watchdog_and_arrival():
    ctl = Controller(ControllerConfig(frame_timeout=1.0, position_timeout=3.0))
    wp = line(0.0, 4.0)
    assert ctl.command(wp, dt=1.0, now=10.0, frame_time=9.5, position_time=8.0).status == "ok"
    stale = ctl.command(wp, dt=1.0, now=10.0, frame_time=8.9, position_time=10.0)
    assert stale.is_stop and stale.status == "stale_frame"
    stale = ctl.command(wp, dt=1.0, now=10.0, frame_time=10.0, position_time=6.5)
    assert stale.is_stop and stale.status == "stale_position"
    assert ctl.command(wp, 10.0, None, 10.0, dt=1.0).status == "stale_frame"
    assert ctl.command(None, 10.0, 10.0, 10.0).status == "no_plan"
    arrived = ctl.command(wp, 10.0, 10.0, 10.0, arrived=True, dt=1.0)
    assert arrived.is_stop and arrived.status == "arrived"


def test_bad_waypoints_are_refused():
    with pytest.raises(ValueError, match="NaN"):
        Controller().track(np.array([[0.0, np.nan]]), dt=1.0)
    with pytest.raises(ValueError, match="shape"):
        Controller().track(np.zeros((5, 3)), dt=1.0)
    with pytest.raises(ValueError, match="max_v"):
        ControllerConfig(max_v=0.0)


def test_face_turns_on_the_spot_towards_the_target_and_stops_on_stale_inputs():
    c = Controller()
    tol = c.config.face_tolerance
    right = c.face(np.array([1.0, 1.0]), now=1.0, frame_time=0.9, position_time=0.9, status="stop_head")
    assert right.v == 0.0 and right.omega == pytest.approx(-c.config.max_omega) and right.status == "stop_head"
    left = c.face(np.array([-0.5, 1.0]), now=1.0, frame_time=0.9, position_time=0.9, status="stop_head")
    assert left.v == 0.0 and left.omega == pytest.approx(c.config.turn_gain * math.atan2(0.5, 1.0))
    ahead = c.face(np.array([math.tan(tol * 0.9), 1.0]), now=1.0, frame_time=0.9, position_time=0.9, status="s")
    assert ahead.is_stop and ahead.status == "s"
    assert c.face(np.array([1.0, 0.0]), now=5.0, frame_time=0.9, position_time=4.9, status="s").status == "stale_frame"
    assert c.face(np.array([1.0, 0.0]), now=5.0, frame_time=4.9, position_time=0.9, status="s").is_stop
