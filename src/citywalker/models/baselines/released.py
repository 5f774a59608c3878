"""Import the released GNM, ViNT and NoMaD checkpoints (robodhruv/visualnav-transformer) as policy checkpoints.

Layouts recognised:
- the training loop's `torch.save({"epoch", "model": <the nn.Module, maybe in DataParallel>, "optimizer", …})`
  (`gnm_large.pth`, `vint.pth`): the module is read as inert data (`safe_pickle`), and its state dict taken from
  its tensor tables — what the reference's `load_model` gets from `checkpoint["model"](.module).state_dict()`;
- a plain state dict (`nomad.pth`).

The family comes from the tensor names (`obs_mobilenet.*` GNM, `decoder.sa_decoder.*` ViNT, `vision_encoder.*` +
`noise_pred_net.*` NoMaD); the config from the pickled module's attributes (context_size, len_trajectory_pred,
learn_angle, …) where there is one, from the tensor shapes otherwise, and from the reference's configs for what
neither says (NoMaD's 4 attention heads and 8 waypoints); `options` overrides any of it. The weights are then
loaded strictly into our network: a missing or unexpected tensor is an error naming it. The label rate is the
reference's 4 Hz unless given.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from citywalker.config import to_dict
from citywalker.models.baselines.families import REFERENCE_LABEL_RATE_HZ
from citywalker.models.baselines.safe_pickle import Inert, inert_state_dict, is_inert_module, load_inert
from citywalker.models.checkpoint import CheckpointError, save_family_policy


class ReleasedCheckpointError(CheckpointError):
    """A file that is not a usable GNM / ViNT / NoMaD checkpoint; the message names the file and why."""


@dataclass
class ReleasedImport:
    """What was read: the family, its options, the tensors and where they came from."""

    family: str
    options: dict[str, Any]
    tensors: int
    layout: str
    notes: list[str] = field(default_factory=list)


def _unwrap(model: Any) -> Inert:
    """The module inside DataParallel / DistributedDataParallel wrappers."""
    while is_inert_module(model) and "module" in model.__dict__["_modules"] and len(model.__dict__["_modules"]) == 1:
        model = model.__dict__["_modules"]["module"]
    return model


def _attention_heads(module: Inert) -> int | None:
    """`num_heads` of the first pickled MultiheadAttention under `module` (a state dict does not record it)."""
    if module.ref_name.endswith("MultiheadAttention") and isinstance(module.__dict__.get("num_heads"), int):
        return module.__dict__["num_heads"]
    for sub in (module.__dict__.get("_modules") or {}).values():
        if sub is not None and is_inert_module(sub) and (h := _attention_heads(sub)):
            return h
    return None


def read_released(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any], str]:
    """(state dict, the pickled module's plain attributes or {}, layout) of a released file, running none of it."""
    raw = load_inert(path)
    if isinstance(raw, dict) and "model" in raw:
        model = _unwrap(raw["model"])
        if not is_inert_module(model):
            raise ReleasedCheckpointError(
                f"{path}: its 'model' entry is not a pickled nn.Module ({type(model).__name__})"
            )
        attrs = {
            k: v for k, v in model.__dict__.items() if isinstance(v, bool | int | float | str) and not k.startswith("_")
        }
        heads = _attention_heads(model)
        if heads:
            attrs["mha_num_attention_heads"] = heads
        return inert_state_dict(model), attrs, f"pickled {model.ref_name}"
    if (
        isinstance(raw, dict)
        and raw
        and all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in raw.items())
    ):
        return dict(raw), {}, "state dict"
    if isinstance(raw, dict) and isinstance(raw.get("state_dict"), dict):
        raise ReleasedCheckpointError(f"{path}: a Lightning checkpoint, not a GNM / ViNT / NoMaD release")
    raise ReleasedCheckpointError(f"{path}: neither {{'model': nn.Module, …}} nor a state dict of tensors")


def family_of(state: dict[str, torch.Tensor]) -> str | None:
    """`gnm`, `vint` or `nomad` from the tensor names; None for anything else."""
    if any(k.startswith("obs_mobilenet.") for k in state):
        return "gnm"
    if any(k.startswith("vision_encoder.") for k in state) and any(k.startswith("noise_pred_net.") for k in state):
        return "nomad"
    if any(k.startswith("decoder.sa_decoder.") for k in state):
        return "vint"
    return None


def _count(state: dict[str, torch.Tensor], pattern: str) -> int:
    return len({m.group(1) for k in state if (m := re.match(pattern, k))})


def infer_options(family: str, state: dict[str, torch.Tensor], attrs: dict[str, Any], path) -> dict[str, Any]:
    """The family's config options from the pickled attributes and the tensor shapes (module docstring)."""
    try:
        if family == "gnm":
            opts = {"context_size": state["obs_mobilenet.0.0.weight"].shape[1] // 3 - 1,
                    "obs_encoding_size": state["compress_observation.0.weight"].shape[0],
                    "goal_encoding_size": state["compress_goal.2.weight"].shape[0]}  # fmt: skip
        elif family == "vint":
            width = state["decoder.positional_encoding.pos_enc"].shape[-1]
            opts = {"context_size": state["decoder.positional_encoding.pos_enc"].shape[1] - 2,
                    "obs_encoding_size": width,
                    "late_fusion": state["goal_encoder._conv_stem.weight"].shape[1] == 3,
                    "mha_num_attention_layers": _count(state, r"decoder\.sa_decoder\.layers\.(\d+)\."),
                    "mha_ff_dim_factor": state["decoder.sa_layer.linear1.weight"].shape[0] // width}  # fmt: skip
        else:
            width = state["vision_encoder.positional_encoding.pos_enc"].shape[-1]
            levels = _count(state, r"noise_pred_net\.down_modules\.(\d+)\.")
            down = [state[f"noise_pred_net.down_modules.{i}.0.blocks.0.block.0.weight"].shape[0] for i in range(levels)]
            cond_out = state["noise_pred_net.down_modules.0.0.cond_encoder.1.weight"].shape[0]
            opts = {"context_size": state["vision_encoder.positional_encoding.pos_enc"].shape[1] - 2,
                    "encoding_size": width,
                    "mha_num_attention_layers": _count(state, r"vision_encoder\.sa_encoder\.layers\.(\d+)\."),
                    "mha_ff_dim_factor": state["vision_encoder.sa_layer.linear1.weight"].shape[0] // width,
                    "down_dims": down, "cond_predict_scale": cond_out == 2 * down[0]}  # fmt: skip
    except KeyError as e:
        raise ReleasedCheckpointError(f"{path}: missing {e.args[0]}: not a complete {family} checkpoint") from None
    if "mha_num_attention_heads" in attrs and family != "gnm":
        opts["mha_num_attention_heads"] = attrs["mha_num_attention_heads"]
    if family in ("gnm", "vint"):
        for ours, theirs in (
            ("context_size", "context_size"),
            ("len_traj_pred", "len_trajectory_pred"),
            ("learn_angle", "learn_angle"),
        ):
            if theirs in attrs:
                opts[ours] = attrs[theirs]
        if "len_traj_pred" not in opts:
            out = state["action_predictor.0.weight"].shape[0]
            opts["learn_angle"] = opts.get("learn_angle", True)
            opts["len_traj_pred"] = out // (4 if opts["learn_angle"] else 2)
    return opts


def import_released(
    path: str | Path,
    out: str | Path,
    options: dict[str, Any] | None = None,
    label_rate_hz: float = REFERENCE_LABEL_RATE_HZ,
) -> ReleasedImport:
    """Read a released GNM / ViNT / NoMaD file (no pickled code runs) and write it as a policy checkpoint that
    `citywalker.load_policy` reads. Nothing is written when anything is refused."""
    from citywalker.models.families import goal_image_family

    path = Path(path)
    state, attrs, layout = read_released(path)
    family = family_of(state)
    if family is None:
        raise ReleasedCheckpointError(f"{path}: no GNM, ViNT or NoMaD tensors (first names: {list(state)[:3]})")
    opts = {**infer_options(family, state, attrs, path), **(options or {})}
    try:
        fam = goal_image_family(family, opts)
    except (ValueError, TypeError) as e:
        raise ReleasedCheckpointError(f"{path}: {family} with {opts}: {e}") from None
    network = fam.build_network()
    ours = network.state_dict()
    missing, extra = sorted(set(ours) - set(state)), sorted(set(state) - set(ours))
    if missing or extra:
        raise ReleasedCheckpointError(
            f"{path}: {family} tensors do not match: missing {missing[:5]}, unexpected {extra[:5]}"
        )
    bad = [k for k in ours if tuple(ours[k].shape) != tuple(state[k].shape)]
    if bad:
        k = bad[0]
        raise ReleasedCheckpointError(
            f"{path}: {k} has shape {tuple(state[k].shape)}, {family} with {opts} needs {tuple(ours[k].shape)}"
        )
    network.load_state_dict({k: v.clone() for k, v in state.items()}, strict=True)
    options_out = to_dict(fam.cfg)
    save_family_policy(out, family, network, options_out, spec=fam.spec(label_rate_hz), source=f"import:{path.name}")
    notes = (
        []
        if attrs or family != "nomad"
        else ["attention heads and waypoint count are not in a state dict: the reference's nomad.yaml (4, 8) were used"]
    )
    return ReleasedImport(family, options_out, len(state), layout, notes)
