"""The encoder interface and its registry.

Contract: `encoder(frames)` takes frames (B, 3, H, W) float RGB in [0, 1] of any size, applies the encoder's own
preprocessing (resize / crop / normalisation, fixed per encoder instance) and returns features (B, D) float32.
`encoder.key` names encoder + weights + preprocessing, so a feature cache keyed by it is never reused after any of
them changes. Encoders are frozen (eval mode, no gradients).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import torch
from torch import nn

from citywalker.models.encoders import preprocess as pp
from citywalker.registry import Registry


class FrameEncoder(nn.Module):
    """Base class: subclasses set `name`, `dim`, state their `preprocessing` (or override `preprocess`), implement
    `encode`, and describe their weights."""

    name: str = "base"
    dim: int = 0

    def preprocessing(self) -> pp.Preprocessing:
        """The crop, resize and normalisation in front of the network (what an exported model stores)."""
        raise NotImplementedError(f"{self.name}: states no Preprocessing")

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) RGB in [0, 1] → the network's input tensor."""
        return pp.apply(frames, self.preprocessing())

    def export_module(self, input_size: tuple[int, int]) -> nn.Module:
        """A module mapping the network input (B, 3, h, w) at `input_size` to (B, dim) features, traceable for
        ONNX export (an encoder whose graph depends on the input size fixes it here)."""
        return _Encode(self)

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


class _Encode(nn.Module):
    """`encoder.encode` as a module of its own (the preprocessing stays outside the exported graph)."""

    def __init__(self, encoder: FrameEncoder):
        super().__init__()
        self.encoder = encoder

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.encoder.encode(x).float()


ENCODERS: Registry[FrameEncoder] = Registry(
    "encoder",
    "citywalker.encoders",
    [f"citywalker.models.encoders.{m}" for m in ("tiny", "efficientnet", "dinov2", "pixels")],
)


def register_encoder(name: str, *, config: type | None = None, **presets: Any):
    """Decorator: register an encoder class (taking its config dataclass) under `name`; see `citywalker.registry`."""
    return ENCODERS.register(name, config=config, **presets)


def build_encoder(name: str, **options: Any) -> FrameEncoder:
    """Build a registered encoder by name from its config's fields, frozen and in eval mode."""
    enc = ENCODERS.build(name, options)
    enc.eval()
    for p in enc.parameters():
        p.requires_grad_(False)
    return enc
