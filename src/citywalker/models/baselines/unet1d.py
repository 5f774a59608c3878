"""The 1-D conditional U-Net that predicts DDPM noise over an action sequence (Chi et al., "Diffusion Policy",
2023; NoMaD's `noise_pred_net`), written from that project's semantics with its module names
(`diffusion_step_encoder`, `down_modules`, `mid_modules`, `up_modules`, `final_conv`), so NoMaD's released
weights load unchanged.

Every residual block is Conv1d → GroupNorm → Mish twice, with the condition (the diffusion step's sinusoidal
embedding through an MLP, concatenated with the observation encoding) added per channel after the first
(FiLM bias; `cond_predict_scale` also predicts a scale). The sequence is halved after each level but the last
and doubled back on the way up, with skip connections.

`ConditionalUnet1D(...)(sample, timestep, global_cond)`: sample (B, T, input_dim), timestep () or (B,) int,
global_cond (B, global_cond_dim) → predicted noise (B, T, input_dim). T must be divisible by 2^(levels − 1).
"""

from __future__ import annotations

import math

import torch
from torch import nn


class SinusoidalPosEmb(nn.Module):
    """(B,) steps → (B, dim): [sin(t·ω_k), cos(t·ω_k)], ω_k = 10000^(−k/(dim/2 − 1)), k < dim/2."""

    def __init__(self, dim: int):
        super().__init__()
        self.dim = dim

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.dim // 2
        omega = torch.exp(torch.arange(half, device=t.device) * -(math.log(10000) / (half - 1)))
        arg = t.float()[:, None] * omega[None, :]
        return torch.cat([arg.sin(), arg.cos()], dim=-1)


class Conv1dBlock(nn.Module):
    """Held as `block`: Conv1d ('same' padding) → GroupNorm → Mish."""

    def __init__(self, cin: int, cout: int, kernel: int, n_groups: int = 8):
        super().__init__()
        self.block = nn.Sequential(
            nn.Conv1d(cin, cout, kernel, padding=kernel // 2), nn.GroupNorm(n_groups, cout), nn.Mish()
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.block(x)


class _ToChannel(nn.Module):
    """(B, C) → (B, C, 1); holds no weights (the reference's einops `Rearrange`)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.unsqueeze(-1)


class ConditionalResidualBlock1D(nn.Module):
    def __init__(
        self, cin: int, cout: int, cond_dim: int, kernel: int = 3, n_groups: int = 8, cond_predict_scale: bool = False
    ):
        super().__init__()
        self.blocks = nn.ModuleList(
            [Conv1dBlock(cin, cout, kernel, n_groups), Conv1dBlock(cout, cout, kernel, n_groups)]
        )
        self.cond_predict_scale, self.out_channels = cond_predict_scale, cout
        self.cond_encoder = nn.Sequential(
            nn.Mish(), nn.Linear(cond_dim, cout * 2 if cond_predict_scale else cout), _ToChannel()
        )
        self.residual_conv = nn.Conv1d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        """x (B, cin, T), cond (B, cond_dim) → (B, cout, T)."""
        out = self.blocks[0](x)
        embed = self.cond_encoder(cond)
        if self.cond_predict_scale:
            embed = embed.reshape(embed.shape[0], 2, self.out_channels, 1)
            out = embed[:, 0] * out + embed[:, 1]
        else:
            out = out + embed
        return self.blocks[1](out) + self.residual_conv(x)


class Downsample1d(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.conv = nn.Conv1d(dim, dim, 3, 2, 1)

    def forward(self, x):
        return self.conv(x)


class Upsample1d(nn.Module):
    def __init__(self, dim: int):
        super().__init__()
        self.conv = nn.ConvTranspose1d(dim, dim, 4, 2, 1)

    def forward(self, x):
        return self.conv(x)


class ConditionalUnet1D(nn.Module):
    """See the module docstring (no local conditioning: NoMaD uses none)."""

    def __init__(
        self,
        input_dim: int,
        global_cond_dim: int,
        diffusion_step_embed_dim: int = 256,
        down_dims: tuple[int, ...] = (256, 512, 1024),
        kernel_size: int = 3,
        n_groups: int = 8,
        cond_predict_scale: bool = False,
    ):
        super().__init__()
        dims = [input_dim, *down_dims]
        dsed = diffusion_step_embed_dim
        self.diffusion_step_encoder = nn.Sequential(
            SinusoidalPosEmb(dsed), nn.Linear(dsed, dsed * 4), nn.Mish(), nn.Linear(dsed * 4, dsed)
        )
        cond = dsed + global_cond_dim

        def block(a: int, b: int) -> ConditionalResidualBlock1D:
            return ConditionalResidualBlock1D(a, b, cond, kernel_size, n_groups, cond_predict_scale)

        levels = list(zip(dims[:-1], dims[1:], strict=True))
        self.down_modules = nn.ModuleList(
            nn.ModuleList([block(a, b), block(b, b), Downsample1d(b) if i < len(levels) - 1 else nn.Identity()])
            for i, (a, b) in enumerate(levels)
        )
        mid = dims[-1]
        self.mid_modules = nn.ModuleList([block(mid, mid), block(mid, mid)])
        # every up level doubles the sequence back (the reference's `is_last` test never holds going up)
        self.up_modules = nn.ModuleList(
            nn.ModuleList([block(b * 2, a), block(a, a), Upsample1d(a)]) for a, b in reversed(levels[1:])
        )
        self.final_conv = nn.Sequential(
            Conv1dBlock(down_dims[0], down_dims[0], kernel_size), nn.Conv1d(down_dims[0], input_dim, 1)
        )
        self.levels = len(levels)

    def forward(self, sample: torch.Tensor, timestep: torch.Tensor | int, global_cond: torch.Tensor) -> torch.Tensor:
        if sample.shape[1] % 2 ** (self.levels - 1):
            raise ValueError(f"the sequence length {sample.shape[1]} must be divisible by {2 ** (self.levels - 1)}")
        t = torch.as_tensor(timestep, device=sample.device)
        t = t.reshape(-1).expand(sample.shape[0]) if t.numel() == 1 else t
        cond = torch.cat([self.diffusion_step_encoder(t), global_cond], dim=-1)
        x, skips = sample.transpose(1, 2), []
        for first, second, down in self.down_modules:
            x = second(first(x, cond), cond)
            skips.append(x)
            x = down(x)
        for m in self.mid_modules:
            x = m(x, cond)
        for first, second, up in self.up_modules:
            x = up(second(first(torch.cat([x, skips.pop()], dim=1), cond), cond))
        return self.final_conv(x).transpose(1, 2)
