"""GNM, ViNT and NoMaD at the reference's sizes with random weights, for the throughput and latency benches."""

from __future__ import annotations

import torch

from citywalker.config import to_dict
from citywalker.models.baselines.policy import GoalImagePolicy
from citywalker.models.checkpoint import PolicyConfig
from citywalker.models.families import GOAL_IMAGE_FAMILIES, goal_image_family


def family_policy(name: str) -> GoalImagePolicy:
    fam = goal_image_family(name)
    torch.manual_seed(0)
    return GoalImagePolicy(
        fam.build_network(), fam, PolicyConfig(spec=fam.spec(), family=name, network=to_dict(fam.cfg))
    )


def training_batch(fam, n: int, g: torch.Generator) -> dict[str, torch.Tensor]:
    """A preprocessed batch as `GoalImageLightning` feeds the family's loss."""
    h, w = fam.image_hw
    return {
        "obs": torch.randn(n, 3 * fam.context, h, w, generator=g),
        "goal": torch.randn(n, 3, h, w, generator=g),
        "actions": torch.randn(n, fam.horizon, 4, generator=g),
        "distance": torch.randint(0, 21, (n,), generator=g).float(),
        "action_mask": torch.ones(n),
    }


__all__ = ["GOAL_IMAGE_FAMILIES", "family_policy", "training_batch"]
