"""DINOv2 ViT encoders (`dinov2-small|base|large|giant`) built with `transformers`, class token features.

The paper's encoder is DINOv2 ViT-B/14 with frozen weights: the (layer-normed) class token of each frame.
Weights come from a hub id (`facebook/dinov2-base`, downloaded by `transformers` into its cache on first use) or
a local directory saved with `save_pretrained`; no weights ship with citywalker.

Preprocessing (goes into `describe()`, hence into the cache key): centre `crop` (height, width) in source
pixels, optional `resize` (height, width), ImageNet mean/std. The paper: 350×630 crop of 360×640 video frames
(the default); teleop frames 400×400 crop resized to 392×392 (`crop=(400, 400), resize=(392, 392)`).
Sizes that are not multiples of the patch (14) lose the remainder at the bottom/right, as in DINOv2.
"""

from __future__ import annotations

import hashlib
from functools import partial
from pathlib import Path
from typing import Any

import torch

from citywalker.models.encoders import preprocess as pp
from citywalker.models.encoders.base import FrameEncoder, register_encoder

HUB_IDS = {v: f"facebook/dinov2-{v}" for v in ("small", "base", "large", "giant")}
VIDEO_CROP = (350, 630)
TELEOP_CROP, TELEOP_RESIZE = (400, 400), (392, 392)


def _fingerprint(folder: Path) -> str:
    """Content fingerprint of a local weights folder: size + first and last MiB of each weights file."""
    h = hashlib.sha1()
    files = sorted(p for p in folder.iterdir() if p.suffix in (".safetensors", ".bin", ".json"))
    for p in files:
        size = p.stat().st_size
        h.update(f"{p.name}:{size}".encode())
        with open(p, "rb") as f:
            h.update(f.read(1 << 20))
            if size > 2 << 20:
                f.seek(-(1 << 20), 2)
                h.update(f.read())
    return h.hexdigest()[:16]


class DinoV2Encoder(FrameEncoder):
    """(B, 3, H, W) RGB in [0, 1] → (B, hidden) class token after the final layer norm.

    `weights`: hub id or local directory (default: the variant's hub id). `local_files_only` refuses downloads.
    The `transformers` model is `self.model` (a `Dinov2Model`), e.g. for loading other checkpoints into it.
    """

    def __init__(
        self,
        variant: str = "base",
        weights: str | None = None,
        crop: tuple[int, int] | None = VIDEO_CROP,
        resize: tuple[int, int] | None = None,
        local_files_only: bool = False,
    ):
        super().__init__()
        if variant not in HUB_IDS:
            raise ValueError(f"unknown DINOv2 variant {variant!r}; known: {sorted(HUB_IDS)}")
        try:
            from transformers import Dinov2Model
        except ModuleNotFoundError:
            raise RuntimeError("DINOv2 encoders need transformers (pip install citywalker installs it)") from None
        self.name = f"dinov2-{variant}"
        self.crop, self.resize = pp.as_pair(crop), pp.as_pair(resize)
        source = weights or HUB_IDS[variant]
        local = Path(source).expanduser()
        try:
            if local.is_dir():
                self.model = Dinov2Model.from_pretrained(str(local), local_files_only=True)
                self.weights_id = {"path": str(local.resolve()), "fingerprint": _fingerprint(local)}
            else:
                self.model = Dinov2Model.from_pretrained(source, local_files_only=local_files_only)
                self.weights_id = {"hub": source, "revision": getattr(self.model.config, "_commit_hash", None)}
        except OSError as e:
            raise RuntimeError(
                f"{self.name}: cannot load weights from {source!r} ({' '.join(str(e).split())[:300]}); give a hub id "
                "reachable from this machine or a local directory saved with Dinov2Model.save_pretrained"
            ) from None
        self.dim = int(self.model.config.hidden_size)
        self.patch = int(self.model.config.patch_size)

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        x = pp.resize(pp.center_crop(frames, self.crop), self.resize)
        return pp.normalize(x, pp.IMAGENET_MEAN, pp.IMAGENET_STD)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        return self.model(pixel_values=x).pooler_output

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "weights": self.weights_id,
            "crop": list(self.crop) if self.crop else None,
            "resize": list(self.resize) if self.resize else None,
            "mean": list(pp.IMAGENET_MEAN),
            "std": list(pp.IMAGENET_STD),
            "token": "cls",
        }


for _variant in HUB_IDS:
    register_encoder(f"dinov2-{_variant}")(partial(DinoV2Encoder, _variant))
