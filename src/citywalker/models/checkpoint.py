"""Policy checkpoints: one file holds the network weights, how to rebuild the encoder, and the full config.

Layout (a plain `torch.save` dict, readable with `torch.load(weights_only=True)`, so loading runs no code):

    {"citywalker": {"format": "citywalker-policy", "version": 2, "policy": <PolicyConfig as plain data>},
     "state_dict": {"model.<name>": tensor, ..., ["encoder.<name>": tensor, ...]}}

Version 2 adds the policy's `spec` (`citywalker.spec.PolicySpec`: label rate, context, horizon, target range,
step statistics, image preprocessing), the one place the runtime, evaluation and export read them from. A version
1 file is refused with the command that migrates it (`citywalker migrate-checkpoint`).

Lightning checkpoints written by `citywalker train` have the same two entries (plus Lightning's own optimiser and
loop state), so `load_policy` reads both. Encoder weights are stored only when the encoder cannot be rebuilt from
its name and options alone (e.g. DINOv2 imported from an official checkpoint); pretrained encoders that load from
their package are rebuilt by name. The encoder's `key` is stored too: loading refuses an encoder whose key differs
from the one whose features trained the model (other weights or preprocessing would silently change its inputs).

Example — a tiny random checkpoint for tests (runs in well under a second):

    >>> from citywalker.models import CityWalkerModel, EncoderConfig, ModelConfig, save_policy
    >>> from citywalker.spec import PolicySpec
    >>> import citywalker, torch
    >>> enc_cfg = EncoderConfig(name="tiny", options={"dim": 32})
    >>> model = CityWalkerModel(ModelConfig(width=32, depth=1, heads=2, ff_dim=64), encoder_dim=32)
    >>> save_policy("/tmp/tiny.ckpt", model, enc_cfg, spec=PolicySpec.reference())  # doctest: +SKIP
    >>> policy = citywalker.load_policy("/tmp/tiny.ckpt")                              # doctest: +SKIP
    >>> wp, logits = policy.predict(torch.rand(1, 5, 3, 64, 64), torch.zeros(1, 6, 2))  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import hashlib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from citywalker.atomic import atomic_path
from citywalker.config import ConfigError, from_dict, git_revision, to_dict
from citywalker.errors import CitywalkerError
from citywalker.models.citywalker import CityWalkerModel, ModelConfig
from citywalker.spec import PolicySpec

FORMAT = "citywalker-policy"
VERSION = 2
META_KEY = "citywalker"


class CheckpointError(CitywalkerError, ValueError):
    """A file that cannot be used as a policy checkpoint; the message names the file and the problem."""


@dataclass
class EncoderConfig:
    """Which frozen image encoder makes the features: a registry name and its build options.

    Attributes:
        name: a name in `citywalker.models.encoders.ENCODERS` (e.g. `efficientnet-lite0`, `dinov2-base`, `tiny`).
        options: keyword arguments for `build_encoder(name, **options)`; plain YAML values only.
    """

    name: str = "efficientnet-lite0"
    options: dict[str, Any] = field(default_factory=dict)

    def build(self):
        """Build the encoder (frozen, eval mode)."""
        from citywalker.models.encoders import build_encoder

        return build_encoder(self.name, **self.options)


@dataclass
class PolicyConfig:
    """Everything needed to rebuild a policy, stored inside each checkpoint.

    Attributes:
        spec: what the inputs and outputs mean (label rate, context, horizon, targets, units): required.
        model: the CityWalker network's size.
        encoder: how to rebuild the image encoder (CityWalker: the frozen encoder of its features).
        encoder_dim: D, the encoder's feature size (the model's input width).
        encoder_key: `FrameEncoder.key` of the encoder whose features trained the model.
        family: the policy family (`citywalker.models.families.POLICY_FAMILIES`): `citywalker` (a file without
            the field is one), `gnm`, `vint`, `nomad`.
        network: the options of a family other than CityWalker (the fields of its config dataclass); those
            families encode raw images themselves, so `model`, `encoder`, `encoder_dim` and `encoder_key` keep
            their defaults.
        training: the full training config as plain data (None for untrained or imported weights).
        source: where the weights came from (`random`, `train`, `import:<file name>`).
        git_revision: the source revision that wrote the checkpoint, when known.
    """

    spec: PolicySpec
    model: ModelConfig = field(default_factory=ModelConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    encoder_dim: int = 768
    encoder_key: str = ""
    training: dict[str, Any] | None = None
    source: str = "random"
    git_revision: str | None = None
    family: str = "citywalker"
    network: dict[str, Any] = field(default_factory=dict)


def load_weights_only(path: str | Path) -> Any:
    """`torch.load` with the weights-only unpickler (no pickled code runs), without its warning about pickle
    protocols other than torch's own: a refused or foreign file gets our message instead."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"Detected pickle protocol")
        return torch.load(path, map_location="cpu", weights_only=True)


def tensor_digest(state: dict[str, torch.Tensor]) -> str:
    """A 16-hex digest of a state dict's names, dtypes, shapes and values (order-independent)."""
    h = hashlib.sha1()
    for name in sorted(state):
        t = state[name].detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().data)
    return h.hexdigest()[:16]


def policy_meta(cfg: PolicyConfig) -> dict[str, Any]:
    """The plain-data `citywalker` entry of a checkpoint."""
    return {"format": FORMAT, "version": VERSION, "policy": to_dict(cfg)}


def save_policy(
    path: str | Path,
    model: CityWalkerModel,
    encoder: EncoderConfig,
    *,
    spec: PolicySpec,
    encoder_module: torch.nn.Module | None = None,
    embed_encoder_weights: bool = False,
    training: dict[str, Any] | None = None,
    source: str = "random",
) -> PolicyConfig:
    """Write `model` (+ how to rebuild its encoder) as a policy checkpoint, atomically; returns its PolicyConfig.

    `encoder_module` is the built encoder (built from `encoder` when omitted) — its `key` and `dim` are recorded,
    and its weights stored when `embed_encoder_weights`.
    """
    enc = encoder_module if encoder_module is not None else encoder.build()
    if enc.dim != model.encoder_dim:
        raise ValueError(f"encoder {encoder.name} gives {enc.dim}-d features but the model takes {model.encoder_dim}")
    if (spec.context, spec.horizon) != (model.context, model.horizon):
        raise ValueError(
            f"spec context/horizon {spec.context}/{spec.horizon} ≠ the model's {model.context}/{model.horizon}"
        )
    cfg = PolicyConfig(
        spec=with_image(spec, enc),
        model=model.cfg,
        encoder=encoder,
        encoder_dim=model.encoder_dim,
        encoder_key=enc.key,
        training=training,
        source=source,
        git_revision=git_revision(),
    )
    state = {f"model.{k}": v.detach().cpu() for k, v in model.state_dict().items()}
    if embed_encoder_weights:
        state.update({f"encoder.{k}": v.detach().cpu() for k, v in enc.state_dict().items()})
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save({META_KEY: policy_meta(cfg), "state_dict": state}, tmp)
    return cfg


def save_family_policy(
    path: str | Path,
    family: str,
    network: torch.nn.Module,
    options: dict[str, Any],
    *,
    spec: PolicySpec,
    training: dict[str, Any] | None = None,
    source: str = "random",
) -> PolicyConfig:
    """Write a network of a family other than CityWalker (`options`: its config as plain data) as a policy
    checkpoint, atomically; its tensors are stored under `model.` with the family's (the reference's) names."""
    cfg = PolicyConfig(
        spec=spec, family=family, network=dict(options), training=training, source=source, git_revision=git_revision()
    )
    state = {f"model.{k}": v.detach().cpu() for k, v in network.state_dict().items()}
    with atomic_path(Path(path)) as tmp:
        torch.save({META_KEY: policy_meta(cfg), "state_dict": state}, tmp)
    return cfg


@dataclass
class LoadedCheckpoint:
    """A checkpoint's policy config, model weights (names without `model.`) and encoder weights (or None)."""

    config: PolicyConfig
    model_state: dict[str, torch.Tensor]
    encoder_state: dict[str, torch.Tensor] | None


def read_checkpoint(path: str | Path) -> LoadedCheckpoint:
    """Read a policy checkpoint (ours or one written by `citywalker train`) without running any pickled code."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such file")
    try:
        raw = load_weights_only(path)
    except Exception as e:  # untrusted bytes: the weights-only unpickler raises many kinds; none ran code
        hint = ""
        if "DictNamespace" in str(e) or "__main__" in str(e):
            hint = " It looks like a reference CityWalker checkpoint: convert it with `citywalker import-checkpoint`."
        raise CheckpointError(f"{path}: not a citywalker policy checkpoint ({_first_line(e)}).{hint}") from None
    if not isinstance(raw, dict) or not isinstance(raw.get("state_dict"), dict):
        raise CheckpointError(f"{path}: not a checkpoint (no state_dict entry)")
    meta = raw.get(META_KEY)
    if meta is None:
        if any(str(k).startswith("model.obs_encoder.") for k in raw["state_dict"]):
            raise CheckpointError(
                f"{path}: a reference CityWalker checkpoint; convert it first: "
                f"citywalker import-checkpoint {path} --out OURS.ckpt"
            )
        raise CheckpointError(f"{path}: not a citywalker policy checkpoint (no '{META_KEY}' entry)")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(
            f"{path}: unknown checkpoint format {meta.get('format') if isinstance(meta, dict) else meta!r}"
        )
    if meta.get("version") == 1:
        raise CheckpointError(
            f"{path}: a version-1 checkpoint, which does not record its label rate, context, horizon and target "
            f"range; migrate it once: citywalker migrate-checkpoint {path} --out NEW.ckpt [--label-rate HZ]"
        )
    if meta.get("version") != VERSION:
        raise CheckpointError(f"{path}: checkpoint version {meta.get('version')!r}; this citywalker reads {VERSION}")
    try:
        cfg = from_dict(PolicyConfig, meta["policy"], source=str(path))
    except (ConfigError, KeyError, TypeError) as e:
        raise CheckpointError(f"{path}: bad policy config: {e}") from None
    model_state, encoder_state = {}, {}
    for k, v in raw["state_dict"].items():
        if k.startswith("model."):
            model_state[k[len("model.") :]] = v
        elif k.startswith("encoder."):
            encoder_state[k[len("encoder.") :]] = v
    if not model_state:
        raise CheckpointError(f"{path}: no model weights (no 'model.*' entries in state_dict)")
    return LoadedCheckpoint(cfg, model_state, encoder_state or None)


def migrate_checkpoint(path: str | Path, out: str | Path, label_rate_hz: float | None = None) -> PolicySpec:
    """Rewrite a version-1 checkpoint as version 2: the same weights, with the `PolicySpec` version 1 did not
    record. The label rate comes from its training config (`data.samples.label_rate_hz`) or `label_rate_hz`
    (needed when the config left it to the dataset); context and horizon are 5 (all version 1 could do), the
    target range is its training config's or the reference's; the training data's step lengths are unknown."""
    path = Path(path)
    try:
        raw = load_weights_only(path)
    except Exception as e:  # untrusted bytes; the weights-only unpickler ran no code
        raise CheckpointError(f"{path}: not a citywalker policy checkpoint ({_first_line(e)})") from None
    meta = raw.get(META_KEY) if isinstance(raw, dict) else None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or meta.get("version") != 1:
        raise CheckpointError(f"{path}: not a version-1 citywalker checkpoint; nothing to migrate")
    policy = dict(meta["policy"])
    samples = ((policy.get("training") or {}).get("data") or {}).get("samples") or {}
    rate = label_rate_hz or samples.get("label_rate_hz")
    if not rate:
        raise CheckpointError(
            f"{path}: its training config does not say the label rate (it was the dataset's); "
            "give it: citywalker migrate-checkpoint … --label-rate HZ"
        )
    ref = PolicySpec.reference(label_rate_hz=float(rate))
    spec = dataclasses.replace(
        ref,
        arrived_steps=tuple(samples.get("arrived_steps", ref.arrived_steps)),
        target_steps=tuple(samples.get("target_steps", ref.target_steps)),
    )
    policy["spec"] = to_dict(spec)
    from_dict(PolicyConfig, policy, source=str(path))  # the result must read back
    raw[META_KEY] = {"format": FORMAT, "version": VERSION, "policy": policy}
    with atomic_path(Path(out)) as tmp:
        torch.save(raw, tmp)
    return spec


def build_model(ckpt: LoadedCheckpoint, source: str = "") -> CityWalkerModel:
    """The network with the checkpoint's weights (strict: every tensor must match by name and shape)."""
    spec = ckpt.config.spec
    model = CityWalkerModel(ckpt.config.model, ckpt.config.encoder_dim, spec.context, spec.horizon)
    try:
        model.load_state_dict(ckpt.model_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{source}: weights do not fit the stored model config: {_first_line(e)}") from None
    return model


def with_image(spec: PolicySpec, encoder: Any) -> PolicySpec:
    """`spec` with the encoder's preprocessing and weights identity (`describe()`) as its `image` entry."""
    return dataclasses.replace(spec, image=to_dict(encoder.describe()))


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return text[0] if text else type(e).__name__


__all__ = [
    "CheckpointError",
    "EncoderConfig",
    "LoadedCheckpoint",
    "PolicyConfig",
    "build_model",
    "migrate_checkpoint",
    "policy_meta",
    "read_checkpoint",
    "save_family_policy",
    "save_policy",
    "tensor_digest",
    "with_image",
]
