"""GNM (Shah et al., "GNM: A General Navigation Model to Drive Any Robot", 2023), the reference's architecture.

Two MobileNetV2 encoders: one over the context frames stacked on channels (3·(context+1)), one over those frames
and the goal image (3·(context+2)); their compressed encodings are concatenated and an MLP predicts the temporal
distance to the goal and the actions. Module names are the reference's (`obs_mobilenet`, `compress_observation`,
`goal_mobilenet`, `compress_goal`, `linear_layers`, `dist_predictor`, `action_predictor`), so released weights
(`gnm_large.pth`) load unchanged.

`GNM(cfg)(obs_img, goal_img)`: obs_img (B, 3·(context+1), H, W), goal_img (B, 3, H, W), ImageNet-normalised,
85×64 (width × height) in the reference → dist (B, 1) label steps, action (B, len, 4): cumulative (x, y) in the
reference's robot frame (x forward, y left) and units (÷ the data's waypoint spacing), then unit (cos, sin).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from citywalker.models.baselines.common import DistanceActionNetwork
from citywalker.models.baselines.mobilenet import MobileNetFeatures


@dataclass
class GNMConfig:
    """The reference's `gnm.yaml` model keys, plus the input image size.

    Attributes:
        context_size: past frames besides the current one (the network reads context_size + 1).
        len_traj_pred: waypoints predicted.
        learn_angle: also predict each waypoint's heading as (cos, sin).
        obs_encoding_size: width of the observation encoding.
        goal_encoding_size: width of the goal encoding.
        image_size: (width, height) pixels the frames are resized to (the reference's order).
    """

    context_size: int = 5
    len_traj_pred: int = 5
    learn_angle: bool = True
    obs_encoding_size: int = 1024
    goal_encoding_size: int = 1024
    image_size: tuple[int, int] = (85, 64)

    def validate(self) -> None:
        if self.context_size < 0 or self.len_traj_pred < 1 or min(self.image_size) < 32:
            raise ValueError(f"GNM needs context_size ≥ 0, len_traj_pred ≥ 1, images ≥ 32 px, got {self}")


class GNM(DistanceActionNetwork):
    """See the module docstring."""

    def __init__(self, cfg: GNMConfig):
        super().__init__(cfg, "GNM")
        self.obs_mobilenet = MobileNetFeatures(cfg.context_size + 1)
        self.compress_observation = nn.Sequential(
            nn.Linear(MobileNetFeatures.last_channel, cfg.obs_encoding_size), nn.ReLU()
        )
        self.goal_mobilenet = MobileNetFeatures(cfg.context_size + 2)
        self.compress_goal = nn.Sequential(
            nn.Linear(MobileNetFeatures.last_channel, 1024),
            nn.ReLU(),
            nn.Linear(1024, cfg.goal_encoding_size),
            nn.ReLU(),
        )
        self.linear_layers = nn.Sequential(
            nn.Linear(cfg.goal_encoding_size + cfg.obs_encoding_size, 256), nn.ReLU(), nn.Linear(256, 32), nn.ReLU()
        )
        self.add_heads(32)

    def forward(self, obs_img: torch.Tensor, goal_img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        self.check(obs_img, goal_img)
        obs = self.compress_observation(self.obs_mobilenet(obs_img).mean(dim=(2, 3)))
        goal = self.compress_goal(self.goal_mobilenet(torch.cat([obs_img, goal_img], dim=1)).mean(dim=(2, 3)))
        return self.heads(self.linear_layers(torch.cat([obs, goal], dim=1)))
