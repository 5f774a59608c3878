import sys
from pathlib import Path

import pytest
import torch

from citywalker.models import CityWalkerModel, EncoderConfig, ModelConfig, save_policy

sys.path.insert(0, str(Path(__file__).parent))  # gps_fix.py, shared by the tests here

TINY = ModelConfig(width=32, depth=1, heads=2, ff_dim=64)
TINY_ENCODER = EncoderConfig(name="tiny", options={"dim": 32})


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory):
    """A tiny random policy checkpoint (tiny encoder, 1-layer transformer)."""
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.ckpt"
    save_policy(path, CityWalkerModel(TINY, encoder_dim=32), TINY_ENCODER)
    return path
