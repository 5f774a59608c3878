"""Loss terms against hand-worked numbers, and switching terms off."""

from __future__ import annotations

import math

import pytest
import torch

from citywalker.models.citywalker import ModelOutput
from citywalker.training.losses import LossConfig, orientation_loss, policy_losses


def _out(wp, logit, feat):
    return ModelOutput(torch.tensor(wp), torch.tensor(logit), torch.tensor(feat))


def test_hand_worked_total():
    # one sample; predicted waypoints (k, 0), true (0, k): L1 = mean |·| = (2·15)/10 = 3; every cosine is 0
    wp_pred = [[[float(k), 0.0] for k in range(1, 6)]]
    wp_true = torch.tensor([[[0.0, float(k)] for k in range(1, 6)]])
    feat = [[[1.0, 2.0]] * 5]
    batch = {"waypoints": wp_true, "arrival": torch.tensor([1.0]), "future_features": torch.zeros(1, 5, 2)}
    terms = policy_losses(_out(wp_pred, [[0.0]], feat), batch, LossConfig())
    assert terms["waypoint"].item() == pytest.approx(3.0)
    assert terms["orientation"].item() == pytest.approx(1.0)
    assert terms["arrival"].item() == pytest.approx(math.log(2))  # logit 0 → p = ½
    assert terms["feature"].item() == pytest.approx(2.5)  # (1² + 2²) / 2
    assert terms["total"].item() == pytest.approx(3.0 + 5.0 * 1.0 + math.log(2) + 0.1 * 2.5)


def test_stop_term_weighs_its_positives():
    """Logits 0 give p = ½: BCE ln 2 each; the positive counts `stop_pos_weight` times: (3 ln 2 + ln 2) / 2."""
    wp = [[[0.0, float(k)] for k in range(1, 6)]] * 2
    out = ModelOutput(torch.tensor(wp), torch.zeros(2, 1), torch.zeros(2, 5, 2), torch.zeros(2, 1))
    batch = {"waypoints": torch.tensor(wp), "arrival": torch.zeros(2), "stop": torch.tensor([1.0, 0.0])}
    cfg = LossConfig(feature=0.0, stop=2.0, stop_pos_weight=3.0)
    terms = policy_losses(out, batch, cfg)
    assert terms["stop"].item() == pytest.approx(2 * math.log(2))
    assert terms["total"].item() == pytest.approx(math.log(2) + 2.0 * 2 * math.log(2), abs=1e-6)
    del batch["stop"]  # stored evaluation sets carry no stop labels: the term is left out
    assert "stop" not in policy_losses(out, batch, cfg)


def test_orientation_loss_values():
    a = torch.tensor([[[1.0, 0.0], [0.0, 2.0]]])
    assert orientation_loss(a, a).item() == pytest.approx(0.0, abs=1e-6)
    assert orientation_loss(a, -a).item() == pytest.approx(2.0, abs=1e-6)
    b = torch.tensor([[[1.0, 1.0], [0.0, 2.0]]])  # 45° and 0° → mean cos = (√½ + 1) / 2
    assert orientation_loss(a, b).item() == pytest.approx(1 - (math.sqrt(0.5) + 1) / 2, abs=1e-6)


def test_terms_switch_off():
    batch = {"waypoints": torch.ones(2, 5, 2), "arrival": torch.zeros(2)}  # no future features needed
    out = ModelOutput(torch.zeros(2, 5, 2), torch.zeros(2, 1), torch.zeros(2, 5, 4))
    terms = policy_losses(out, batch, LossConfig(orientation=0.0, feature=0.0))
    assert set(terms) == {"waypoint", "arrival", "total"}
    assert terms["total"].item() == pytest.approx(1.0 + math.log(2))
    with pytest.raises(ValueError):
        LossConfig(0, 0, 0, 0).validate()
