"""The CityWalker network: shapes, the fixed position encoding, cumulative waypoints, projections, names."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from citywalker.models.citywalker import CityWalkerModel, ModelConfig, sinusoidal_positions

SMALL = ModelConfig(width=32, depth=2, heads=4, ff_dim=64)
OFFICIAL_NAMES = Path(__file__).resolve().parents[3] / "shared" / "reference" / "official_citywalker_state_dict.txt"


def test_sinusoidal_positions_by_hand():
    pe = sinusoidal_positions(3, 4)[0]
    # ω = [1, 10000^(−1/2) = 0.01]; even channels sin, odd channels cos
    assert pe[0].tolist() == pytest.approx([0, 1, 0, 1])
    assert pe[1].tolist() == pytest.approx([math.sin(1), math.cos(1), math.sin(0.01), math.cos(0.01)], abs=1e-6)
    assert pe[2].tolist() == pytest.approx([math.sin(2), math.cos(2), math.sin(0.02), math.cos(0.02)], abs=1e-6)


def test_forward_shapes_and_cumulative_waypoints():
    torch.manual_seed(0)
    model = CityWalkerModel(SMALL, encoder_dim=32).eval()
    obs, coords = torch.randn(3, 5, 32), torch.randn(3, 6, 2)
    out = model(obs, coords)
    assert out.waypoints.shape == (3, 5, 2)
    assert out.arrival_logits.shape == (3, 1)
    assert out.future_features.shape == (3, 5, 32)
    # recompute by hand from the parts: tokens → transformer → flatten → MLP → deltas → cumsum
    goal = model.compress_goal_enc(model.cord_embedding(coords)).unsqueeze(1)
    tokens = torch.cat([obs, goal], 1) + sinusoidal_positions(6, 32)
    h = model.predictor.sa_decoder(tokens)
    hidden = model.predictor_mlp(h.reshape(3, -1))
    deltas = model.wp_predictor(hidden).view(3, 5, 2)
    expect = torch.stack([deltas[:, : k + 1].sum(1) for k in range(5)], 1)
    torch.testing.assert_close(out.waypoints, expect, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(out.future_features, h[:, :5])
    torch.testing.assert_close(out.arrival_logits, model.arrive_predictor(hidden))


@pytest.mark.parametrize("stop_input", ["frame", "hidden"])
def test_a_stop_head_adds_one_output_and_nothing_else(stop_input):
    import dataclasses

    torch.manual_seed(0)
    plain = CityWalkerModel(SMALL, encoder_dim=32).eval()
    torch.manual_seed(0)
    with_stop = CityWalkerModel(dataclasses.replace(SMALL, stop_head=True, stop_input=stop_input), encoder_dim=32)
    with_stop.eval()
    extra = set(with_stop.state_dict()) - set(plain.state_dict())
    assert all(k.startswith("stop_predictor.") for k in extra) and extra
    if stop_input == "hidden":  # one Linear on the hidden state, as before
        assert extra == {"stop_predictor.weight", "stop_predictor.bias"}
    assert plain(torch.randn(1, 5, 32), torch.randn(1, 6, 2)).stop_logits is None
    with_stop.load_state_dict(plain.state_dict(), strict=False)
    obs, coords = torch.randn(3, 5, 32), torch.randn(3, 6, 2)
    a, b = plain(obs, coords), with_stop(obs, coords)
    torch.testing.assert_close(a.waypoints, b.waypoints)
    if stop_input == "hidden":
        tokens = torch.cat([obs, with_stop.compress_goal_enc(with_stop.cord_embedding(coords)).unsqueeze(1)], 1)
        hidden = with_stop.predictor_mlp(with_stop.predictor(tokens).reshape(3, -1))
        torch.testing.assert_close(b.stop_logits, with_stop.stop_predictor(hidden))
    else:  # the current frame's features alone: neither the past frames nor the positions move it
        torch.testing.assert_close(b.stop_logits, with_stop.stop_predictor(obs[:, -1]))
        other = torch.cat([torch.randn(3, 4, 32), obs[:, -1:]], 1)
        torch.testing.assert_close(with_stop(other, torch.randn(3, 6, 2)).stop_logits, b.stop_logits)


def test_mlp_has_no_relu_after_last_layer():
    model = CityWalkerModel(SMALL, encoder_dim=32)
    kinds = [type(m).__name__ for m in model.predictor_mlp]
    assert kinds == ["Linear", "ReLU", "Linear", "ReLU", "Linear", "ReLU", "Linear"]
    assert [m.out_features for m in model.predictor_mlp if hasattr(m, "out_features")] == [256, 128, 64, 32]


def test_projection_when_encoder_dim_differs():
    model = CityWalkerModel(SMALL, encoder_dim=48).eval()
    out = model(torch.randn(2, 5, 48), torch.randn(2, 6, 2))
    assert out.future_features.shape == (2, 5, 48)
    assert model.compress_obs_enc.in_features == 48 and model.feature_head.out_features == 48
    same = CityWalkerModel(SMALL, encoder_dim=32)
    assert not hasattr(same, "compress_obs_enc") and not hasattr(same, "feature_head")


def test_bad_inputs_and_config():
    model = CityWalkerModel(SMALL, encoder_dim=32)
    with pytest.raises(ValueError, match="obs_features"):
        model(torch.randn(2, 4, 32), torch.randn(2, 6, 2))
    with pytest.raises(ValueError, match="coords"):
        model(torch.randn(2, 5, 32), torch.randn(2, 5, 2))
    with pytest.raises(ValueError, match="divide"):
        CityWalkerModel(ModelConfig(width=30, heads=4), 30)


def test_paper_config_names_and_shapes_match_the_official_model(require):
    """Non-encoder tensors of the paper-size model carry the official names and shapes (the stray layer aside)."""
    require.path(OFFICIAL_NAMES)
    official = {}
    for line in OFFICIAL_NAMES.read_text().splitlines():
        if line and not line.startswith("#"):
            name, shape = line.split()
            if not name.startswith(("obs_encoder.", "mean", "std", "predictor.sa_layer.")):
                official[name] = tuple(int(s) for s in shape.split("x"))
    with torch.device("meta"):
        model = CityWalkerModel(ModelConfig(), encoder_dim=768)
    ours = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    assert ours == official
