"""The LightningModule: the CityWalker network, its losses, AdamW with a cosine schedule, and logging.

Batches are dicts (docs/architecture.md): `obs_features` (B, 5, D), `future_features` (B, 5, D), `coords`
(B, 6, 2), `waypoints` (B, 5, 2), `arrival` (B,). With a frozen encoder attached (`encoder=`), batches may carry
raw frames instead — `frames` / `future_frames` (B, 5, 3, H, W) RGB in [0, 1] — encoded on the fly (the
reference's way; slow, kept for comparison and for data without a feature cache).

Every checkpoint carries the policy entry of `citywalker.models.checkpoint` (model and encoder config, encoder
key, the full training config, git revision), so `citywalker.load_policy` reads training checkpoints directly.
Dropout is reseeded from (seed, step, rank) before each step and the data order is a function of (seed, epoch)
(`citywalker.training.sampling`), so a run resumed from an epoch-end checkpoint continues exactly as an
uninterrupted one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import lightning as L
import torch

from citywalker.config import ConfigError
from citywalker.models.checkpoint import META_KEY, EncoderConfig, PolicyConfig, policy_meta
from citywalker.models.citywalker import CityWalkerModel, ModelConfig
from citywalker.models.encoders.base import FrameEncoder
from citywalker.spec import PolicySpec
from citywalker.training.losses import LossConfig, policy_losses
from citywalker.training.sampling import mix_seed


@dataclass
class OptimConfig:
    """AdamW and its schedule (paper: lr 2e-4, fine-tuning 5e-5, weight decay 0.01, cosine).

    Attributes:
        lr: peak learning rate.
        weight_decay: AdamW weight decay.
        schedule: `cosine` decays the rate to 0 over all training steps (per step); `constant` keeps it.
        warmup_steps: linear warm-up steps from 0 before the schedule (0 = none, the paper's choice).
    """

    lr: float = 2e-4
    weight_decay: float = 0.01
    schedule: Literal["cosine", "constant"] = "cosine"
    warmup_steps: int = 0

    def validate(self) -> None:
        if self.lr <= 0 or self.weight_decay < 0 or self.warmup_steps < 0:
            raise ValueError(f"need lr > 0, weight_decay ≥ 0, warmup_steps ≥ 0; got {self}")


def lr_schedule(module: L.LightningModule, params, cfg: OptimConfig) -> dict[str, Any]:
    """AdamW over `params` (decay on every parameter, as the reference: AdamW's default 0.01 on all weights) with
    `cfg`'s warm-up and schedule, stepped per optimiser step: Lightning's `configure_optimizers` answer."""
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=cfg.weight_decay)
    total = max(1, total_steps(module.trainer))
    warm = cfg.warmup_steps

    def factor(step: int) -> float:
        if step < warm:
            return (step + 1) / warm
        if cfg.schedule == "constant":
            return 1.0
        progress = min(1.0, (step - warm) / max(1, total - warm))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    sched = torch.optim.lr_scheduler.LambdaLR(opt, factor)
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


def total_steps(t: L.Trainer) -> int:
    """Optimiser steps of the whole run, for the schedule. Counted from the datamodule's loader length, not
    with `trainer.estimated_stepping_batches`, which would start iterating the training loader before a
    resumed run has restored the loader's state (and so change the resumed epoch's order)."""
    dm = getattr(t, "datamodule", None)
    if dm is None or t.max_epochs is None or t.max_epochs < 0 or t.accumulate_grad_batches != 1:
        return int(t.estimated_stepping_batches)
    per_epoch = len(dm.train_dataloader())
    if isinstance(t.limit_train_batches, int):
        per_epoch = min(per_epoch, t.limit_train_batches)
    elif t.limit_train_batches is not None:
        per_epoch = int(per_epoch * t.limit_train_batches)
    steps = per_epoch * t.max_epochs
    return min(steps, t.max_steps) if t.max_steps and t.max_steps > 0 else steps


class PolicyLightning(L.LightningModule):
    """What every policy family's LightningModule shares: `model` trained by AdamW with `optim_cfg`'s schedule,
    dropout reseeded from (seed, step, rank) before each step (so a resumed run draws the same masks), and
    `_step(batch, stage)` → its loss terms, `total` the one optimised."""

    def _step(self, batch: dict[str, torch.Tensor], stage: str) -> dict[str, torch.Tensor]:
        raise NotImplementedError

    def _log_terms(self, terms: dict[str, torch.Tensor], stage: str, batch_size: int) -> None:
        """Each loss term as `<stage>/<name>`: per step and per epoch in training, per epoch (synced) otherwise."""
        on_step = stage == "train"
        for k, v in terms.items():
            self.log(
                f"{stage}/{k}",
                v,
                on_step=on_step,
                on_epoch=True,
                prog_bar=k == "total",
                batch_size=batch_size,
                sync_dist=not on_step,
            )

    def on_train_batch_start(self, batch: Any, batch_idx: int) -> None:
        torch.manual_seed(mix_seed(self.seed, 3, self.global_step, self.global_rank))

    def training_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> torch.Tensor:
        return self._step(batch, "train")["total"]

    def validation_step(self, batch: dict[str, torch.Tensor], batch_idx: int) -> None:
        self._step(batch, "val")

    def configure_optimizers(self):
        return lr_schedule(self, self.model.parameters(), self.optim_cfg)


class CityWalkerLightning(PolicyLightning):
    """Trains `CityWalkerModel`; see the module docstring for the batch contract."""

    def __init__(
        self,
        model_cfg: ModelConfig,
        encoder_cfg: EncoderConfig,
        encoder_dim: int,
        encoder_key: str,
        spec: PolicySpec,
        loss: LossConfig | None = None,
        optim: OptimConfig | None = None,
        seed: int = 0,
        training_config: dict[str, Any] | None = None,
        encoder: FrameEncoder | None = None,
    ):
        super().__init__()
        self.model = CityWalkerModel(model_cfg, encoder_dim, spec.context, spec.horizon)
        self.encoder_cfg = encoder_cfg
        self.encoder_key = encoder_key
        self.spec = spec
        self.loss_cfg = loss or LossConfig()
        if self.loss_cfg.stop and not model_cfg.stop_head:
            raise ConfigError("loss.stop > 0 trains a stop head: set model.stop_head (fine-tuning may add it)")
        self.optim_cfg = optim or OptimConfig()
        self.seed = seed
        self.training_config = training_config
        # a frozen encoder is not part of the trained state: keep it out of state_dict and the optimiser
        self._encoder = [encoder] if encoder is not None else []

    @property
    def encoder(self) -> FrameEncoder | None:
        return self._encoder[0] if self._encoder else None

    def _features(self, batch: dict[str, torch.Tensor], key: str) -> torch.Tensor:
        if f"{key}_features" in batch:
            return batch[f"{key}_features"].float()
        frames_key = "frames" if key == "obs" else f"{key}_frames"
        frames = batch.get(frames_key)
        if frames is None or self.encoder is None:
            raise KeyError(f"batch has neither {key}_features nor ({frames_key} with an encoder attached)")
        enc = self.encoder.to(frames.device)
        b, t = frames.shape[:2]
        return enc(frames.reshape(b * t, *frames.shape[2:])).reshape(b, t, -1)

    def _step(self, batch: dict[str, torch.Tensor], stage: str) -> dict[str, torch.Tensor]:
        obs = self._features(batch, "obs")
        out = self.model(obs, batch["coords"].float())
        targets = dict(batch)
        if self.loss_cfg.feature:
            targets["future_features"] = self._features(batch, "future")
        terms = policy_losses(out, targets, self.loss_cfg)
        bsz = obs.shape[0]
        self._log_terms(terms, stage, bsz)
        if stage != "train":
            hit = ((out.arrival_logits.reshape(-1) > 0).float() == batch["arrival"].reshape(-1).float()).float()
            self.log(f"{stage}/arrival_accuracy", hit.mean(), on_epoch=True, batch_size=bsz, sync_dist=True)
            err = (out.waypoints - batch["waypoints"].float()).norm(dim=-1).mean()
            self.log(f"{stage}/l2", err, on_epoch=True, batch_size=bsz, sync_dist=True)
        return terms

    def policy_config(self) -> PolicyConfig:
        from citywalker.config import git_revision

        return PolicyConfig(
            spec=self.spec,
            model=self.model.cfg,
            encoder=self.encoder_cfg,
            encoder_dim=self.model.encoder_dim,
            encoder_key=self.encoder_key,
            training=self.training_config,
            source="train",
            git_revision=git_revision(),
        )

    def _embeds_encoder(self) -> bool:
        """Encoders whose weights only a checkpoint holds (e.g. imported DINOv2) travel in every checkpoint."""
        return str(self.encoder_cfg.options.get("weights", "")).startswith("checkpoint:")

    def on_save_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        checkpoint[META_KEY] = policy_meta(self.policy_config())
        if self._embeds_encoder():
            if self.encoder is None:
                raise RuntimeError(f"encoder {self.encoder_cfg.options['weights']} must be attached to be saved")
            checkpoint["state_dict"].update({f"encoder.{k}": v for k, v in self.encoder.state_dict().items()})

    def on_load_checkpoint(self, checkpoint: dict[str, Any]) -> None:
        sd = checkpoint.get("state_dict", {})
        for k in [k for k in sd if k.startswith("encoder.")]:  # the frozen encoder is not trained state
            del sd[k]
