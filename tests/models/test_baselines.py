"""GNM, ViNT and NoMaD against independent forwards written from the reference's semantics
(`reference_baselines.py`), with every tensor of their state dicts accounted for; the robot ↔ agent frame by hand;
the policy adapter's frame and units."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from citywalker.geometry import agent_to_robot, robot_to_agent
from citywalker.models.baselines.gnm import GNM, GNMConfig
from citywalker.models.baselines.nomad import NoMaD, NoMaDConfig, sample_actions
from citywalker.models.baselines.vint import ViNT, ViNTConfig

sys.path.insert(0, str(Path(__file__).parent))
import reference_baselines as ref  # noqa: E402


def _randomised(net: torch.nn.Module, seed: int) -> torch.nn.Module:
    """Random non-trivial values everywhere (BatchNorm statistics and GroupNorm affines included)."""
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, t in net.state_dict().items():
            if name.endswith("running_var"):
                t.copy_(0.5 + torch.rand(t.shape, generator=g))
            elif name.endswith("running_mean"):
                t.copy_(0.1 * torch.randn(t.shape, generator=g))
            elif t.is_floating_point() and not name.endswith("pos_enc") and (name.endswith(".weight") and t.ndim == 1):
                t.copy_(1 + 0.1 * torch.randn(t.shape, generator=g))
    return net.eval()


def _unused_ok(state, used, allowed: tuple[str, ...]):
    left = sorted(k for k in set(state) - used if not k.endswith("num_batches_tracked"))
    bad = [k for k in left if not any(a in k for a in allowed)]
    assert not bad, f"tensors the reference's forward never reads: {bad[:8]}"


def test_robot_and_agent_frames_by_hand():
    # robot frame: x forward, y left; agent frame: x right, y forward
    robot = np.array([[1.0, 0.0], [0.0, 1.0], [2.0, -3.0]])
    agent = robot_to_agent(robot)
    assert np.allclose(agent, [[0.0, 1.0], [-1.0, 0.0], [3.0, 2.0]])  # forward; left; 2 ahead, 3 right
    assert np.allclose(agent_to_robot(agent), robot)
    t = torch.tensor(robot, requires_grad=True)
    assert torch.allclose(robot_to_agent(t), torch.tensor(agent))
    assert np.allclose(robot, [[1.0, 0.0], [0.0, 1.0], [2.0, -3.0]])  # the input is left unchanged


def test_gnm_matches_the_reference_forward():
    net = _randomised(GNM(GNMConfig()), 0)
    assert sum(p.numel() for p in net.parameters()) == pytest.approx(8.7e6, rel=0.01)  # the paper's 8.7 M
    g = torch.Generator().manual_seed(1)
    obs, goal = torch.randn(2, 18, 64, 85, generator=g), torch.randn(2, 3, 64, 85, generator=g)
    w = ref.Weights(net.state_dict())
    with torch.no_grad():
        d, a = net(obs, goal)
        d_ref, a_ref = ref.gnm(w, obs, goal)
    assert torch.allclose(d, d_ref, atol=1e-4, rtol=1e-4) and torch.allclose(a, a_ref, atol=1e-4, rtol=1e-4)
    assert torch.allclose(a[..., 2:].norm(dim=-1), torch.ones(2, 5))
    _unused_ok(w.state, w.used, ())


@pytest.fixture(scope="module")
def vint_net():
    return _randomised(ViNT(ViNTConfig(mha_num_attention_heads=2, mha_num_attention_layers=2)), 2)


def test_vint_matches_the_reference_forward(vint_net):
    assert sum(p.numel() for p in ViNT(ViNTConfig()).parameters()) == pytest.approx(29.7e6, rel=0.01)
    g = torch.Generator().manual_seed(3)
    obs, goal = torch.randn(2, 18, 64, 85, generator=g), torch.randn(2, 3, 64, 85, generator=g)
    w = ref.Weights(vint_net.state_dict())
    with torch.no_grad():
        d, a = vint_net(obs, goal)
        d_ref, a_ref = ref.vint(w, obs, goal, heads=2, layers=2)
    assert torch.allclose(d, d_ref, atol=1e-4, rtol=1e-4) and torch.allclose(a, a_ref, atol=1e-4, rtol=1e-4)
    # the template layer the reference registers but never runs; the EfficientNets' unused classifiers
    _unused_ok(w.state, w.used, ("decoder.sa_layer.",))


@pytest.fixture(scope="module")
def nomad_net():
    cfg = NoMaDConfig(mha_num_attention_heads=2, mha_num_attention_layers=2)
    net = _randomised(NoMaD(cfg), 4)
    assert not any(k.endswith("running_mean") for k in net.state_dict())  # GroupNorm, not BatchNorm
    return net


def test_nomad_encoder_distance_and_noise_match_the_reference(nomad_net):
    assert sum(p.numel() for p in NoMaD(NoMaDConfig()).parameters()) == pytest.approx(19.1e6, rel=0.01)
    g = torch.Generator().manual_seed(5)
    obs, goal = torch.randn(2, 12, 96, 96, generator=g), torch.randn(2, 3, 96, 96, generator=g)
    mask = torch.tensor([0, 1])
    w = ref.Weights(nomad_net.state_dict())
    with torch.no_grad():
        cond = nomad_net("vision_encoder", obs_img=obs, goal_img=goal, input_goal_mask=mask)
        cond_ref = ref.nomad_encoder(w, obs, goal, mask, heads=2, layers=2)
        assert torch.allclose(cond, cond_ref, atol=1e-4, rtol=1e-4)
        dist = nomad_net("dist_pred_net", obsgoal_cond=cond)
        assert torch.allclose(dist, ref.nomad_distance(w, cond), atol=1e-5)
        sample = torch.randn(2, 8, 2, generator=g)
        eps = nomad_net("noise_pred_net", sample=sample, timestep=torch.tensor(7), global_cond=cond)
        assert torch.allclose(eps, ref.nomad_noise(w, sample, 7, cond), atol=1e-4, rtol=1e-4)
        # masking the goal changes the encoding of row 1 only
        unmasked = nomad_net("vision_encoder", obs_img=obs, goal_img=goal, input_goal_mask=torch.tensor([0, 0]))
        assert torch.allclose(unmasked[0], cond[0], atol=1e-5) and not torch.allclose(unmasked[1], cond[1], atol=1e-3)
    _unused_ok(w.state, w.used, ("vision_encoder.sa_layer.",))


def test_nomad_sampling_matches_ddpm_with_the_same_noise(nomad_net):
    cond = torch.randn(3, 256, generator=torch.Generator().manual_seed(6))
    ours = sample_actions(nomad_net, cond, torch.Generator().manual_seed(7))
    theirs = ref.ddpm_sample(ref.Weights(nomad_net.state_dict()), cond, 8, torch.Generator().manual_seed(7))
    assert ours.shape == (3, 8, 2)
    assert torch.allclose(ours, theirs, atol=1e-4, rtol=1e-4)


def test_policy_predicts_in_the_agent_frame_and_step_units(vint_net):
    from citywalker.models.baselines.families import ViNTFamily
    from citywalker.models.baselines.policy import GoalImagePolicy
    from citywalker.models.checkpoint import PolicyConfig

    fam = ViNTFamily(vint_net.cfg)
    policy = GoalImagePolicy(vint_net, fam, PolicyConfig(spec=fam.spec(), family="vint"))
    g = torch.Generator().manual_seed(8)
    frames, goal = torch.rand(2, 6, 3, 120, 160, generator=g), torch.rand(2, 3, 120, 160, generator=g)
    wp, dist = policy.predict(frames, goal)
    obs = policy.preprocess(frames)
    assert obs.shape == (2, 18, 64, 85)
    d, a = vint_net(obs, policy.preprocess(goal[:, None]))
    assert torch.allclose(dist, d[:, 0], atol=1e-5)
    assert torch.allclose(wp[..., 0], -a[..., 1], atol=1e-5) and torch.allclose(wp[..., 1], a[..., 0], atol=1e-5)
    with pytest.raises(ValueError, match="frames must be"):
        policy.predict(frames[:, :5], goal)
