"""The policies the speed benches run: random weights (speed does not depend on them), built from configs."""

from __future__ import annotations

import torch

from citywalker.models import CityWalkerModel, EncoderConfig, ModelConfig, Policy, PolicyConfig
from citywalker.models.checkpoint import with_image
from citywalker.spec import PolicySpec

CPU_SMALL = ModelConfig(width=256, depth=4, heads=4, ff_dim=1024)  # the cpu_small network (4 × 256)


def random_policy(enc_cfg: EncoderConfig, model_cfg: ModelConfig) -> Policy:
    """The encoder `enc_cfg` builds (its own weights) in front of a network of `model_cfg` seeded with 0."""
    encoder = enc_cfg.build()
    torch.manual_seed(0)
    model = CityWalkerModel(model_cfg, encoder.dim)
    spec = with_image(PolicySpec.reference(), encoder)
    cfg = PolicyConfig(spec=spec, model=model_cfg, encoder=enc_cfg, encoder_dim=encoder.dim, encoder_key=encoder.key)
    return Policy(model, encoder, cfg)
