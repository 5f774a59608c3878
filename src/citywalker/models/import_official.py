"""Convert a checkpoint of the reference CityWalker project into a citywalker policy checkpoint.

The reference releases Lightning checkpoints: `state_dict` holds the model's tensors under `model.` — its DINOv2
image encoder in the naming of DINOv2's torch.hub model (`obs_encoder.blocks.N.attn.qkv` fused, `ls1/ls2.gamma`
layer scales, `norm`, `pos_embed` for 518×518) and the navigation network under names our `CityWalkerModel`
shares (`cord_embedding`, `compress_goal_enc`, `predictor`, `predictor_mlp`, `wp_predictor`, `arrive_predictor`).
`hyper_parameters` is its training config pickled as `__main__.DictNamespace` (an argparse.Namespace subclass of
its training script).

Reading is safe: torch's weights-only unpickler with exactly one extra global, `__main__.DictNamespace`, mapped to
a plain namespace (`ReferenceNamespace`); any other global is refused and no pickled code ever runs.

Key accounting is strict — every tensor is used or explained, and anything else is an error:
- `obs_encoder.*` → the `transformers` Dinov2Model of a `dinov2-<variant>` encoder (qkv split into q, k, v);
  the encoder is rebuilt with the reference's crop / resize and DINOv2's own (torch.hub) position-embedding
  resampling, and its weights are stored in the output (`weights="checkpoint:<digest>"`);
- `obs_encoder.mask_token` → loaded too (used only for masked-image pre-training, never at inference);
- `mean`, `std` → checked to be the ImageNet statistics the encoder applies;
- `cord_embedding.freq_bands`, `predictor.positional_encoding.pos_enc` → loaded and checked against ours;
- `predictor.sa_layer.*` → dropped: a copy of one transformer layer that the reference registers but never runs;
- everything else → `CityWalkerModel`, by name.
"""

from __future__ import annotations

import argparse
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from citywalker.models.checkpoint import (
    CheckpointError,
    EncoderConfig,
    load_weights_only,
    save_policy,
    tensor_digest,
)
from citywalker.models.citywalker import CityWalkerModel, ModelConfig, sinusoidal_positions
from citywalker.models.encoders.preprocess import IMAGENET_MEAN, IMAGENET_STD
from citywalker.spec import PolicySpec

PREFIX = "model."
STRAY = "predictor.sa_layer."
ENCODER = "obs_encoder."
VARIANTS = {(384, 12): "small", (768, 12): "base", (1024, 24): "large", (1536, 40): "giant"}


class ReferenceNamespace(argparse.Namespace):
    """What the reference's pickled `__main__.DictNamespace` config objects are read as (attributes only)."""


class OfficialCheckpointError(CheckpointError):
    """A file that is not a usable reference CityWalker checkpoint; the message names the file and why."""


@dataclass
class ImportReport:
    """What the import did with each tensor, and the configuration it derived."""

    model_tensors: int = 0
    encoder_tensors: int = 0
    explained: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    model: ModelConfig | None = None
    encoder: EncoderConfig | None = None


def _plain(v: Any) -> Any:
    """Reference config values → plain YAML-able data."""
    if isinstance(v, argparse.Namespace):
        return {k: _plain(x) for k, x in vars(v).items()}
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_plain(x) for x in v]
    if v is None or isinstance(v, bool | int | float | str):
        return v
    return str(v)


def read_official(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any] | None]:
    """(state dict without the `model.` prefix, training config as plain data or None), read without running code."""
    path = Path(path)
    if not path.is_file():
        raise OfficialCheckpointError(f"{path}: no such file")
    try:
        with torch.serialization.safe_globals([(ReferenceNamespace, "__main__.DictNamespace")]):
            raw = load_weights_only(path)
    except Exception as e:  # untrusted bytes; the weights-only unpickler ran no code whatever it raised
        m = re.search(r"(?:Unsupported global: GLOBAL|unsupported GLOBAL) (\S+)", str(e))
        if m:
            raise OfficialCheckpointError(
                f"{path}: refused: its pickle names the global {m.group(1)}, which a CityWalker checkpoint never "
                "needs (only __main__.DictNamespace is allowed); nothing from it was run"
            ) from None
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise OfficialCheckpointError(f"{path}: not a PyTorch checkpoint ({first[:200]})") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("state_dict"), dict):
        raise OfficialCheckpointError(f"{path}: not a Lightning checkpoint (no 'state_dict' mapping)")
    sd = raw["state_dict"]
    if not any(str(k).startswith(PREFIX + "predictor.") for k in sd):
        raise OfficialCheckpointError(
            f"{path}: not a CityWalker checkpoint (no '{PREFIX}predictor.*' tensors; first keys: {list(sd)[:3]})"
        )
    other = [k for k in sd if not str(k).startswith(PREFIX)]
    if other:
        raise OfficialCheckpointError(f"{path}: tensors outside '{PREFIX}': {other[:5]}")
    hp = raw.get("hyper_parameters")
    return {k[len(PREFIX) :]: v for k, v in sd.items()}, (_plain(hp) if hp is not None else None)


def _get(cfg: dict | None, dotted: str, default: Any = None) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return default
        node = node[part]
    return node


def _check_reference_config(hp: dict | None, path: Path, report: ImportReport) -> None:
    if hp is None:
        report.notes.append("no hyper_parameters: assumed the paper's settings (8 heads, 350×630 crop)")
        return
    expect = {
        "model.type": "citywalker_feat",
        "model.cord_embedding.type": "input_target",
        "model.cord_embedding.include_input": True,
        "model.output_coordinate_repr": "euclidean",
        "model.decoder.type": "attention",
        "model.do_rgb_normalize": True,
    }
    for key, want in expect.items():
        got = _get(hp, key, want)
        if got != want:
            raise OfficialCheckpointError(
                f"{path}: a reference model with {key} = {got!r}; only the CityWalker model ({key} = {want!r}) "
                "is supported"
            )
    enc = str(_get(hp, "model.obs_encoder.type", "dinov2_vitb14"))
    if not enc.startswith("dinov2"):
        raise OfficialCheckpointError(f"{path}: image encoder {enc!r}; only DINOv2 checkpoints are supported")


def _split_dinov2(enc: dict[str, torch.Tensor], path: Path) -> tuple[str, dict[str, torch.Tensor]]:
    """torch.hub DINOv2 tensors → (variant, transformers Dinov2Model state dict in the 5.x names)."""
    try:
        dim = enc["cls_token"].shape[-1]
    except KeyError:
        raise OfficialCheckpointError(f"{path}: no {ENCODER}cls_token") from None
    blocks = sorted({int(k.split(".")[1]) for k in enc if k.startswith("blocks.")})
    if any(re.match(r"blocks\.\d+\.\d+\.", k) for k in enc):
        raise OfficialCheckpointError(f"{path}: chunked DINOv2 blocks (block_chunks > 0) are not supported")
    variant = VARIANTS.get((dim, len(blocks)))
    if variant is None or blocks != list(range(len(blocks))):
        raise OfficialCheckpointError(
            f"{path}: DINOv2 with width {dim} and {len(blocks)} blocks is not a released size"
        )
    out: dict[str, torch.Tensor] = {}
    used: set[str] = set()

    def take(src: str, dst: str) -> None:
        if src not in enc:
            raise OfficialCheckpointError(f"{path}: missing {ENCODER}{src}")
        out[dst] = enc[src]
        used.add(src)

    take("cls_token", "embeddings.cls_token")
    take("mask_token", "embeddings.mask_token")
    take("pos_embed", "embeddings.position_embeddings")
    take("patch_embed.proj.weight", "embeddings.patch_embeddings.projection.weight")
    take("patch_embed.proj.bias", "embeddings.patch_embeddings.projection.bias")
    take("norm.weight", "layernorm.weight")
    take("norm.bias", "layernorm.bias")
    swiglu = "blocks.0.mlp.w12.weight" in enc
    for i in blocks:
        b, t = f"blocks.{i}.", f"encoder.layer.{i}."
        for n in ("norm1", "norm2"):
            take(b + f"{n}.weight", t + f"{n}.weight")
            take(b + f"{n}.bias", t + f"{n}.bias")
        for kind in ("weight", "bias"):
            qkv = enc.get(b + f"attn.qkv.{kind}")
            if qkv is None or qkv.shape[0] != 3 * dim:
                raise OfficialCheckpointError(f"{path}: {ENCODER}{b}attn.qkv.{kind} missing or not (3·{dim}, …)")
            q, k, v = qkv.split(dim, dim=0)
            out[t + f"attention.q_proj.{kind}"], out[t + f"attention.k_proj.{kind}"] = q, k
            out[t + f"attention.v_proj.{kind}"] = v
            used.add(b + f"attn.qkv.{kind}")
            take(b + f"attn.proj.{kind}", t + f"attention.o_proj.{kind}")
            mlp = (("w12", "weights_in"), ("w3", "weights_out")) if swiglu else (("fc1", "fc1"), ("fc2", "fc2"))
            for src, dst in mlp:
                take(b + f"mlp.{src}.{kind}", t + f"mlp.{dst}.{kind}")
        take(b + "ls1.gamma", t + "layer_scale1.lambda1")
        take(b + "ls2.gamma", t + "layer_scale2.lambda1")
    left = sorted(set(enc) - used)
    if left:
        raise OfficialCheckpointError(f"{path}: unexplained encoder tensors: {[ENCODER + k for k in left[:8]]}")
    return variant, out


def to_transformers_names(state: dict[str, torch.Tensor], target_keys: set[str]) -> dict[str, torch.Tensor]:
    """Rename 5.x-style Dinov2Model keys to the naming of the installed `transformers` (4.x used
    `attention.attention.{query,key,value}` and `attention.output.dense`), with the encoder module's prefix."""
    prefix = next((k[: -len("embeddings.cls_token")] for k in target_keys if k.endswith("embeddings.cls_token")), "")
    old = {
        "q_proj": "attention.query",
        "k_proj": "attention.key",
        "v_proj": "attention.value",
        "o_proj": "output.dense",
    }
    out = {}
    for k, v in state.items():
        name = prefix + k
        if name not in target_keys:
            m = re.match(r"(.*attention\.)(q_proj|k_proj|v_proj|o_proj)(\..*)", k)
            if m:
                name = prefix + m.group(1) + old[m.group(2)] + m.group(3)
        out[name] = v
    return out


def convert(
    state: dict[str, torch.Tensor], hp: dict | None, path: Path
) -> tuple[ModelConfig, EncoderConfig, dict[str, torch.Tensor], dict[str, torch.Tensor], ImportReport]:
    """(model config, encoder config, model state, encoder state in 5.x transformers names, report).

    Works on tensors of any device, `meta` included (shape checks without data)."""
    report = ImportReport()
    _check_reference_config(hp, path, report)
    enc_state = {k[len(ENCODER) :]: v for k, v in state.items() if k.startswith(ENCODER)}
    if not enc_state:
        raise OfficialCheckpointError(f"{path}: no image encoder tensors ({ENCODER}*): not an end-to-end checkpoint")
    variant, dino = _split_dinov2(enc_state, path)
    report.explained[ENCODER + "*"] = f"DINOv2 ViT ({variant}) → transformers Dinov2Model, qkv split into q, k, v"
    report.explained[ENCODER + "mask_token"] = "loaded; used only by masked-image pre-training, never at inference"
    for name, want in (("mean", IMAGENET_MEAN), ("std", IMAGENET_STD)):
        t = state.get(name)
        if t is None:
            raise OfficialCheckpointError(f"{path}: missing '{name}' (image normalisation)")
        if t.device.type != "meta" and not torch.allclose(t.flatten().float(), torch.tensor(want), atol=1e-6):
            raise OfficialCheckpointError(f"{path}: image {name} {t.flatten().tolist()} is not ImageNet's {list(want)}")
        report.explained[name] = f"ImageNet {name} — applied by the encoder's preprocessing"
    stray = [k for k in state if k.startswith(STRAY)]
    if stray:
        report.explained[STRAY + "*"] = f"{len(stray)} tensors dropped: a layer the reference registers but never runs"
    head = {k: v for k, v in state.items() if not k.startswith((ENCODER, STRAY)) and k not in ("mean", "std")}
    try:
        width = head["compress_goal_enc.weight"].shape[0]
        depth = len({k.split(".")[3] for k in head if k.startswith("predictor.sa_decoder.layers.")})
        ff_dim = head["predictor.sa_decoder.layers.0.linear1.weight"].shape[0]
        mlp = sorted(int(k.split(".")[1]) for k in head if re.match(r"predictor_mlp\.\d+\.weight$", k))
        mlp_dims = tuple(head[f"predictor_mlp.{i}.weight"].shape[0] for i in mlp)
        num_freqs = head["cord_embedding.freq_bands"].numel()
    except KeyError as e:
        raise OfficialCheckpointError(f"{path}: missing {e.args[0]}: not a CityWalker checkpoint") from None
    heads = int(_get(hp, "model.decoder.num_heads", 8))
    model_cfg = ModelConfig(
        width=width, depth=depth, heads=heads, ff_dim=ff_dim, num_freqs=num_freqs, mlp_dims=mlp_dims
    )
    dim = dino["embeddings.cls_token"].shape[-1]
    if dim != width:
        raise OfficialCheckpointError(f"{path}: encoder width {dim} ≠ transformer width {width} (unsupported layout)")
    with torch.device("meta"):
        ours = CityWalkerModel(model_cfg, encoder_dim=dim).state_dict()
    missing, extra = sorted(set(ours) - set(head)), sorted(set(head) - set(ours))
    if missing or extra:
        raise OfficialCheckpointError(
            f"{path}: network tensors do not match: missing {missing[:5]}, unexpected {extra[:5]}"
        )
    for k, v in head.items():
        if tuple(v.shape) != tuple(ours[k].shape):
            raise OfficialCheckpointError(f"{path}: {k} has shape {tuple(v.shape)}, expected {tuple(ours[k].shape)}")
    if head["cord_embedding.freq_bands"].device.type != "meta":
        if not torch.allclose(head["cord_embedding.freq_bands"].float(), 2.0 ** torch.arange(num_freqs)):
            raise OfficialCheckpointError(f"{path}: cord_embedding.freq_bands are not 2^0 … 2^{num_freqs - 1}")
        pe = head["predictor.positional_encoding.pos_enc"].float()
        if not torch.allclose(pe, sinusoidal_positions(pe.shape[1], width), atol=1e-5):
            report.notes.append(
                "predictor.positional_encoding.pos_enc differs from the sinusoidal formula; kept as stored"
            )
    crop = _get(hp, "model.obs_encoder.crop", [350, 630])
    resize = _get(hp, "model.obs_encoder.resize", crop)
    if not _get(hp, "model.do_resize", True):
        crop = resize = None
    options: dict[str, Any] = {
        "crop": list(crop) if crop else None,
        "resize": list(resize) if resize and list(resize) != list(crop or []) else None,
        "pos_embed": "hub",
    }
    report.model_tensors, report.encoder_tensors = len(head), len(dino)
    report.model = model_cfg
    report.encoder = EncoderConfig(name=f"dinov2-{variant}", options=options)
    return model_cfg, report.encoder, head, dino, report


def reference_spec(hp: dict[str, Any] | None) -> PolicySpec:
    """What the reference's models read and predict: 1 Hz labels (its poses subsampled to 1 Hz), its context size
    and trajectory length, and its target sampling (arrived 5–10 steps ahead, others up to 50); no record of the
    training data's step lengths."""
    context = int(_get(hp, "model.obs_encoder.context_size", 5))
    horizon = int(_get(hp, "model.decoder.len_traj_pred", 5))
    return PolicySpec.reference(context=context, horizon=horizon)


def import_official(path: str | Path, out: str | Path) -> ImportReport:
    """Read a reference checkpoint and write it as a policy checkpoint (`citywalker.load_policy` reads it)."""
    path = Path(path)
    state, hp = read_official(path)
    model_cfg, enc_cfg, head, dino, report = convert(state, hp, path)
    # the weights are named by their digest in the encoder's options (so its key covers them); the names of the
    # installed transformers come from an architecture-only build on the meta device
    enc_cfg.options["weights"] = "checkpoint:pending"
    with torch.device("meta"):
        names = set(enc_cfg.build().state_dict())
    enc_state = to_transformers_names(dino, names)
    if set(enc_state) != names:
        raise OfficialCheckpointError(
            f"{path}: the DINOv2 weights do not fit transformers' Dinov2Model: missing "
            f"{sorted(names - set(enc_state))[:5]}, unexpected {sorted(set(enc_state) - names)[:5]}"
        )
    enc_cfg.options["weights"] = "checkpoint:" + tensor_digest(enc_state)
    encoder = enc_cfg.build()
    encoder.load_state_dict(enc_state, strict=True)
    model = CityWalkerModel(model_cfg, encoder_dim=encoder.dim)
    model.load_state_dict(head, strict=True)
    save_policy(
        out,
        model,
        enc_cfg,
        spec=reference_spec(hp),
        encoder_module=encoder,
        embed_encoder_weights=True,
        training=hp,
        source=f"import:{path.name}",
    )
    return report
