"""DINOv2 ViT encoders (`dinov2-small|base|large|giant`) built with `transformers`, class token features.

The paper's encoder is DINOv2 ViT-B/14 with frozen weights: the (layer-normed) class token of each frame.
Weights come from a hub id (`facebook/dinov2-base`, downloaded by `transformers` into its cache on first use) or
a local directory saved with `save_pretrained`; no weights ship with citywalker.

Preprocessing (goes into `describe()`, hence into the cache key): centre `crop` (height, width) in source
pixels, optional `resize` (height, width), ImageNet mean/std. The paper: 350×630 crop of 360×640 video frames
(the default); teleop frames 400×400 crop resized to 392×392 (`crop=(400, 400), resize=(392, 392)`).
Sizes that are not multiples of the patch (14) lose the remainder at the bottom/right, as in DINOv2.

`weights="random"` builds the variant's architecture with random weights (seeded by `seed`; benchmarks, tests);
`weights="checkpoint:<digest>"` builds the architecture for weights that the caller loads afterwards (a policy
checkpoint that carries its encoder, e.g. one imported from the reference project; `<digest>` names those
weights in the key). Neither downloads anything.

`pos_embed="hub"` resamples the 37×37 position embeddings the way DINOv2's own torch.hub model does (bicubic with
scale factors (n + 0.1) / 37); transformers ≥ 5 resamples to the exact size instead, which shifts the embeddings
of non-square inputs by up to ~15 % of their magnitude. The reference CityWalker model ran the hub model, so its
imported checkpoints use "hub"; the default ("transformers") keeps the keys of existing feature caches.
"""

from __future__ import annotations

import hashlib
import math
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import torch
import torch.nn.functional as F

from citywalker.errors import MissingDependencyError
from citywalker.models.encoders import preprocess as pp
from citywalker.models.encoders.base import FrameEncoder, register_encoder

HUB_IDS = {v: f"facebook/dinov2-{v}" for v in ("small", "base", "large", "giant")}
VIDEO_CROP = (350, 630)
TELEOP_CROP, TELEOP_RESIZE = (400, 400), (392, 392)
# the released models' architectures (patch 14, 518×518 position grid, layer scale), for weights="random"/"checkpoint:"
ARCHITECTURES = {
    "small": {"hidden_size": 384, "num_hidden_layers": 12, "num_attention_heads": 6},
    "base": {"hidden_size": 768, "num_hidden_layers": 12, "num_attention_heads": 12},
    "large": {"hidden_size": 1024, "num_hidden_layers": 24, "num_attention_heads": 16},
    "giant": {"hidden_size": 1536, "num_hidden_layers": 40, "num_attention_heads": 24, "use_swiglu_ffn": True},
}
CHECKPOINT_WEIGHTS = "checkpoint:"


def _architecture(variant: str, seed: int):
    """The variant's `Dinov2Model` with random weights drawn from `seed` (the global RNG is left untouched).

    Built on the meta device and filled directly (normal(0, 0.02) weights and tokens, zero biases, unit norms and
    layer scales): transformers' own initialisation of ViT-B takes ~13 s on a CPU. Under a `meta` default device
    the model stays on meta (an architecture-only build)."""
    from transformers import Dinov2Config, Dinov2Model

    cfg = Dinov2Config(image_size=518, patch_size=14, layerscale_value=1.0, **ARCHITECTURES[variant])
    with torch.device("meta"):
        model = Dinov2Model(cfg)
    if torch.empty(0).device.type == "meta":
        return model
    model = model.to_empty(device="cpu")
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if name.endswith("lambda1") or (name.endswith("weight") and p.ndim == 1):
                p.fill_(cfg.layerscale_value if name.endswith("lambda1") else 1.0)
            elif name.endswith("bias") or name.endswith("mask_token"):
                p.zero_()
            else:
                p.copy_(torch.randn(p.shape, generator=g) * cfg.initializer_range)
    return model


def _hub_interpolate_pos_encoding(self, embeddings: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """DINOv2's torch.hub resampling of the position embeddings (bound to a `Dinov2Embeddings`)."""
    pos = self.position_embeddings
    n_patches, n_pos = embeddings.shape[1] - 1, pos.shape[1] - 1
    if n_patches == n_pos and height == width:
        return pos
    patch = self.patch_embeddings.patch_size
    patch_h, patch_w = (patch, patch) if isinstance(patch, int) else patch
    h0, w0, m = height // patch_h, width // patch_w, int(math.sqrt(n_pos))
    grid = pos[:, 1:].float().reshape(1, m, m, -1).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, scale_factor=((h0 + 0.1) / m, (w0 + 0.1) / m), mode="bicubic", antialias=False)
    grid = grid.permute(0, 2, 3, 1).reshape(1, h0 * w0, -1).to(pos.dtype)
    return torch.cat([pos[:, :1], grid], dim=1)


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


class _FixedPositions(torch.nn.Module):
    """`encoder.encode` with the position embeddings `fixed` (1, 1 + patches, dim) for one input size."""

    def __init__(self, encoder: DinoV2Encoder, fixed: torch.Tensor):
        super().__init__()
        self.encoder = encoder
        self.register_buffer("fixed", fixed)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        emb = self.encoder.model.embeddings
        own = emb.__dict__.get("interpolate_pos_encoding")  # the "hub" resampling, when set
        emb.interpolate_pos_encoding = lambda embeddings, height, width: self.fixed
        try:
            return self.encoder.encode(x).float()
        finally:
            if own is None:
                del emb.interpolate_pos_encoding
            else:
                emb.interpolate_pos_encoding = own


@dataclass
class DinoV2Config:
    """Attributes:
    variant: `small`, `base`, `large` or `giant` (fixed by the registered name `dinov2-<variant>`).
    weights: hub id or local directory (default: the variant's hub id), `random`, or `checkpoint:<digest>`.
    crop: centre crop (height, width) in source pixels (default: the paper's 350×630 of 360×640 video).
    resize: (height, width) after the crop (None = keep).
    local_files_only: refuse downloads (the hub id must be in the local cache).
    seed: draws the weights of `weights="random"`.
    pos_embed: how position embeddings are resampled: `transformers` or `hub` (see the module docstring).
    """

    variant: Literal["small", "base", "large", "giant"] = "base"
    weights: str | None = None
    crop: tuple[int, int] | None = VIDEO_CROP
    resize: tuple[int, int] | None = None
    local_files_only: bool = False
    seed: int = 0
    pos_embed: Literal["transformers", "hub"] = "transformers"


@register_encoder("dinov2-small", config=DinoV2Config, variant="small")
@register_encoder("dinov2-base", config=DinoV2Config, variant="base")
@register_encoder("dinov2-large", config=DinoV2Config, variant="large")
@register_encoder("dinov2-giant", config=DinoV2Config, variant="giant")
class DinoV2Encoder(FrameEncoder):
    """(B, 3, H, W) RGB in [0, 1] → (B, hidden) class token after the final layer norm.

    `weights`: hub id or local directory (default: the variant's hub id). `local_files_only` refuses downloads.
    The `transformers` model is `self.model` (a `Dinov2Model`), e.g. for loading other checkpoints into it.
    """

    def __init__(self, config: DinoV2Config | None = None):
        super().__init__()
        self.config = c = config or DinoV2Config()
        variant, weights, crop, resize = c.variant, c.weights, c.crop, c.resize
        local_files_only, seed, pos_embed = c.local_files_only, c.seed, c.pos_embed
        try:
            from transformers import Dinov2Model
        except ModuleNotFoundError:
            raise MissingDependencyError(
                "DINOv2 encoders need transformers (pip install citywalker installs it)"
            ) from None
        self.name = f"dinov2-{variant}"
        self.crop, self.resize = pp.as_pair(crop), pp.as_pair(resize)
        self.pos_embed = pos_embed
        source = weights or HUB_IDS[variant]
        local = Path(source).expanduser()
        try:
            if source == "random":
                self.model = _architecture(variant, seed)
                self.weights_id = {"random_seed": seed}
            elif source.startswith(CHECKPOINT_WEIGHTS):
                self.model = _architecture(variant, seed)
                self.weights_id = {"checkpoint": source[len(CHECKPOINT_WEIGHTS) :]}
                self._weights_pending = True  # encode() refuses until load_state_dict brings the weights
            elif local.is_dir():
                self.model = Dinov2Model.from_pretrained(str(local), local_files_only=True)
                self.weights_id = {"path": str(local.resolve()), "fingerprint": _fingerprint(local)}
            else:
                self.model = Dinov2Model.from_pretrained(source, local_files_only=local_files_only)
                self.weights_id = {"hub": source, "revision": getattr(self.model.config, "_commit_hash", None)}
        except OSError as e:
            raise MissingDependencyError(
                f"{self.name}: cannot load weights from {source!r} ({' '.join(str(e).split())[:300]}); give a hub id "
                "reachable from this machine or a local directory saved with Dinov2Model.save_pretrained"
            ) from None
        self.dim = int(self.model.config.hidden_size)
        self.patch = int(self.model.config.patch_size)
        if pos_embed == "hub":
            emb = self.model.embeddings
            emb.interpolate_pos_encoding = types.MethodType(_hub_interpolate_pos_encoding, emb)

    _weights_pending = False

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self._weights_pending = False
        return result

    def preprocessing(self) -> pp.Preprocessing:
        return pp.Preprocessing(self.crop, self.resize, True, pp.IMAGENET_MEAN, pp.IMAGENET_STD)

    def export_module(self, input_size: tuple[int, int]) -> torch.nn.Module:
        """The network with its position embeddings resampled once for `input_size` and kept as a constant: the
        resampling's scale factors are computed from the input's shape, which a traced graph cannot carry."""
        n = (input_size[0] // self.patch) * (input_size[1] // self.patch)
        with torch.no_grad():
            fixed = self.model.embeddings.interpolate_pos_encoding(torch.zeros(1, n + 1, self.dim), *input_size)
        return _FixedPositions(self, fixed.clone())

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        if self._weights_pending:
            raise RuntimeError(
                f"{self.name}: weights {self.weights_id} live in a policy checkpoint; use the encoder of "
                "citywalker.load_policy(CHECKPOINT) (building it by name gives an architecture without them)"
            )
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
        } | ({"pos_embed": "hub"} if self.pos_embed == "hub" else {})
