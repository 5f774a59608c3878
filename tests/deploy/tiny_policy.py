"""A tiny random policy checkpoint (tiny encoder, one 32-wide layer) for the deployment tests."""

from __future__ import annotations

from pathlib import Path

import torch

from citywalker.models import CityWalkerModel, EncoderConfig, ModelConfig, save_policy
from citywalker.spec import PolicySpec

TINY = ModelConfig(width=32, depth=1, heads=2, ff_dim=64)
TINY_ENCODER = EncoderConfig(name="tiny", options={"dim": 32})


def save_tiny_policy(path: Path, seed: int = 0) -> Path:
    """Random weights drawn from `seed`, the paper's spec."""
    torch.manual_seed(seed)
    save_policy(path, CityWalkerModel(TINY, encoder_dim=32), TINY_ENCODER, spec=PolicySpec.reference())
    return path
