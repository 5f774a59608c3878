"""A tiny random convolutional encoder for tests: fast, deterministic from its seed, no weights to load."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from citywalker.models.encoders import preprocess as pp
from citywalker.models.encoders.base import FrameEncoder, register_encoder


@dataclass
class TinyConfig:
    """Attributes:
    dim: feature size D.
    size: frames are resized to size × size first.
    seed: draws the random weights.
    """

    dim: int = 32
    size: int = 64
    seed: int = 0

    def validate(self) -> None:
        if self.dim < 1 or self.size < 8:
            raise ValueError(f"tiny: need dim ≥ 1 and size ≥ 8, got {self.dim}, {self.size}")


@register_encoder("tiny", config=TinyConfig)
class TinyEncoder(FrameEncoder):
    name = "tiny"

    def __init__(self, config: TinyConfig | None = None):
        super().__init__()
        self.config = config or TinyConfig()
        dim, seed = self.config.dim, self.config.seed
        self.dim, self.size, self.seed = dim, self.config.size, seed
        g = torch.Generator().manual_seed(seed)
        self.conv1 = nn.Conv2d(3, 16, 5, stride=2, padding=2)
        self.conv2 = nn.Conv2d(16, dim, 3, stride=2, padding=1)
        with torch.no_grad():
            for p in self.parameters():
                p.copy_(torch.randn(p.shape, generator=g) * 0.2)

    def preprocessing(self) -> pp.Preprocessing:
        return pp.Preprocessing(None, (self.size, self.size), False, (0.5, 0.5, 0.5), (1.0, 1.0, 1.0))

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv2(F.relu(self.conv1(x))).mean(dim=(2, 3))

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "dim": self.dim, "size": self.size, "seed": self.seed}
