"""The encoder interface and its registry.

Contract: `encoder(frames)` takes frames (B, 3, H, W) float RGB in [0, 1] of any size, applies the encoder's own
preprocessing (resize / crop / normalisation, fixed per encoder instance) and returns features (B, D) float32.
`encoder.key` names encoder + weights + preprocessing, so a feature cache keyed by it is never reused after any of
them changes. Encoders are frozen (eval mode, no gradients).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from typing import Any

import torch
from torch import nn


class FrameEncoder(nn.Module):
    """Base class: subclasses set `name`, `dim`, implement `preprocess` and `encode`, and describe their weights."""

    name: str = "base"
    dim: int = 0

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB in [0, 1] → the network's input tensor."""
        raise NotImplementedError

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Preprocessed input → (B, dim) features."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """Everything that changes the features: weights identity and preprocessing. Feeds `key`."""
        return {"name": self.name}

    @property
    def key(self) -> str:
        """A filesystem-safe key `<name>-<hash of describe()>` for the feature cache."""
        digest = hashlib.sha1(json.dumps(self.describe(), sort_keys=True).encode()).hexdigest()[:10]
        return f"{self.name}-{digest}"

    @torch.no_grad()
    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        if frames.ndim != 4 or frames.shape[1] != 3:
            raise ValueError(f"{self.name}: expected frames (B, 3, H, W), got {tuple(frames.shape)}")
        return self.encode(self.preprocess(frames.float())).float()


ENCODERS: dict[str, Callable[..., FrameEncoder]] = {}


def register_encoder(*names: str) -> Callable[[Callable[..., FrameEncoder]], Callable[..., FrameEncoder]]:
    def deco(factory: Callable[..., FrameEncoder]) -> Callable[..., FrameEncoder]:
        for n in names:
            ENCODERS[n] = factory
        return factory

    return deco


def build_encoder(name: str, **kwargs: Any) -> FrameEncoder:
    """Build a registered encoder by name, frozen and in eval mode."""
    _load_builtin()
    if name not in ENCODERS:
        raise KeyError(f"unknown encoder {name!r}; known: {sorted(ENCODERS)}")
    enc = ENCODERS[name](**kwargs)
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc


def _load_builtin() -> None:
    """Import the built-in encoder files so they register themselves."""
    import importlib

    for mod in ("tiny", "efficientnet", "dinov2"):
        try:
            importlib.import_module(f"citywalker.models.encoders.{mod}")
        except ModuleNotFoundError as e:
            if e.name != f"citywalker.models.encoders.{mod}":
                raise
