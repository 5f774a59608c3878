"""The typed training configuration: one YAML file (configs/*.yaml) → `TrainConfig`, saved with every run.

Unknown keys and wrong types are refused with the file and key named (`citywalker.config`); the resolved config
is written to `<output_dir>/config.yaml` and stored inside every checkpoint, and reads back with
`load_train_config` (YAML safe loader, no code).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from citywalker.config import ConfigError, load_config
from citywalker.dataset.goal_samples import GoalSampleConfig
from citywalker.models.checkpoint import EncoderConfig
from citywalker.models.citywalker import ModelConfig
from citywalker.training.data import DataConfig, SyntheticConfig
from citywalker.training.losses import LossConfig
from citywalker.training.module import OptimConfig


@dataclass
class TrainerConfig:
    """How Lightning runs the training.

    Attributes:
        max_epochs: epochs over the training samples (paper: 10).
        accelerator: `cpu` (the default: one CPU process), `gpu`, or `auto`.
        devices: processes per node; more than 1 runs DDP (gloo on CPUs, NCCL on GPUs).
        num_nodes: machines for multi-node DDP.
        precision: `32`, `bf16-mixed`, `16-mixed`, or `auto` (bf16-mixed on GPUs that support it, else 32).
        seed: seeds weights, data order and dropout; the same seed gives the same run.
        logger: `tensorboard` (default), `wandb` (needs the `wandb` extra), or `none`.
        wandb_project: W&B project name when `logger: wandb`.
        log_every_n_steps: logging interval in optimiser steps.
        val_every_n_epochs: run validation every this many epochs (when a validation split exists).
        gradient_clip: clip the gradient norm to this value (0 = off).
    """

    max_epochs: int = 10
    accelerator: Literal["cpu", "gpu", "auto"] = "cpu"
    devices: int = 1
    num_nodes: int = 1
    precision: Literal["32", "bf16-mixed", "16-mixed", "auto"] = "auto"
    seed: int = 0
    logger: Literal["tensorboard", "wandb", "none"] = "tensorboard"
    wandb_project: str = "citywalker"
    log_every_n_steps: int = 50
    val_every_n_epochs: int = 1
    gradient_clip: float = 0.0

    def validate(self) -> None:
        if self.max_epochs < 1 or self.devices < 1 or self.num_nodes < 1:
            raise ConfigError("max_epochs, devices and num_nodes must be ≥ 1")
        if self.log_every_n_steps < 1 or self.val_every_n_epochs < 1 or self.gradient_clip < 0:
            raise ConfigError("log_every_n_steps and val_every_n_epochs must be ≥ 1, gradient_clip ≥ 0")


@dataclass
class TrainConfig:
    """A whole training run (`citywalker train CONFIG`); fine-tuning uses the same file layout.

    Attributes:
        output_dir: run folder: config.yaml, checkpoints/, logs/.
        model: the network's size (fine-tuning takes it from the starting checkpoint).
        encoder: the frozen image encoder whose cached features the run reads.
        data: the datasets, splits, sampling and batching (`citywalker.training.data.DataConfig`; its
            `features` follows the encoder).
        synthetic: train on the synthetic task instead of datasets (then `data.datasets` must be empty).
        loss: loss weights.
        optim: optimiser and schedule.
        trainer: devices, precision, epochs, logging.
        family: the policy family (`citywalker.models.families.POLICY_FAMILIES`): `citywalker`, or a goal-image
            baseline `gnm`, `vint`, `nomad`, which read raw images (`data.inputs`: `features` = the `pixels` image
            cache of the family's size, `frames` = decoded live) and take neither `model`, `encoder` nor `loss`.
        network: a baseline family's config options (e.g. `{context_size: 3, image_size: [96, 96]}`).
        goal_samples: a baseline's goal draws (`citywalker.dataset.goal_samples.GoalSampleConfig`).
    """

    output_dir: str = "runs/citywalker"
    model: ModelConfig = field(default_factory=ModelConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    data: DataConfig = field(default_factory=DataConfig)
    synthetic: SyntheticConfig | None = None
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    family: str = "citywalker"
    network: dict[str, Any] = field(default_factory=dict)
    goal_samples: GoalSampleConfig = field(default_factory=GoalSampleConfig)

    def validate(self) -> None:
        if self.family == "citywalker" and (self.network or self.goal_samples != GoalSampleConfig()):
            raise ConfigError(
                "network and goal_samples configure GNM / ViNT / NoMaD runs; CityWalker's size is `model`"
            )
        if self.family != "citywalker" and self.synthetic is not None:
            raise ConfigError(f"the synthetic task has no images; a {self.family} run needs data.datasets")
        if self.synthetic is not None and self.data.datasets:
            raise ConfigError("give either data.datasets or synthetic, not both")
        if self.synthetic is None and not self.data.datasets:
            raise ConfigError("data.datasets is empty: name the dataset folders to train on (or use synthetic)")
        if (
            self.family == "citywalker"
            and self.data.inputs == "frames"
            and self.loss.feature
            and not self.data.future_frames
        ):
            raise ConfigError("data.inputs 'frames' with the feature loss needs data.future_frames: true")


STOP_HEAD_KEYS = ("stop_head", "stop_input")
"""the `model` keys a fine-tuning file may set: the stop head is the one part of a CityWalker policy it may add"""


def load_train_config(path: str | Path | None, overrides: list[str] | None = None) -> TrainConfig:
    """Read a training config (YAML, safe loader) with `a.b=value` overrides; defaults when `path` is None."""
    return load_config(TrainConfig, path, overrides)


def finetune_config(path: str | Path, checkpoint: str | Path, overrides: list[str] | None = None) -> TrainConfig:
    """A fine-tuning config: the file's data / loss / optim / trainer sections with the starting checkpoint's
    model and encoder, or its family and network (a fine-tuning file must not set those: the weights fix them —
    except the stop head (`STOP_HEAD_KEYS`), which the fine-tuning of a CityWalker policy may add)."""
    import yaml

    from citywalker.config import ConfigError, apply_overrides, from_dict, to_dict
    from citywalker.models.checkpoint import read_checkpoint

    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{path}: cannot read: {e}") from e
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    taken = ("model", "encoder", "family", "network")
    head_overrides = [f"model.{k}" for k in STOP_HEAD_KEYS]
    added = raw.get("model") if isinstance(raw.get("model"), dict) else {}
    fixed = [k for k in taken if k in raw and k != "model"] + [f"model.{k}" for k in added if k not in STOP_HEAD_KEYS]
    if "model" in raw and not isinstance(raw["model"], dict):
        fixed.append("model")
    fixed += [
        o.split("=")[0]
        for o in overrides or []
        if o.split(".")[0].split("=")[0] in taken and o.split("=")[0] not in head_overrides
    ]
    if fixed:
        raise ConfigError(f"{path}: fine-tuning takes model, encoder and family from {checkpoint}; remove {fixed}")
    policy = read_checkpoint(checkpoint).config
    if policy.family == "citywalker":
        model = {**to_dict(policy.model), **{k: v for k, v in added.items() if k in STOP_HEAD_KEYS}}
        raw = dict(raw, model=model, encoder=to_dict(policy.encoder))
    else:
        if set(added) & set(STOP_HEAD_KEYS) or any(o.split("=")[0] in head_overrides for o in overrides or []):
            raise ConfigError(f"{path}: the stop head is a CityWalker option; {checkpoint} is a {policy.family} policy")
        raw = dict(raw, family=policy.family, network=dict(policy.network))
    return from_dict(TrainConfig, apply_overrides(raw, overrides or []), source=str(path))
