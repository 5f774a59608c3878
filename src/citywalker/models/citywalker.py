"""The CityWalker policy network (paper §3, REFERENCE.md §3), working on encoded frames.

Tokens: the 5 observation features (t−4 … t), each (D,) from a frozen `FrameEncoder`, plus one coordinate token
(`PolarFourierEncoder` of the 5 past positions and the target, 156 numbers → Linear → width). A fixed sinusoidal
position encoding is added, then a pre-norm transformer encoder (GELU, dropout) mixes the 6 tokens. All 6 output
tokens, flattened (6·width), go through an MLP (→ 256 → 128 → 64 → 32, ReLU between, none after the last) into
two heads: Linear(32 → 10) gives per-step deltas that are summed cumulatively into 5 waypoints, Linear(32 → 1)
gives the arrival logit. The 5 output tokens at the observation positions are the feature-hallucination outputs,
trained to equal the encoder's features of the 5 future frames t+1 … t+5. With `ModelConfig.stop_head` a third
head gives the logit that the agent must stand now (at a red light ahead at its curb): a learned wait the
runtime obeys (`citywalker.deploy.navigator`). It reads the current frame's features alone (`stop_input`
"frame": BatchNorm(D), Linear(D → 64), ReLU, Linear(64 → 1)), or the shared 32-d hidden state of frames and positions
("hidden": Linear(32 → 1)), which learns that a standing history means standing and then waits through the
green. Checkpoints without a stop head say so in their config and load as before.

When D ≠ width (e.g. EfficientNet-Lite0's 1280-d features into a 256-wide transformer) the observation features
are projected in (`compress_obs_enc`, Linear D → width) and the hallucinated features projected back out
(`feature_head`, Linear width → D), so the feature loss always compares against the encoder's own features. At the
paper's configuration (DINOv2-B, D = width = 768) neither layer exists and the module names equal the reference
model's, so an official checkpoint loads by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch
from torch import nn

from citywalker.models.coords import PolarFourierEncoder
from citywalker.spec import CONTEXT, HORIZON

STOP_INPUTS = ("frame", "hidden")
STOP_FRAME_HIDDEN = 64  # hidden units of the stop head on a frame's features


@dataclass
class ModelConfig:
    """Size of the policy network. Defaults are the paper's (16 layers × 768 wide × 8 heads, ff 3072).

    Attributes:
        width: transformer token width.
        depth: number of transformer encoder layers.
        heads: attention heads (must divide width).
        ff_dim: feed-forward hidden size of each layer.
        dropout: dropout inside the transformer layers.
        num_freqs: Fourier frequencies of the coordinate encoder (2^0 … 2^(F−1)).
        mlp_dims: hidden sizes of the MLP after the transformer; the last one feeds the heads.
        stop_head: a head that predicts whether the agent must stand now (red light ahead at its curb).
        stop_input: what the stop head reads: `frame` (the current frame's features: the light, not the history)
            or `hidden` (the network's hidden state, past positions included).
    """

    width: int = 768
    depth: int = 16
    heads: int = 8
    ff_dim: int = 3072
    dropout: float = 0.1
    num_freqs: int = 6
    mlp_dims: tuple[int, ...] = (256, 128, 64, 32)
    stop_head: bool = False
    stop_input: str = "frame"

    def validate(self) -> None:
        if self.width <= 0 or self.width % 2:
            raise ValueError(f"width must be a positive even number, got {self.width}")
        if self.heads <= 0 or self.width % self.heads:
            raise ValueError(f"heads ({self.heads}) must divide width ({self.width})")
        if self.depth < 1 or self.ff_dim < 1:
            raise ValueError(f"depth and ff_dim must be ≥ 1, got {self.depth}, {self.ff_dim}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if not self.mlp_dims or min(self.mlp_dims) < 1:
            raise ValueError(f"mlp_dims must be a non-empty list of positive sizes, got {list(self.mlp_dims)}")
        if self.num_freqs < 1:
            raise ValueError(f"num_freqs must be ≥ 1, got {self.num_freqs}")
        if self.stop_input not in STOP_INPUTS:
            raise ValueError(f"stop_input must be one of {', '.join(STOP_INPUTS)}, got {self.stop_input!r}")


class ModelOutput(NamedTuple):
    """waypoints (B, 5, 2) step units, agent frame; arrival_logits (B, 1); future_features (B, 5, D);
    stop_logits (B, 1), or None without a stop head."""

    waypoints: torch.Tensor
    arrival_logits: torch.Tensor
    future_features: torch.Tensor
    stop_logits: torch.Tensor | None = None


def sinusoidal_positions(num: int, width: int) -> torch.Tensor:
    """(1, num, width) fixed encoding: even channels sin(p·ω_k), odd channels cos(p·ω_k), ω_k = 10000^(−2k/width)."""
    pos = torch.arange(num, dtype=torch.float32).unsqueeze(1)
    omega = torch.exp(torch.arange(0, width, 2, dtype=torch.float32) * (-math.log(10000.0) / width))
    enc = torch.zeros(num, width)
    enc[:, 0::2] = torch.sin(pos * omega)
    enc[:, 1::2] = torch.cos(pos * omega)
    return enc.unsqueeze(0)


class PositionalEncoding(nn.Module):
    """Adds the fixed sinusoidal encoding; kept as a (saved) buffer `pos_enc` (1, N, width)."""

    def __init__(self, num: int, width: int):
        super().__init__()
        self.register_buffer("pos_enc", sinusoidal_positions(num, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.pos_enc[:, : x.shape[1]].to(x.dtype)


class TokenPredictor(nn.Module):
    """Position encoding + pre-norm transformer encoder over the (B, tokens, width) tokens; no final norm."""

    def __init__(self, cfg: ModelConfig, tokens: int):
        super().__init__()
        self.positional_encoding = PositionalEncoding(tokens, cfg.width)
        layer = nn.TransformerEncoderLayer(
            d_model=cfg.width,
            nhead=cfg.heads,
            dim_feedforward=cfg.ff_dim,
            dropout=cfg.dropout,
            activation="gelu",
            batch_first=True,
            norm_first=True,
        )
        self.sa_decoder = nn.TransformerEncoder(layer, num_layers=cfg.depth, enable_nested_tensor=False)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        return self.sa_decoder(self.positional_encoding(tokens))


class CityWalkerModel(nn.Module):
    """`model(obs_features (B, C, D), coords (B, C + 1, 2)) → ModelOutput` (see the module docstring); C = context
    (5), H = horizon (5), both from the checkpoint's `PolicySpec`.

    coords: C past positions t−C+1 … t (the last is (0, 0)) and the target, agent frame, step units.
    """

    def __init__(self, cfg: ModelConfig, encoder_dim: int, context: int = CONTEXT, horizon: int = HORIZON):
        super().__init__()
        cfg.validate()
        if encoder_dim < 1 or context < 1 or horizon < 1:
            raise ValueError(f"encoder_dim, context and horizon must be ≥ 1, got {encoder_dim}, {context}, {horizon}")
        self.cfg = cfg
        self.encoder_dim, self.context, self.horizon = encoder_dim, context, horizon
        points = context + 1  # the past positions and the target: one coordinate token
        w = cfg.width
        self.cord_embedding = PolarFourierEncoder(cfg.num_freqs, include_input=True)
        self.compress_goal_enc = nn.Linear(self.cord_embedding.out_dim * points, w)
        if encoder_dim != w:
            self.compress_obs_enc = nn.Linear(encoder_dim, w)
            self.feature_head = nn.Linear(w, encoder_dim)
        self.predictor = TokenPredictor(cfg, context + 1)
        layers: list[nn.Module] = []
        dims = [(context + 1) * w, *cfg.mlp_dims]
        for i in range(len(cfg.mlp_dims)):
            if i:
                layers.append(nn.ReLU())
            layers.append(nn.Linear(dims[i], dims[i + 1]))
        self.predictor_mlp = nn.Sequential(*layers)
        self.wp_predictor = nn.Linear(cfg.mlp_dims[-1], horizon * 2)
        self.arrive_predictor = nn.Linear(cfg.mlp_dims[-1], 1)
        if cfg.stop_head and cfg.stop_input == "frame":
            self.stop_predictor = nn.Sequential(
                nn.BatchNorm1d(encoder_dim),  # features of very different scales (a few lit pixels among them)
                nn.Linear(encoder_dim, STOP_FRAME_HIDDEN),
                nn.ReLU(),
                nn.Linear(STOP_FRAME_HIDDEN, 1),
            )
        elif cfg.stop_head:
            self.stop_predictor = nn.Linear(cfg.mlp_dims[-1], 1)

    def forward(self, obs_features: torch.Tensor, coords: torch.Tensor) -> ModelOutput:
        b, c = obs_features.shape[0], self.context
        if obs_features.ndim != 3 or obs_features.shape[1:] != (c, self.encoder_dim):
            raise ValueError(f"obs_features must be (B, {c}, {self.encoder_dim}), got {tuple(obs_features.shape)}")
        if coords.shape != (b, c + 1, 2):
            raise ValueError(f"coords must be ({b}, {c + 1}, 2), got {tuple(coords.shape)}")
        obs = obs_features
        if self.encoder_dim != self.cfg.width:
            obs = self.compress_obs_enc(obs)
        goal = self.compress_goal_enc(self.cord_embedding(coords.to(obs.dtype))).unsqueeze(1)
        out = self.predictor(torch.cat([obs, goal], dim=1))  # (B, C + 1, width)
        hidden = self.predictor_mlp(out.reshape(b, -1))
        waypoints = torch.cumsum(self.wp_predictor(hidden).view(b, self.horizon, 2), dim=1)
        arrival = self.arrive_predictor(hidden)
        future = out[:, :c]
        if self.encoder_dim != self.cfg.width:
            future = self.feature_head(future)
        stop = None
        if self.cfg.stop_head:
            stop = self.stop_predictor(obs_features[:, -1] if self.cfg.stop_input == "frame" else hidden)
        return ModelOutput(waypoints, arrival, future, stop)

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())
