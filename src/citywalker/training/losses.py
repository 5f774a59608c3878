"""The paper's training losses (REFERENCE.md §3), each with its own weight; a weight of 0 switches a term off.

total = w_l1 · L1(waypoints) + w_orient · (1 − mean cos(pred_k, true_k)) + w_arrival · BCE(arrival)
        + w_feature · MSE(hallucinated features, future-frame features) + w_stop · BCE(stop)

The stop term (a model with a stop head, batches with `stop` labels: `SampleConfig.stop_labels`) weighs its rare
positives by `stop_pos_weight`; batches without labels (stored evaluation sets) leave it out.

Waypoints are in step units, agent frame; the cosine is taken between each predicted and true waypoint vector
(from the current position), averaged over the batch and the 5 steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from citywalker.models.citywalker import ModelOutput


@dataclass
class LossConfig:
    """Loss weights (paper: 1.0, 5.0, 1.0, 0.1). Set a weight to 0 to leave that term out (ablations).

    Attributes:
        waypoint: weight of the L1 loss on the 5 waypoints.
        orientation: weight of 1 − mean cosine between predicted and true waypoint vectors.
        arrival: weight of the binary cross-entropy on the arrival logit.
        feature: weight of the MSE between hallucinated and true future-frame features.
        stop: weight of the binary cross-entropy on the stop logit (0 = off; needs `model.stop_head`).
        stop_pos_weight: weight of a positive (must stand) sample in that term: standing at red is rare.
    """

    waypoint: float = 1.0
    orientation: float = 5.0
    arrival: float = 1.0
    feature: float = 0.1
    stop: float = 0.0
    stop_pos_weight: float = 1.0

    def validate(self) -> None:
        w = (self.waypoint, self.orientation, self.arrival, self.feature, self.stop)
        if min(w) < 0 or max(w) == 0:
            raise ValueError(f"loss weights must be ≥ 0 and not all 0, got {w}")
        if not self.stop_pos_weight > 0:
            raise ValueError(f"stop_pos_weight must be > 0, got {self.stop_pos_weight}")


def orientation_loss(pred: torch.Tensor, true: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """1 − mean cosine between predicted and true waypoint vectors, (B, 5, 2) each."""
    dot = (pred * true).sum(-1)
    cos = dot / (pred.norm(dim=-1) * true.norm(dim=-1) + eps)
    return 1.0 - cos.mean()


def policy_losses(out: ModelOutput, batch: dict[str, torch.Tensor], cfg: LossConfig) -> dict[str, torch.Tensor]:
    """Each enabled term (unweighted) and `total` (weighted sum). Batch keys: `waypoints` (B, 5, 2),
    `arrival` (B,), `future_features` (B, 5, D) — the last only needed when the feature term is on."""
    wp = batch["waypoints"].to(out.waypoints.dtype)
    terms: dict[str, torch.Tensor] = {}
    total = out.waypoints.new_zeros(())
    if cfg.waypoint:
        terms["waypoint"] = F.l1_loss(out.waypoints, wp)
        total = total + cfg.waypoint * terms["waypoint"]
    if cfg.orientation:
        terms["orientation"] = orientation_loss(out.waypoints.float(), wp.float())
        total = total + cfg.orientation * terms["orientation"]
    if cfg.arrival:
        logits = out.arrival_logits.reshape(-1).float()
        terms["arrival"] = F.binary_cross_entropy_with_logits(logits, batch["arrival"].reshape(-1).float())
        total = total + cfg.arrival * terms["arrival"]
    if cfg.feature:
        target = batch["future_features"].to(out.future_features.dtype)
        terms["feature"] = F.mse_loss(out.future_features.float(), target.float())
        total = total + cfg.feature * terms["feature"]
    if cfg.stop and out.stop_logits is not None and "stop" in batch:
        logits = out.stop_logits.reshape(-1).float()
        weight = torch.tensor(cfg.stop_pos_weight, device=logits.device)
        terms["stop"] = F.binary_cross_entropy_with_logits(logits, batch["stop"].reshape(-1).float(), pos_weight=weight)
        total = total + cfg.stop * terms["stop"]
    terms["total"] = total
    return terms
