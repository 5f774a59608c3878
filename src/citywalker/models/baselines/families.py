"""GNM, ViNT and NoMaD as policy families: each family's config, network, spec, inference and training loss.

A family turns its config (the reference's model keys) into the network with the reference's forward signature,
says what its inputs mean (`spec`: context = context_size + 1 frames, horizon = len_traj_pred, goal = image), runs
it on preprocessed images (`infer`: temporal distance and waypoints in the reference's robot frame) and computes
the reference's training loss (`loss`). `GoalImagePolicy` (`citywalker.models.baselines.policy`) wraps one for
users, evaluation and deployment in our frame and units.

Losses, as the reference trains them (labels in the robot frame, waypoint-spacing units = our step units):
- GNM, ViNT: α·10⁻²·MSE(distance) + (1 − α)·MSE(actions: x, y and, with `learn_angle`, cos, sin), the action
  term averaged over the samples whose goal is near enough for actions (`action_mask`), α = 0.5;
- NoMaD: α·MSE(distance) over the samples with the goal given + (1 − α)·MSE(predicted vs drawn DDPM noise on the
  normalised deltas) over those near enough for actions, goal given or not (a masked goal trains exploration),
  α = 10⁻⁴; the goal is masked with probability `goal_mask_prob` = 0.5. (The reference multiplies its already
  averaged distance loss by the mask; here the mask selects the samples, as intended.)
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from citywalker.models.baselines.gnm import GNM, GNMConfig
from citywalker.models.baselines.nomad import NoMaD, NoMaDConfig, noise_scheduler, normalize_deltas, sample_actions
from citywalker.models.baselines.vint import ViNT, ViNTConfig
from citywalker.spec import PolicySpec, StepStats

REFERENCE_LABEL_RATE_HZ = 4.0
"""the reference's datasets are sampled at 4 Hz (its `process_*` scripts; `robot.yaml` frame_rate 4)"""


@dataclass
class Inference:
    """distance (B,) label steps to the goal; waypoints (B, H, 2) robot frame (x forward, y left), step units."""

    distance: torch.Tensor
    waypoints: torch.Tensor


def _masked_mean(per_sample: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The reference's `action_reduce`: mean over the masked samples (the 10⁻² keeps an all-masked batch finite)."""
    return (per_sample * mask).mean() / (mask.mean() + 1e-2)


class GoalImageFamily:
    """Base of the three families; `cfg` is the family's config dataclass."""

    name = ""
    network_class: type[nn.Module]
    alpha = 0.5
    goal_mask_prob = 0.0

    def __init__(self, cfg):
        self.cfg = cfg

    @property
    def context(self) -> int:
        """Frames the network reads: context_size past ones and the current one."""
        return self.cfg.context_size + 1

    @property
    def horizon(self) -> int:
        return self.cfg.len_traj_pred

    @property
    def image_hw(self) -> tuple[int, int]:
        """(height, width) the frames are resized to (the config holds the reference's (width, height))."""
        return int(self.cfg.image_size[1]), int(self.cfg.image_size[0])

    @property
    def pixels_key(self) -> str:
        """The key of the `pixels` image cache of the family's size (what training and evaluation read)."""
        from citywalker.models.encoders.pixels import PixelsConfig, PixelsEncoder

        h, w = self.image_hw
        return PixelsEncoder(PixelsConfig(width=w, height=h)).key

    def build_network(self) -> nn.Module:
        return self.network_class(self.cfg)

    def spec(
        self,
        label_rate_hz: float = REFERENCE_LABEL_RATE_HZ,
        goal_steps: tuple[int, int] = (0, 20),
        arrived_steps: tuple[int, int] = (0, 3),
        step_stats: StepStats | None = None,
    ) -> PolicySpec:
        """What the inputs mean: `goal_steps` the goal distances of training (label steps), `arrived_steps` those
        counted as reached (the reference's `close_threshold` 3)."""
        from citywalker.models.encoders.preprocess import IMAGENET_MEAN, IMAGENET_STD

        image = {
            "size_hw": list(self.image_hw),
            "resize": "bilinear, antialiased",
            "mean": list(IMAGENET_MEAN),
            "std": list(IMAGENET_STD),
        }
        spec = PolicySpec(
            label_rate_hz,
            self.context,
            self.horizon,
            tuple(arrived_steps),
            tuple(goal_steps),
            "step",
            step_stats,
            image,
            "image",
        )
        spec.validate()
        return spec

    def infer(
        self, network: nn.Module, obs: torch.Tensor, goal: torch.Tensor, goal_mask=None, generator=None
    ) -> Inference:
        """obs (B, 3·context, h, w), goal (B, 3, h, w), preprocessed → `Inference`."""
        dist, action = network(obs, goal)
        return Inference(dist[:, 0], action[:, :, :2])

    def localize(
        self, network: nn.Module, obs: torch.Tensor, goals: torch.Tensor, close_threshold: float, generator=None
    ):
        """Topological-map localisation as the reference deploys it: one observation (1, 3·C, h, w) against K
        node images (K, 3, h, w) → (closest node, chosen node, distances (K,), the chosen node's waypoints (H, 2)
        robot frame). The closest node is the one predicted nearest; once it is within `close_threshold` label
        steps, the next one is chosen."""
        out = self.infer(network, obs.expand(len(goals), -1, -1, -1), goals, generator=generator)
        closest, chosen = choose_subgoal(out.distance, close_threshold)
        return closest, chosen, out.distance, out.waypoints[chosen]

    def loss(self, network: nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """The reference's loss on a batch (see the module docstring): `obs` (B, 3·context, h, w), `goal`
        (B, 3, h, w), `actions` (B, H, 2 or 4) robot frame, `distance` (B,), `action_mask` (B,) → named terms,
        `loss` the total."""
        dist, action = network(batch["obs"], batch["goal"])
        label = batch["actions"][..., : action.shape[-1]]
        dist_loss = F.mse_loss(dist[:, 0], batch["distance"])
        per_sample = F.mse_loss(action, label, reduction="none").flatten(1).mean(dim=1)
        action_loss = _masked_mean(per_sample, batch["action_mask"])
        return {
            "loss": self.alpha * 1e-2 * dist_loss + (1 - self.alpha) * action_loss,
            "dist_loss": dist_loss,
            "action_loss": action_loss,
        }


def choose_subgoal(distance: torch.Tensor, close_threshold: float) -> tuple[int, int]:
    """(closest, chosen) indices: the argmin of the predicted distances, and the next index once that one is
    within `close_threshold` (the last index stays)."""
    closest = int(torch.argmin(distance))
    chosen = min(closest + int(float(distance[closest]) < close_threshold), len(distance) - 1)
    return closest, chosen


class GNMFamily(GoalImageFamily):
    name, network_class = "gnm", GNM
    Config = GNMConfig


class ViNTFamily(GoalImageFamily):
    name, network_class = "vint", ViNT
    Config = ViNTConfig


class NoMaDFamily(GoalImageFamily):
    name, network_class = "nomad", NoMaD
    Config = NoMaDConfig
    alpha = 1e-4
    goal_mask_prob = 0.5

    def infer(
        self, network: nn.Module, obs: torch.Tensor, goal: torch.Tensor, goal_mask=None, generator=None
    ) -> Inference:
        """The goal given (mask 0) unless `goal_mask` (B,) says 1 (explore); one diffusion sample per row."""
        mask = torch.zeros(obs.shape[0], dtype=torch.long, device=obs.device) if goal_mask is None else goal_mask
        cond = network("vision_encoder", obs_img=obs, goal_img=goal, input_goal_mask=mask)
        dist = network("dist_pred_net", obsgoal_cond=cond)[:, 0]
        return Inference(dist, sample_actions(network, cond, generator))

    def localize(
        self, network: nn.Module, obs: torch.Tensor, goals: torch.Tensor, close_threshold: float, generator=None
    ):
        """As the base class, but the diffusion samples the chosen node's waypoints only (the reference's way)."""
        k = len(goals)
        mask = torch.zeros(k, dtype=torch.long, device=obs.device)
        cond = network("vision_encoder", obs_img=obs.expand(k, -1, -1, -1), goal_img=goals, input_goal_mask=mask)
        dist = network("dist_pred_net", obsgoal_cond=cond)[:, 0]
        closest, chosen = choose_subgoal(dist, close_threshold)
        return closest, chosen, dist, sample_actions(network, cond[chosen : chosen + 1], generator)[0]

    def loss(self, network: nn.Module, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        obs, goal = batch["obs"], batch["goal"]
        b = obs.shape[0]
        gen = batch.get("generator")
        goal_mask = (torch.rand(b, generator=gen, device=obs.device) < self.goal_mask_prob).long()
        cond = network("vision_encoder", obs_img=obs, goal_img=goal, input_goal_mask=goal_mask)
        keep_goal = 1.0 - goal_mask.float()
        dist = network("dist_pred_net", obsgoal_cond=cond)[:, 0]
        dist_loss = _masked_mean((dist - batch["distance"]) ** 2, keep_goal)
        sched = noise_scheduler(self.cfg)
        clean = normalize_deltas(batch["actions"][..., :2], self.cfg)
        noise = torch.randn(clean.shape, generator=gen, device=obs.device)
        steps = torch.randint(0, sched.config.num_train_timesteps, (b,), generator=gen, device=obs.device)
        noisy = sched.add_noise(clean, noise, steps)
        eps = network("noise_pred_net", sample=noisy, timestep=steps, global_cond=cond)
        per_sample = F.mse_loss(eps, noise, reduction="none").flatten(1).mean(dim=1)
        diffusion_loss = _masked_mean(per_sample, batch["action_mask"])  # masked goals train exploration
        total = self.alpha * dist_loss + (1 - self.alpha) * diffusion_loss
        return {"loss": total, "dist_loss": dist_loss, "diffusion_loss": diffusion_loss}
