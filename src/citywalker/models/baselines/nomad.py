"""NoMaD (Sridhar et al., "NoMaD: Goal Masked Diffusion Policies for Navigation and Exploration", 2024), the
reference's architecture and sampling.

- `vision_encoder` (`NoMaDViNT`): ViNT-style tokens — one EfficientNet-B0 token per context frame, one for the
  current frame stacked with the goal — through a pre-norm transformer encoder whose goal token can be masked
  out (`input_goal_mask` 1 = explore without a goal, 0 = go to the goal), averaged over the tokens kept → one
  (B, encoding_size) conditioning vector. Both EfficientNets have GroupNorm (16 channels a group) for BatchNorm.
- `dist_pred_net` (`DenseNetwork`): temporal distance (label steps) from that vector.
- `noise_pred_net` (`ConditionalUnet1D`): the DDPM noise over the normalised action deltas (B, len, 2).

`NoMaD(cfg)(func_name, **kwargs)` dispatches as the reference does: `"vision_encoder"` (obs_img (B, 3·(context+1),
H, W), goal_img (B, 3, H, W), ImageNet-normalised 96×96, input_goal_mask (B,) int) → (B, D);
`"dist_pred_net"` (obsgoal_cond (B, D)) → (B, 1); `"noise_pred_net"` (sample (B, len, 2), timestep, global_cond
(B, D)) → (B, len, 2). `sample_actions` runs the reverse diffusion and returns cumulative waypoints in the
reference's robot frame (x forward, y left) and units (÷ the data's waypoint spacing). Module names are the
reference's, so the released `nomad.pth` state dict loads unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from citywalker.errors import MissingDependencyError
from citywalker.models.baselines.common import check_images, efficientnet, groupnorm_for_batchnorm, pooled_features
from citywalker.models.baselines.unet1d import ConditionalUnet1D
from citywalker.models.baselines.vint import _compress, sa_encoder
from citywalker.models.citywalker import PositionalEncoding


@dataclass
class NoMaDConfig:
    """The reference's `nomad.yaml` model keys, its action normalisation, plus the input image size.

    Attributes:
        context_size: past frames besides the current one (the network reads context_size + 1).
        len_traj_pred: waypoints predicted.
        encoding_size: width of the tokens and of the conditioning vector.
        obs_encoder: the EfficientNet variant of the observation encoder.
        mha_num_attention_heads: attention heads.
        mha_num_attention_layers: transformer layers.
        mha_ff_dim_factor: feed-forward width ÷ token width.
        down_dims: channels of the U-Net's levels.
        cond_predict_scale: the U-Net's FiLM also predicts a scale.
        num_diffusion_iters: DDPM steps (training and sampling).
        action_min: per-axis minimum of a waypoint delta (x forward, y left; waypoint-spacing units), mapped to −1.
        action_max: per-axis maximum, mapped to +1 (the reference's `data_config.yaml` `action_stats`).
        image_size: (width, height) pixels the frames are resized to (the reference's order).
    """

    context_size: int = 3
    len_traj_pred: int = 8
    encoding_size: int = 256
    obs_encoder: str = "efficientnet-b0"
    mha_num_attention_heads: int = 4
    mha_num_attention_layers: int = 4
    mha_ff_dim_factor: int = 4
    down_dims: tuple[int, ...] = (64, 128, 256)
    cond_predict_scale: bool = False
    num_diffusion_iters: int = 10
    action_min: tuple[float, float] = (-2.5, -4.0)
    action_max: tuple[float, float] = (5.0, 4.0)
    image_size: tuple[int, int] = (96, 96)

    def validate(self) -> None:
        if self.context_size < 0 or min(self.image_size) < 32 or self.num_diffusion_iters < 1:
            raise ValueError(f"NoMaD needs context_size ≥ 0, images ≥ 32 px, ≥ 1 diffusion step, got {self}")
        if self.len_traj_pred % 2 ** (len(self.down_dims) - 1):
            raise ValueError(f"len_traj_pred {self.len_traj_pred} must be divisible by 2^(len(down_dims) − 1)")
        if not all(hi > lo for lo, hi in zip(self.action_min, self.action_max, strict=True)):
            raise ValueError("action_max must exceed action_min on both axes")


class NoMaDViNT(nn.Module):
    """The goal-maskable observation encoder (see the module docstring)."""

    def __init__(self, cfg: NoMaDConfig):
        super().__init__()
        self.context_size, self.obs_encoding_size = cfg.context_size, cfg.encoding_size
        self.obs_encoder = groupnorm_for_batchnorm(efficientnet(cfg.obs_encoder, 3))
        self.goal_encoder = groupnorm_for_batchnorm(efficientnet("efficientnet-b0", 6))
        self.compress_obs_enc = _compress(self.obs_encoder._fc.in_features, cfg.encoding_size)
        self.compress_goal_enc = _compress(self.goal_encoder._fc.in_features, cfg.encoding_size)
        n = cfg.context_size + 2
        self.positional_encoding = PositionalEncoding(n, cfg.encoding_size)
        self.sa_layer, self.sa_encoder = sa_encoder(
            cfg.encoding_size, cfg.mha_num_attention_heads, cfg.mha_num_attention_layers, cfg.mha_ff_dim_factor
        )
        # row 0: goal kept; row 1: goal token ignored by attention and left out of the average
        masks = torch.zeros(2, n, dtype=torch.bool)
        masks[1, -1] = True
        self.register_buffer("all_masks", masks, persistent=False)
        self.register_buffer(
            "avg_pool_mask", torch.stack([torch.ones(n), (~masks[1]).float() * n / (n - 1)]), persistent=False
        )

    def forward(
        self, obs_img: torch.Tensor, goal_img: torch.Tensor, input_goal_mask: torch.Tensor | None = None
    ) -> torch.Tensor:
        c = self.context_size
        check_images(obs_img, c + 1, "NoMaD obs_img")
        check_images(goal_img, 1, "NoMaD goal_img")
        goal = self.compress_goal_enc(
            pooled_features(self.goal_encoder, torch.cat([obs_img[:, 3 * c :], goal_img], dim=1))
        )
        frames = torch.cat(torch.split(obs_img, 3, dim=1), dim=0)
        obs = self.compress_obs_enc(pooled_features(self.obs_encoder, frames))
        tokens = torch.cat([obs.reshape(c + 1, -1, self.obs_encoding_size).transpose(0, 1), goal.unsqueeze(1)], dim=1)
        tokens = self.positional_encoding(tokens)
        if input_goal_mask is None:
            return self.sa_encoder(tokens).mean(dim=1)
        which = input_goal_mask.to(tokens.device).long()
        out = self.sa_encoder(tokens, src_key_padding_mask=self.all_masks[which])
        return (out * self.avg_pool_mask[which].unsqueeze(-1)).mean(dim=1)


class DenseNetwork(nn.Module):
    """(B, D) → (B, 1): D → D/4 → D/16 → 1 with ReLUs (NoMaD's distance head)."""

    def __init__(self, embedding_dim: int):
        super().__init__()
        self.embedding_dim = embedding_dim
        d = embedding_dim
        self.network = nn.Sequential(
            nn.Linear(d, d // 4), nn.ReLU(), nn.Linear(d // 4, d // 16), nn.ReLU(), nn.Linear(d // 16, 1)
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.network(x.reshape(-1, self.embedding_dim))


class NoMaD(nn.Module):
    """See the module docstring."""

    def __init__(self, cfg: NoMaDConfig):
        super().__init__()
        self.cfg = cfg
        self.vision_encoder = NoMaDViNT(cfg)
        self.noise_pred_net = ConditionalUnet1D(
            input_dim=2,
            global_cond_dim=cfg.encoding_size,
            down_dims=tuple(cfg.down_dims),
            cond_predict_scale=cfg.cond_predict_scale,
        )
        self.dist_pred_net = DenseNetwork(cfg.encoding_size)

    def forward(self, func_name: str, **kwargs) -> torch.Tensor:
        if func_name == "vision_encoder":
            return self.vision_encoder(
                kwargs["obs_img"], kwargs["goal_img"], input_goal_mask=kwargs.get("input_goal_mask")
            )
        if func_name == "noise_pred_net":
            return self.noise_pred_net(
                sample=kwargs["sample"], timestep=kwargs["timestep"], global_cond=kwargs["global_cond"]
            )
        if func_name == "dist_pred_net":
            return self.dist_pred_net(kwargs["obsgoal_cond"])
        raise ValueError(f"NoMaD has no part {func_name!r} (vision_encoder, noise_pred_net, dist_pred_net)")


def noise_scheduler(cfg: NoMaDConfig):
    """The reference's DDPM scheduler: `num_diffusion_iters` steps, squared-cosine betas, clipped samples, the
    network predicting the noise."""
    try:
        from diffusers.schedulers.scheduling_ddpm import DDPMScheduler
    except ImportError as e:
        raise MissingDependencyError(f"NoMaD needs diffusers: pip install diffusers ({e})") from e
    return DDPMScheduler(
        num_train_timesteps=cfg.num_diffusion_iters,
        beta_schedule="squaredcos_cap_v2",
        clip_sample=True,
        prediction_type="epsilon",
    )


def action_range(cfg: NoMaDConfig, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    lo = torch.tensor(cfg.action_min, dtype=like.dtype, device=like.device)
    hi = torch.tensor(cfg.action_max, dtype=like.dtype, device=like.device)
    return lo, hi


def normalize_deltas(waypoints: torch.Tensor, cfg: NoMaDConfig) -> torch.Tensor:
    """Cumulative waypoints (B, T, 2) → deltas from the previous one (the first from the origin), mapped from
    [action_min, action_max] to [−1, 1]: the diffusion's training target."""
    deltas = torch.diff(waypoints, dim=1, prepend=torch.zeros_like(waypoints[:, :1]))
    lo, hi = action_range(cfg, waypoints)
    return (deltas - lo) / (hi - lo) * 2 - 1


def waypoints_from_deltas(ndeltas: torch.Tensor, cfg: NoMaDConfig) -> torch.Tensor:
    """Inverse of `normalize_deltas`: (B, T, 2) in [−1, 1] → cumulative waypoints."""
    lo, hi = action_range(cfg, ndeltas)
    return torch.cumsum((ndeltas + 1) / 2 * (hi - lo) + lo, dim=1)


@torch.no_grad()
def sample_actions(model: NoMaD, obs_cond: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
    """Reverse diffusion from Gaussian noise, as the reference deploys it: (B, D) conditions → (B, len, 2)
    cumulative waypoints (robot frame, waypoint-spacing units). Noise is drawn from `generator`: first the
    (B, len, 2) start, then one draw of that shape per step but the last (the scheduler's)."""
    cfg = model.cfg
    sched = noise_scheduler(cfg)
    sched.set_timesteps(cfg.num_diffusion_iters)
    x = torch.randn(
        (obs_cond.shape[0], cfg.len_traj_pred, 2), generator=generator, device=obs_cond.device, dtype=obs_cond.dtype
    )
    for k in sched.timesteps:
        eps = model.noise_pred_net(sample=x, timestep=k.to(obs_cond.device), global_cond=obs_cond)
        x = sched.step(model_output=eps, timestep=k, sample=x, generator=generator).prev_sample
    return waypoints_from_deltas(x, cfg)
