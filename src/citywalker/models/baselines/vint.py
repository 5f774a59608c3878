"""ViNT (Shah et al., "ViNT: A Foundation Model for Visual Navigation", 2023), the reference's architecture.

Each context frame is one EfficientNet-B0 token (`obs_encoder`, 3 channels); the current frame and the goal
stacked on channels make one more (`goal_encoder`, 6 channels; `late_fusion` encodes the goal alone). The
context + 2 tokens, with a fixed sinusoidal position encoding, go through a pre-norm transformer encoder
(`decoder.sa_decoder`), are flattened and compressed by an MLP (`decoder.output_layers`) to 32 values, from which
linear heads predict the temporal distance and the actions. Module names are the reference's, so released
weights (`vint.pth`) load unchanged; `decoder.sa_layer` is the template layer the reference registers beside the
stack (its copies run, it does not).

`ViNT(cfg)(obs_img, goal_img)`: obs_img (B, 3·(context+1), H, W), goal_img (B, 3, H, W), ImageNet-normalised,
85×64 (width × height) in the reference → dist (B, 1) label steps, action (B, len, 4): cumulative (x, y) in the
reference's robot frame (x forward, y left) and units (÷ the data's waypoint spacing), then unit (cos, sin).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from citywalker.models.baselines.common import DistanceActionNetwork, efficientnet, pooled_features
from citywalker.models.citywalker import PositionalEncoding


def sa_encoder(
    width: int, heads: int, layers: int, ff_factor: int
) -> tuple[nn.TransformerEncoderLayer, nn.TransformerEncoder]:
    """(template layer, stack of `layers` copies): pre-norm, GELU, batch first, dropout 0.1 — the reference's."""
    layer = nn.TransformerEncoderLayer(
        d_model=width,
        nhead=heads,
        dim_feedforward=ff_factor * width,
        activation="gelu",
        batch_first=True,
        norm_first=True,
    )
    return layer, nn.TransformerEncoder(layer, num_layers=layers, enable_nested_tensor=False)


class MultiLayerDecoder(nn.Module):
    """Position encoding → transformer encoder → flatten → Linear + ReLU layers down to `output_layers[-1]`."""

    def __init__(
        self,
        embed_dim: int,
        seq_len: int,
        output_layers: tuple[int, ...],
        nhead: int,
        num_layers: int,
        ff_dim_factor: int,
    ):
        super().__init__()
        self.positional_encoding = PositionalEncoding(seq_len, embed_dim)
        self.sa_layer, self.sa_decoder = sa_encoder(embed_dim, nhead, num_layers, ff_dim_factor)
        dims = (seq_len * embed_dim, embed_dim, *output_layers)
        self.output_layers = nn.ModuleList([nn.Linear(a, b) for a, b in zip(dims[:-1], dims[1:], strict=True)])

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """(B, seq_len, embed_dim) → (B, output_layers[-1])."""
        x = self.sa_decoder(self.positional_encoding(tokens)).reshape(tokens.shape[0], -1)
        for layer in self.output_layers:
            x = F.relu(layer(x))
        return x


@dataclass
class ViNTConfig:
    """The reference's `vint.yaml` model keys, plus the input image size.

    Attributes:
        context_size: past frames besides the current one (the network reads context_size + 1).
        len_traj_pred: waypoints predicted.
        learn_angle: also predict each waypoint's heading as (cos, sin).
        obs_encoder: the EfficientNet variant of the observation encoder.
        obs_encoding_size: token width.
        late_fusion: encode the goal image alone (3 channels) instead of stacked with the current frame.
        mha_num_attention_heads: attention heads.
        mha_num_attention_layers: transformer layers.
        mha_ff_dim_factor: feed-forward width ÷ token width.
        image_size: (width, height) pixels the frames are resized to (the reference's order).
    """

    context_size: int = 5
    len_traj_pred: int = 5
    learn_angle: bool = True
    obs_encoder: str = "efficientnet-b0"
    obs_encoding_size: int = 512
    late_fusion: bool = False
    mha_num_attention_heads: int = 4
    mha_num_attention_layers: int = 4
    mha_ff_dim_factor: int = 4
    image_size: tuple[int, int] = (85, 64)

    def validate(self) -> None:
        if self.context_size < 0 or self.len_traj_pred < 1 or min(self.image_size) < 32:
            raise ValueError(f"ViNT needs context_size ≥ 0, len_traj_pred ≥ 1, images ≥ 32 px, got {self}")
        if not self.obs_encoder.startswith("efficientnet-"):
            raise ValueError(f"ViNT's obs_encoder must be an EfficientNet, got {self.obs_encoder!r}")
        if self.obs_encoding_size % self.mha_num_attention_heads:
            raise ValueError("obs_encoding_size must be a multiple of mha_num_attention_heads")


class ViNT(DistanceActionNetwork):
    """See the module docstring."""

    def __init__(self, cfg: ViNTConfig):
        super().__init__(cfg, "ViNT")
        self.late_fusion = cfg.late_fusion
        self.obs_encoding_size = self.goal_encoding_size = cfg.obs_encoding_size
        self.obs_encoder = efficientnet(cfg.obs_encoder, 3)
        self.goal_encoder = efficientnet("efficientnet-b0", 3 if cfg.late_fusion else 6)
        self.compress_obs_enc = _compress(self.obs_encoder._fc.in_features, cfg.obs_encoding_size)
        self.compress_goal_enc = _compress(self.goal_encoder._fc.in_features, cfg.obs_encoding_size)
        self.decoder = MultiLayerDecoder(
            cfg.obs_encoding_size,
            cfg.context_size + 2,
            (256, 128, 64, 32),
            cfg.mha_num_attention_heads,
            cfg.mha_num_attention_layers,
            cfg.mha_ff_dim_factor,
        )
        self.add_heads(32)

    def forward(self, obs_img: torch.Tensor, goal_img: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        c = self.context_size
        self.check(obs_img, goal_img)
        goal_in = goal_img if self.late_fusion else torch.cat([obs_img[:, 3 * c :], goal_img], dim=1)
        goal = self.compress_goal_enc(pooled_features(self.goal_encoder, goal_in)).unsqueeze(1)
        frames = torch.cat(torch.split(obs_img, 3, dim=1), dim=0)  # (context+1)·B frames, frame-major
        obs = self.compress_obs_enc(pooled_features(self.obs_encoder, frames))
        obs = obs.reshape(c + 1, -1, self.obs_encoding_size).transpose(0, 1)
        return self.heads(self.decoder(torch.cat([obs, goal], dim=1)))


def _compress(features: int, width: int) -> nn.Module:
    return nn.Linear(features, width) if features != width else nn.Identity()
