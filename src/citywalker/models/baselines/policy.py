"""A loaded GNM / ViNT / NoMaD policy: the reference network with our frames, units and preprocessing around it.

    >>> import citywalker
    >>> policy = citywalker.load_policy("vint.ckpt")                          # doctest: +SKIP
    >>> waypoints, distance = policy.predict(frames, goal)                    # doctest: +SKIP

`predict(frames (B, C, 3, H, W) RGB in [0, 1], oldest first, goal (B, 3, H, W) RGB in [0, 1])` → waypoints
(B, H, 2) in the agent frame (x right, y forward) and step units (one label step of the checkpoint's spec apart,
as CityWalker's), and the predicted temporal distance to the goal (B,) in label steps. C and H are the spec's
(ViNT and GNM: 6 frames, 5 waypoints; NoMaD: 4 and 8). `policy.network` is the reference's `nn.Module` with the
reference's forward signature (GNM / ViNT: `network(obs_img, goal_img)` → `(dist, action)`; NoMaD:
`network(func_name, **kwargs)`), fed by `policy.preprocess`: frames resized to the family's image size (bilinear,
antialiased), ImageNet-normalised and stacked on channels.
"""

from __future__ import annotations

import torch
from torch import nn

from citywalker.geometry import robot_to_agent
from citywalker.models.baselines.families import GoalImageFamily
from citywalker.models.encoders.preprocess import IMAGENET_MEAN, IMAGENET_STD, normalize, resize
from citywalker.models.frozen import FrozenPolicy


def stack_frames(frames: torch.Tensor, hw: tuple[int, int]) -> torch.Tensor:
    """(B, T, 3, H, W) RGB in [0, 1] → (B, 3·T, h, w): resized to `hw` (bilinear, antialiased; a no-op for
    frames of that size, e.g. from the `pixels` cache), ImageNet-normalised, frames on channels oldest first —
    the reference's input, in training and at run time alike."""
    if frames.ndim != 5 or frames.shape[2] != 3:
        raise ValueError(f"frames must be (B, T, 3, H, W), got {tuple(frames.shape)}")
    b, t = frames.shape[:2]
    x = normalize(resize(frames.reshape(b * t, *frames.shape[2:]).float(), hw), IMAGENET_MEAN, IMAGENET_STD)
    return x.reshape(b, t * 3, *x.shape[-2:])


class GoalImagePolicy(FrozenPolicy):
    """Network + family + checkpoint config, in eval mode, no gradients.

    Attributes:
        network: the reference architecture with the checkpoint's weights.
        family: the `GoalImageFamily` (its config, inference and loss).
        config: the checkpoint's `PolicyConfig`.
    """

    def __init__(self, network: nn.Module, family: GoalImageFamily, config):
        super().__init__(config)
        self.network = network.eval()
        self.family = family
        self.freeze()

    def preprocess(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, T, 3, H, W) RGB in [0, 1] → (B, 3·T, h, w): `stack_frames` at the family's size."""
        return stack_frames(frames.to(self.device), self.family.image_hw)

    @torch.no_grad()
    def predict_preprocessed(self, obs: torch.Tensor, goal: torch.Tensor, goal_mask=None, generator=None):
        """Preprocessed obs (B, 3·C, h, w) and goal (B, 3, h, w) → waypoints (B, H, 2) agent frame, step units;
        distance (B,) label steps."""
        out = self.family.infer(self.network, obs.to(self.device), goal.to(self.device), goal_mask, generator)
        return robot_to_agent(out.waypoints), out.distance

    @torch.no_grad()
    def predict(self, frames: torch.Tensor, goal: torch.Tensor, goal_mask=None, generator=None):
        """Frames (B, C, 3, H, W) and goal (B, 3, H, W), RGB in [0, 1] → waypoints (B, H, 2), distance (B,)
        (see the module docstring). NoMaD: `goal_mask` (B,) 1 = explore without the goal; `generator` seeds its
        diffusion noise."""
        c = self.spec.context
        if frames.ndim != 5 or frames.shape[1] != c:
            raise ValueError(f"frames must be (B, {c}, 3, H, W), got {tuple(frames.shape)}")
        if goal.ndim != 4 or goal.shape[0] != frames.shape[0] or goal.shape[1] != 3:
            raise ValueError(f"goal must be (B, 3, H, W) with B = {frames.shape[0]}, got {tuple(goal.shape)}")
        return self.predict_preprocessed(self.preprocess(frames), self.preprocess(goal[:, None]), goal_mask, generator)
