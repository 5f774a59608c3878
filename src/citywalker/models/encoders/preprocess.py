"""Image preprocessing shared by the encoders: centre crop, resize, normalisation — one implementation.

All functions take and return (B, 3, H, W) float tensors; crops and sizes are (height, width) in pixels. An
encoder states its preprocessing as one `Preprocessing` (`FrameEncoder.preprocessing()`), which `apply` carries
out; an exported model stores it beside its graphs and runs the same `apply`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class Preprocessing:
    """What an encoder does to a frame before its network: centre crop → resize → (x − mean) / std.

    Attributes:
        crop: centre crop (height, width) in source pixels (None = none).
        resize: (height, width) after the crop (None = keep).
        antialias: antialias the resize when it shrinks.
        mean: per-channel mean subtracted (RGB in [0, 1]).
        std: per-channel divisor.
    """

    crop: tuple[int, int] | None
    resize: tuple[int, int] | None
    antialias: bool
    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    def input_size(self, frame_hw: tuple[int, int]) -> tuple[int, int]:
        """(height, width) of the network input made from a frame of `frame_hw`."""
        if self.resize is not None:
            return tuple(self.resize)
        h, w = frame_hw
        return (min(self.crop[0], h), min(self.crop[1], w)) if self.crop else (h, w)


def apply(frames: torch.Tensor, prep: Preprocessing) -> torch.Tensor:
    """(B, 3, H, W) RGB in [0, 1] → the network's input, as `prep` says."""
    return normalize(resize(center_crop(frames, prep.crop), prep.resize, prep.antialias), prep.mean, prep.std)


def center_crop(frames: torch.Tensor, crop: tuple[int, int] | None) -> torch.Tensor:
    """The central (h, w) window; a frame smaller than the crop in a dimension keeps that whole dimension."""
    if crop is None:
        return frames
    h, w = frames.shape[-2:]
    ch, cw = min(int(crop[0]), h), min(int(crop[1]), w)
    top, left = (h - ch) // 2, (w - cw) // 2
    return frames[..., top : top + ch, left : left + cw]


def resize(frames: torch.Tensor, size: tuple[int, int] | None, antialias: bool = True) -> torch.Tensor:
    """Bilinear resize to (h, w), antialiased when shrinking (unless `antialias` is False); None or the same size
    returns the input."""
    if size is None or tuple(frames.shape[-2:]) == tuple(size):
        return frames
    shrink = antialias and (size[0] < frames.shape[-2] or size[1] < frames.shape[-1])
    return F.interpolate(frames, size=tuple(size), mode="bilinear", align_corners=False, antialias=shrink)


def _channels(v: tuple[float, ...], like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(v, dtype=like.dtype, device=like.device).view(1, 3, 1, 1)


def normalize(frames: torch.Tensor, mean: tuple[float, ...], std: tuple[float, ...]) -> torch.Tensor:
    return (frames - _channels(mean, frames)) / _channels(std, frames)


def denormalize(x: torch.Tensor, mean: tuple[float, ...], std: tuple[float, ...]) -> torch.Tensor:
    """The inverse of `normalize`: a network input back in RGB [0, 1]."""
    return x * _channels(std, x) + _channels(mean, x)


def as_pair(v: tuple[int, int] | list[int] | None) -> tuple[int, int] | None:
    """A (height, width) pair from a list/tuple (YAML gives lists), checked positive."""
    if v is None:
        return None
    if len(v) != 2 or any(int(x) <= 0 for x in v):
        raise ValueError(f"expected (height, width) in pixels, got {v!r}")
    return int(v[0]), int(v[1])
