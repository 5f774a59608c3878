"""Small RGB images as "features": the image cache GNM, ViNT and NoMaD train from.

Those networks encode raw frames themselves (at 85×64 or 96×96), so what is worth caching is each frame resized
once: `citywalker features DATASET --encoder pixels --set width=85 --set height=64` stores (3·h·w) values per
pose row (float16, as every feature cache), read back as (3, h, w) images in [0, 1]. The resize is the one a
`GoalImagePolicy` applies at run time (`preprocess.resize`: bilinear, antialiased), so cached and live inputs are
the same.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from citywalker.models.encoders.base import FrameEncoder, register_encoder
from citywalker.models.encoders.preprocess import resize


@dataclass
class PixelsConfig:
    """Attributes:
    width: pixels across (the reference's image_size[0]).
    height: pixels down (image_size[1]).
    """

    width: int = 96
    height: int = 96

    def validate(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"pixels: need width, height ≥ 8, got {self.width}, {self.height}")


@register_encoder("pixels", config=PixelsConfig)
class PixelsEncoder(FrameEncoder):
    name = "pixels"

    def __init__(self, config: PixelsConfig | None = None):
        super().__init__()
        self.config = config or PixelsConfig()
        self.hw = (self.config.height, self.config.width)
        self.dim = 3 * self.config.height * self.config.width

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        return resize(frames, self.hw)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return x.clamp(0.0, 1.0).flatten(1)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "size_hw": list(self.hw), "resize": "bilinear, antialiased"}


def as_images(features: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """(…, 3·h·w) cached rows → (…, 3, h, w) images in [0, 1]."""
    return features.reshape(*features.shape[:-1], 3, *hw)
