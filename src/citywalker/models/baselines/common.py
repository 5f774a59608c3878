"""Pieces GNM, ViNT and NoMaD share, written from the reference's semantics (robodhruv/visualnav-transformer).

- `action_outputs`: the (B, len·params) action head → cumulative (x, y) waypoints plus a unit (cos, sin) heading;
- `efficientnet`: an EfficientNet built without weights (`efficientnet-pytorch`, the reference's library), and
  `pooled_features`, its global-average-pooled features as the reference reads them;
- `groupnorm_for_batchnorm`: NoMaD's BatchNorm → GroupNorm (16 channels a group) replacement;
- `check_images`: the stacked-frame input contract.

Frames are (B, 3·k, H, W) ImageNet-normalised RGB, oldest first on the channel axis, current last.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from citywalker.errors import MissingDependencyError


def action_outputs(raw: torch.Tensor, horizon: int, learn_angle: bool) -> torch.Tensor:
    """(B, horizon·params) → (B, horizon, params): position deltas summed into waypoints (reference frame: x
    forward, y left, units of the training data's waypoint spacing) and, with `learn_angle`, (cos, sin) scaled to
    unit length."""
    params = 4 if learn_angle else 2
    action = raw.reshape(raw.shape[0], horizon, params)
    xy = torch.cumsum(action[:, :, :2], dim=1)
    if not learn_angle:
        return xy
    return torch.cat([xy, F.normalize(action[:, :, 2:], dim=-1)], dim=-1)


def efficientnet(name: str, in_channels: int) -> nn.Module:
    """`EfficientNet.from_name(name, in_channels=…)`: the architecture only, random weights, nothing downloaded."""
    try:
        from efficientnet_pytorch import EfficientNet
    except ImportError as e:  # a declared dependency; a broken install says what to do
        raise MissingDependencyError(
            f"ViNT and NoMaD need efficientnet-pytorch: pip install efficientnet-pytorch ({e})"
        ) from e
    return EfficientNet.from_name(name, in_channels=in_channels)


def pooled_features(net: nn.Module, x: torch.Tensor) -> torch.Tensor:
    """EfficientNet feature map → (B, channels): global average pooling, then the classifier's dropout (which
    the reference applies when the network has its top, as `from_name` builds it)."""
    z = net._avg_pooling(net.extract_features(x))
    if net._global_params.include_top:
        return net._dropout(z.flatten(start_dim=1))
    return z.flatten(start_dim=1)


def groupnorm_for_batchnorm(root: nn.Module, features_per_group: int = 16) -> nn.Module:
    """Replace every BatchNorm2d under `root` by GroupNorm(channels // 16, channels) in place (NoMaD's encoders:
    batch statistics do not suit its small, masked batches). The replaced modules keep their names."""
    for name, module in list(root.named_modules()):
        if not isinstance(module, nn.BatchNorm2d) or not name:
            continue
        parent_name, _, child = name.rpartition(".")
        parent = root.get_submodule(parent_name) if parent_name else root
        gn = nn.GroupNorm(module.num_features // features_per_group, module.num_features)
        if isinstance(parent, nn.Sequential) and child.isdigit():
            parent[int(child)] = gn
        else:
            setattr(parent, child, gn)
    return root


class DistanceActionNetwork(nn.Module):
    """What GNM and ViNT share (the reference's `BaseModel`): context size, trajectory length and angle learning,
    the input check, and the two linear heads over a 32-wide representation, `dist_predictor` (temporal distance)
    and `action_predictor` (`action_outputs`)."""

    def __init__(self, cfg, name: str):
        super().__init__()
        self.cfg, self.name = cfg, name
        self.context_size, self.len_trajectory_pred = cfg.context_size, cfg.len_traj_pred
        self.learn_angle = cfg.learn_angle

    def add_heads(self, width: int = 32) -> None:
        """Registers the heads last, as the reference does."""
        self.dist_predictor = nn.Sequential(nn.Linear(width, 1))
        params = 4 if self.learn_angle else 2
        self.action_predictor = nn.Sequential(nn.Linear(width, self.len_trajectory_pred * params))

    def check(self, obs_img: torch.Tensor, goal_img: torch.Tensor) -> None:
        check_images(obs_img, self.context_size + 1, f"{self.name} obs_img")
        check_images(goal_img, 1, f"{self.name} goal_img")

    def heads(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, width) → dist (B, 1), action (B, len, 4 or 2)."""
        raw = self.action_predictor(z)
        return self.dist_predictor(z), action_outputs(raw, self.len_trajectory_pred, self.learn_angle)


def check_images(x: torch.Tensor, frames: int, what: str) -> None:
    """Refuse an input that is not (B, 3·frames, H, W)."""
    if x.ndim != 4 or x.shape[1] != 3 * frames:
        raise ValueError(f"{what} must be (B, {3 * frames}, H, W) ({frames} RGB frames stacked), got {tuple(x.shape)}")
