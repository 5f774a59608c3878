"""An independent plain-torch forward of the reference CityWalker model, in its own tensor layout, for tests.

Written from the reference's semantics, not from our modules: DINOv2 as its torch.hub ViT (fused qkv, layer
scales, position embeddings resampled bicubically with scale factors (n + 0.1) / 37), ImageNet normalisation
before a torchvision-style centre crop, the polar Fourier coordinates, a hand-written pre-norm transformer and
the MLP head with cumulative waypoints. Also builds random checkpoints in the reference's Lightning layout.
"""

from __future__ import annotations

import argparse
import math
import sys

import torch
import torch.nn.functional as F

MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


class DictNamespace(argparse.Namespace):
    """Stand-in for the reference training script's config class (pickled as `__main__.DictNamespace`)."""

    def __init__(self, **kwargs):
        for k, v in kwargs.items():
            setattr(self, k, DictNamespace(**v) if isinstance(v, dict) else v)


DictNamespace.__module__ = "__main__"
DictNamespace.__qualname__ = "DictNamespace"


def official_state(
    g: torch.Generator, dino_dim: int = 384, dino_depth: int = 12, depth: int = 2, ff: int = 256, stray: bool = True
) -> dict[str, torch.Tensor]:
    """Random tensors under the reference's names (no `model.` prefix); head width = dino_dim."""

    def r(*shape, s=0.02):
        return torch.randn(*shape, generator=g) * s

    d, sd = dino_dim, {}
    sd["mean"], sd["std"] = MEAN.clone(), STD.clone()
    sd["obs_encoder.cls_token"] = r(1, 1, d, s=0.5)
    sd["obs_encoder.pos_embed"] = r(1, 1370, d, s=0.5)
    sd["obs_encoder.mask_token"] = r(1, d)
    sd["obs_encoder.patch_embed.proj.weight"] = r(d, 3, 14, 14, s=0.05)
    sd["obs_encoder.patch_embed.proj.bias"] = r(d, s=0.1)
    for i in range(dino_depth):
        b = f"obs_encoder.blocks.{i}."
        for n in ("norm1", "norm2"):
            sd[b + n + ".weight"], sd[b + n + ".bias"] = 1 + r(d, s=0.1), r(d, s=0.1)
        sd[b + "attn.qkv.weight"], sd[b + "attn.qkv.bias"] = r(3 * d, d, s=0.06), r(3 * d, s=0.1)
        sd[b + "attn.proj.weight"], sd[b + "attn.proj.bias"] = r(d, d, s=0.05), r(d, s=0.1)
        sd[b + "ls1.gamma"], sd[b + "ls2.gamma"] = r(d, s=0.3), r(d, s=0.3)
        sd[b + "mlp.fc1.weight"], sd[b + "mlp.fc1.bias"] = r(4 * d, d, s=0.05), r(4 * d, s=0.1)
        sd[b + "mlp.fc2.weight"], sd[b + "mlp.fc2.bias"] = r(d, 4 * d, s=0.03), r(d, s=0.1)
    sd["obs_encoder.norm.weight"], sd["obs_encoder.norm.bias"] = 1 + r(d, s=0.1), r(d, s=0.1)
    sd["cord_embedding.freq_bands"] = 2.0 ** torch.linspace(0, 5, 6)
    sd["compress_goal_enc.weight"], sd["compress_goal_enc.bias"] = r(d, 156, s=0.1), r(d, s=0.1)
    pe = torch.zeros(6, d)
    pos = torch.arange(6.0).unsqueeze(1)
    div = torch.exp(torch.arange(0, d, 2).float() * (-math.log(10000.0) / d))
    pe[:, 0::2], pe[:, 1::2] = torch.sin(pos * div), torch.cos(pos * div)
    sd["predictor.positional_encoding.pos_enc"] = pe.unsqueeze(0)
    layers = [f"predictor.sa_decoder.layers.{i}." for i in range(depth)] + (["predictor.sa_layer."] if stray else [])
    for b in layers:
        sd[b + "self_attn.in_proj_weight"], sd[b + "self_attn.in_proj_bias"] = r(3 * d, d, s=0.06), r(3 * d, s=0.1)
        sd[b + "self_attn.out_proj.weight"], sd[b + "self_attn.out_proj.bias"] = r(d, d, s=0.05), r(d, s=0.1)
        sd[b + "linear1.weight"], sd[b + "linear1.bias"] = r(ff, d, s=0.05), r(ff, s=0.1)
        sd[b + "linear2.weight"], sd[b + "linear2.bias"] = r(d, ff, s=0.05), r(d, s=0.1)
        for n in ("norm1", "norm2"):
            sd[b + n + ".weight"], sd[b + n + ".bias"] = 1 + r(d, s=0.1), r(d, s=0.1)
    dims = [6 * d, 256, 128, 64, 32]
    for j, i in enumerate((0, 2, 4, 6)):
        sd[f"predictor_mlp.{i}.weight"] = r(dims[j + 1], dims[j], s=1 / math.sqrt(dims[j]))
        sd[f"predictor_mlp.{i}.bias"] = r(dims[j + 1], s=0.1)
    sd["wp_predictor.weight"], sd["wp_predictor.bias"] = r(10, 32, s=0.3), r(10, s=0.3)
    sd["arrive_predictor.weight"], sd["arrive_predictor.bias"] = r(1, 32, s=0.3), r(1, s=0.3)
    return sd


def hyper_parameters(heads: int = 4, crop=(70, 126), resize=(70, 126), **model_over) -> dict:
    model = {
        "type": "citywalker_feat",
        "do_rgb_normalize": True,
        "do_resize": True,
        "obs_encoder": {"type": "dinov2_vits14", "context_size": 5, "crop": list(crop), "resize": list(resize)},
        "output_coordinate_repr": "euclidean",
        "cord_embedding": {"type": "input_target", "num_freqs": 6, "include_input": True},
        "encoder_feat_dim": 768,
        "decoder": {"type": "attention", "len_traj_pred": 5, "num_heads": heads, "num_layers": 2, "ff_dim_factor": 4},
    }
    model.update(model_over)
    return {
        "project": DictNamespace(name="CityWalker", run_name="test"),
        "training": DictNamespace(batch_size=8, max_epochs=10, direction_loss_weight=5.0, feature_loss_weight=0.1),
        "model": DictNamespace(**model),
    }


def save_lightning(path, state: dict[str, torch.Tensor], hparams: dict) -> None:
    """Write a checkpoint laid out like the reference's Lightning files (pickling `__main__.DictNamespace`)."""
    main = sys.modules["__main__"]
    main.DictNamespace = DictNamespace
    try:
        torch.save(
            {
                "epoch": 9,
                "global_step": 1000,
                "pytorch-lightning_version": "2.4.0",
                "state_dict": {"model." + k: v for k, v in state.items()},
                "loops": {"fit_loop": {"state_dict": {}}},
                "callbacks": {"ModelCheckpoint{'monitor': None}": {"best_model_path": "x.ckpt"}},
                "optimizer_states": [{"state": {}, "param_groups": [{"lr": 2e-4, "params": [0]}]}],
                "lr_schedulers": [{"T_max": 10, "last_epoch": 9}],
                "hparams_name": "cfg",
                "hyper_parameters": hparams,
            },
            path,
        )
    finally:
        delattr(main, "DictNamespace")


def _hub_pos(pos: torch.Tensor, h0: int, w0: int) -> torch.Tensor:
    m = int(math.sqrt(pos.shape[1] - 1))
    grid = pos[:, 1:].reshape(1, m, m, -1).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, scale_factor=((h0 + 0.1) / m, (w0 + 0.1) / m), mode="bicubic", antialias=False)
    assert grid.shape[-2:] == (h0, w0)
    return torch.cat([pos[:, :1], grid.permute(0, 2, 3, 1).reshape(1, h0 * w0, -1)], 1)


def dinov2_cls(sd: dict[str, torch.Tensor], x: torch.Tensor, heads: int) -> torch.Tensor:
    """torch.hub DINOv2 forward: normalised (N, 3, H, W), H and W multiples of 14 → (N, D) normed class token."""
    p = "obs_encoder."
    n, _, h, w = x.shape
    t = F.conv2d(x, sd[p + "patch_embed.proj.weight"], sd[p + "patch_embed.proj.bias"], stride=14)
    t = t.flatten(2).transpose(1, 2)
    d = t.shape[-1]
    t = torch.cat([sd[p + "cls_token"].expand(n, -1, -1), t], 1) + _hub_pos(sd[p + "pos_embed"], h // 14, w // 14)
    i = 0
    while f"{p}blocks.{i}.norm1.weight" in sd:
        b = f"{p}blocks.{i}."
        y = F.layer_norm(t, (d,), sd[b + "norm1.weight"], sd[b + "norm1.bias"], eps=1e-6)
        qkv = F.linear(y, sd[b + "attn.qkv.weight"], sd[b + "attn.qkv.bias"])
        q, k, v = qkv.reshape(n, -1, 3, heads, d // heads).permute(2, 0, 3, 1, 4)
        att = ((q * (d // heads) ** -0.5) @ k.transpose(-2, -1)).softmax(-1)
        o = F.linear((att @ v).transpose(1, 2).reshape(n, -1, d), sd[b + "attn.proj.weight"], sd[b + "attn.proj.bias"])
        t = t + sd[b + "ls1.gamma"] * o
        y = F.layer_norm(t, (d,), sd[b + "norm2.weight"], sd[b + "norm2.bias"], eps=1e-6)
        y = F.linear(F.gelu(F.linear(y, sd[b + "mlp.fc1.weight"], sd[b + "mlp.fc1.bias"])), sd[b + "mlp.fc2.weight"])
        t = t + sd[b + "ls2.gamma"] * (y + sd[b + "mlp.fc2.bias"])
        i += 1
    return F.layer_norm(t, (d,), sd[p + "norm.weight"], sd[p + "norm.bias"], eps=1e-6)[:, 0]


def _encoder_layer(sd: dict, b: str, x: torch.Tensor, heads: int) -> torch.Tensor:
    n, s, d = x.shape
    y = F.layer_norm(x, (d,), sd[b + "norm1.weight"], sd[b + "norm1.bias"])  # eps 1e-5, PyTorch's default
    q, k, v = F.linear(y, sd[b + "self_attn.in_proj_weight"], sd[b + "self_attn.in_proj_bias"]).chunk(3, -1)
    q, k, v = (z.reshape(n, s, heads, d // heads).transpose(1, 2) for z in (q, k, v))
    att = (q @ k.transpose(-2, -1) / math.sqrt(d // heads)).softmax(-1)
    o = (att @ v).transpose(1, 2).reshape(n, s, d)
    x = x + F.linear(o, sd[b + "self_attn.out_proj.weight"], sd[b + "self_attn.out_proj.bias"])
    y = F.layer_norm(x, (d,), sd[b + "norm2.weight"], sd[b + "norm2.bias"])
    y = F.linear(F.gelu(F.linear(y, sd[b + "linear1.weight"], sd[b + "linear1.bias"])), sd[b + "linear2.weight"])
    return x + y + sd[b + "linear2.bias"]


def reference_forward(
    sd: dict[str, torch.Tensor], frames: torch.Tensor, coords: torch.Tensor, crop, dino_heads: int, heads: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """frames (B, 5, 3, H, W) in [0, 1], coords (B, 6, 2) → waypoints (B, 5, 2), arrival logits (B, 1)."""
    b, n = frames.shape[:2]
    x = (frames.reshape(b * n, *frames.shape[2:]) - sd["mean"]) / sd["std"]
    h, w = x.shape[-2:]
    top, left = int(round((h - crop[0]) / 2.0)), int(round((w - crop[1]) / 2.0))  # torchvision's centre crop
    x = x[..., top : top + crop[0], left : left + crop[1]]
    obs = dinov2_cls(sd, x, dino_heads).reshape(b, n, -1)
    cx, cy = coords[..., 0:1], coords[..., 1:2]
    r, th = torch.sqrt(cx**2 + cy**2), torch.atan2(cy, cx)
    f = sd["cord_embedding.freq_bands"]
    polar = torch.cat([r, th, torch.sin(th * f), torch.cos(th * f), torch.sin(r * f), torch.cos(r * f)], -1)
    goal = F.linear(polar.reshape(b, -1), sd["compress_goal_enc.weight"], sd["compress_goal_enc.bias"])
    t = torch.cat([obs, goal[:, None]], 1) + sd["predictor.positional_encoding.pos_enc"]
    i = 0
    while f"predictor.sa_decoder.layers.{i}.norm1.weight" in sd:
        t = _encoder_layer(sd, f"predictor.sa_decoder.layers.{i}.", t, heads)
        i += 1
    z = t.reshape(b, -1)
    for j, idx in enumerate((0, 2, 4, 6)):
        z = F.linear(z, sd[f"predictor_mlp.{idx}.weight"], sd[f"predictor_mlp.{idx}.bias"])
        if j < 3:
            z = F.relu(z)
    deltas = F.linear(z, sd["wp_predictor.weight"], sd["wp_predictor.bias"]).reshape(b, 5, 2)
    return torch.cumsum(deltas, 1), F.linear(z, sd["arrive_predictor.weight"], sd["arrive_predictor.bias"])
