import math

import numpy as np
import pytest
import torch

import citywalker
from citywalker.deploy.fusion import Pose
from citywalker.deploy.navigator import Navigator, NavigatorInputError, StaleInputError, StraightPlanner
from citywalker.deploy.robot import RobotConfig


def frames_seq(n, seed=0):
    rng = np.random.default_rng(seed)
    return [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8) for _ in range(n)]


@pytest.fixture()
def policy(tiny_ckpt):
    return citywalker.load_policy(str(tiny_ckpt))


def walk_north(nav, frames, dt, speed=1.0, goal=(3.0, 20.0)):
    plan = None
    for i, f in enumerate(frames):
        t = i * dt
        plan = nav.plan(t, f, Pose(t, 0.0, speed * t, 0.0), np.array(goal))
    return plan


@pytest.mark.parametrize("dt", [1.0, 0.25])
def test_matches_the_policy_on_the_five_context_frames(policy, dt):
    """At any control rate the model sees the frames and positions of t−4 s … t, in step units."""
    step = 0.5  # metres per label step: 1 m/s robot → 2 steps per second of walking
    nav = Navigator(policy, step_length=step)
    frames = frames_seq(int(round(6 / dt)) + 1)
    plan = walk_north(nav, frames, dt)
    t_end = (len(frames) - 1) * dt
    idx = [int(round((t_end - k) / dt)) for k in (4, 3, 2, 1, 0)]
    x = torch.from_numpy(np.stack([frames[i] for i in idx])).permute(0, 3, 1, 2).float().unsqueeze(0) / 255
    # hand-worked coords: walking north at 1 m/s facing north → past positions (0, −4 m) … (0, 0); target
    # (3, 20) seen from (0, 6): 3 m right, 14 m ahead; all ÷ 0.5 m
    coords = torch.tensor([[[0, -8], [0, -6], [0, -4], [0, -2], [0, 0], [6, 28]]], dtype=torch.float32)
    wp, logit = policy.predict(x, coords)
    np.testing.assert_allclose(plan.waypoints, wp[0].numpy() * step, rtol=1e-5, atol=1e-6)
    assert plan.arrival_prob == pytest.approx(float(torch.sigmoid(logit[0, 0])), abs=1e-6)
    assert plan.waypoints.shape == (5, 2)


def test_a_hold_by_a_safety_layer_does_not_enter_the_history(policy):
    """Walked north at 1 m/s for 6 s, held 20 s at (0, 6), released: the model sees the walk before the hold
    (hand-worked below) as if it had just ended here, not 4 s of standing."""
    nav = Navigator(policy, step_length=1.0)
    frames = frames_seq(8)
    walk_north(nav, frames[:7], dt=1.0)  # plans at t = 0 … 6 s, the last at (0, 6)
    t = 26.0
    nav.resume_after_hold(t, pose_t=t)
    plan = nav.plan(t, frames[7], Pose(t, 0.0, 6.0, 0.0), np.array([3.0, 20.0]))
    # the history moved 20 s on: slots t−4 … t−1 read the walk's positions at 2 … 5 s (0, −4 … −1 m from here)
    # and its frames, the slot t the current pose and frame; target (3, 20) from (0, 6): 3 right, 14 ahead
    x = torch.from_numpy(np.stack([frames[i] for i in (2, 3, 4, 5, 7)])).permute(0, 3, 1, 2).float()[None] / 255
    coords = torch.tensor([[[0, -4], [0, -3], [0, -2], [0, -1], [0, 0], [3, 14]]], dtype=torch.float32)
    wp, _ = policy.predict(x, coords)
    np.testing.assert_allclose(plan.waypoints, wp[0].numpy(), rtol=1e-5, atol=1e-6)


def test_encodes_only_the_newest_frame(policy):
    calls = []
    enc = policy.encoder
    orig = enc.forward
    enc.forward = lambda x: calls.append(tuple(x.shape)) or orig(x)
    nav = Navigator(policy, step_length=1.0)
    walk_north(nav, frames_seq(12), dt=0.5)
    assert calls == [(1, 3, 48, 64)] * 12
    assert len(nav.features) <= 10  # the caches cover the 4 s context, nothing more


def test_heading_rotates_the_target_into_the_agent_frame(policy):
    nav = Navigator(policy, step_length=2.0)
    east = Pose(0.0, 10.0, 5.0, math.pi / 2)  # facing east
    nav.plan(0.0, frames_seq(1)[0], east, np.array([30.0, 5.0]))
    np.testing.assert_allclose(nav.coords(0.0, east, np.array([30.0, 5.0]))[-1], [0.0, 10.0], atol=1e-9)
    np.testing.assert_allclose(nav.coords(0.0, east, np.array([10.0, 25.0]))[-1], [-10.0, 0.0], atol=1e-9)
    # far targets are pulled in to the 50 steps of training, direction kept
    far = nav.coords(0.0, east, np.array([1010.0, 5.0]))[-1]
    np.testing.assert_allclose(far, [0.0, 50.0], atol=1e-9)
    assert len(nav.coords(0.0, east, np.array([30.0, 5.0]))) == 6


def test_input_validation(policy):
    nav = Navigator(policy, step_length=1.0)
    f = frames_seq(1)[0]
    p = Pose(1.0, 0.0, 0.0, 0.0)
    g = np.array([0.0, 10.0])
    with pytest.raises(NavigatorInputError, match="shape"):
        nav.plan(1.0, f[..., :2], p, g)
    with pytest.raises(NavigatorInputError, match="shape"):
        nav.plan(1.0, f.transpose(2, 0, 1), p, g)
    with pytest.raises(NavigatorInputError, match="dtype"):
        nav.plan(1.0, f.astype(np.int32), p, g)
    with pytest.raises(NavigatorInputError, match=r"\[0, 1\]"):
        nav.plan(1.0, f.astype(np.float32), p, g)  # 0..255 floats
    with pytest.raises(NavigatorInputError, match="finite"):
        nav.plan(1.0, f, Pose(1.0, np.nan, 0.0, 0.0), g)
    with pytest.raises(NavigatorInputError, match="goal"):
        nav.plan(1.0, f, p, np.array([np.nan, 1.0]))
    with pytest.raises(StaleInputError, match="older"):
        nav.plan(10.0, f, p, g)
    with pytest.raises(StaleInputError, match="newer"):
        nav.plan(0.5, f, p, g)
    nav.plan(1.0, f, p, g)
    with pytest.raises(NavigatorInputError, match="not after"):
        nav.plan(1.0, f, p, g)  # repeated frame time
    with pytest.raises(NavigatorInputError, match="not after"):
        nav.plan(0.9, f, Pose(0.9, 0.0, 0.0, 0.0), g)  # frame from the past
    with pytest.raises(NavigatorInputError, match="goes back"):
        nav.plan(2.0, f, Pose(0.5, 0.0, 0.0, 0.0), g)
    assert nav.plan(2.0, f.astype(np.float32) / 255, Pose(2.0, 0.0, 0.5, 0.0), g).waypoints.shape == (5, 2)


def test_from_checkpoint_and_reset(tiny_ckpt):
    nav = Navigator.from_checkpoint(tiny_ckpt, RobotConfig(cruise_speed_mps=1.0))
    assert nav.step_length == 1.0 and nav.rate_hz == 1.0  # 1 m/s at the checkpoint's 1 Hz
    walk_north(nav, frames_seq(3), dt=1.0)
    nav.reset()
    assert not nav.features and not nav.positions
    nav.plan(0.0, frames_seq(1)[0], Pose(0.0, 0.0, 0.0, 0.0), np.array([0.0, 5.0]))  # time may restart


def test_straight_planner_walks_at_the_goal():
    sp = StraightPlanner(step_length=1.5)
    plan = sp.plan(0.0, frames_seq(1)[0], Pose(0.0, 0.0, 0.0, math.pi / 2), np.array([0.0, 5.0]))
    # goal 5 m north of a robot facing east: to its left (−x); steps of 1.5 m, capped at the goal
    np.testing.assert_allclose(plan.waypoints[:, 0], [-1.5, -3.0, -4.5, -5.0, -5.0], atol=1e-9)
    np.testing.assert_allclose(plan.waypoints[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(plan.world()[-1], [0.0, 5.0], atol=1e-9)
    assert plan.arrival_prob is None


def test_a_policy_with_a_stop_head_stands_while_it_says_so(tmp_path):
    """The stop head's probability comes with every plan; at or above the threshold the waypoints are the
    current position (the controller stops), below it they are the model's."""
    import dataclasses

    from tiny_policy import TINY, TINY_ENCODER

    from citywalker.models import CityWalkerModel, save_policy
    from citywalker.spec import PolicySpec

    torch.manual_seed(0)
    model = CityWalkerModel(dataclasses.replace(TINY, stop_head=True), encoder_dim=32)
    plans = {}
    for bias in (-10.0, 10.0):
        with torch.no_grad():
            model.stop_predictor[-1].weight.zero_()
            model.stop_predictor[-1].bias.fill_(bias)
        path = tmp_path / f"stop{bias}.ckpt"
        save_policy(path, model, TINY_ENCODER, spec=PolicySpec.reference())
        nav = Navigator(citywalker.load_policy(str(path)), step_length=1.0)
        plans[bias] = walk_north(nav, frames_seq(6), dt=1.0)
    go, stand = plans[-10.0], plans[10.0]
    assert go.stop_prob == pytest.approx(1 / (1 + math.exp(10.0))) and np.abs(go.waypoints).max() > 0.01
    assert stand.stop_prob == pytest.approx(1 / (1 + math.exp(-10.0))) and np.all(stand.waypoints == 0.0)
    assert stand.stands and not go.stands
    assert stand.arrival_prob == pytest.approx(go.arrival_prob)  # the rest of the network is the same
