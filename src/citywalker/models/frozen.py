"""The base of every loaded policy: its checkpoint's config and spec, its device, frozen in eval mode."""

from __future__ import annotations

import torch
from torch import nn

from citywalker.models.checkpoint import PolicyConfig


class FrozenPolicy(nn.Module):
    """What every loaded policy is (CityWalker's `Policy`, the baselines' `GoalImagePolicy`): its checkpoint's
    `PolicyConfig` and `spec`, its device, and eval mode with no gradients for good (`freeze` after building)."""

    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config

    def freeze(self) -> None:
        for p in self.parameters():
            p.requires_grad_(False)
        super().train(False)

    @property
    def spec(self):
        """The checkpoint's `citywalker.spec.PolicySpec`: label rate, context, horizon, target range, units."""
        return self.config.spec

    @property
    def device(self) -> torch.device:
        return next(self.parameters()).device

    def train(self, mode: bool = True):
        """A policy stays in eval mode (dropout off); train its network in a training run instead."""
        return super().train(False)
