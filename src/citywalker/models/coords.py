"""The polar Fourier coordinate encoder: 6 points in the agent frame → one 156-number vector.

Each point (x, y) (agent frame, x right / y forward, step units) becomes
`[r, θ, sin(2^i θ)…, cos(2^i θ)…, sin(2^i r)…, cos(2^i r)…]` for i = 0..F−1 with r = |(x, y)| and
θ = atan2(y, x). With F = 6 that is 2 + 4·6 = 26 numbers per point; the points' vectors are concatenated in order
(t−4 … t, target) into (B, 6·26) = (B, 156).

θ is measured from the +x (right) axis, counter-clockwise, in radians — unlike the rest of the project, whose
angles are measured from +y. This is what the reference model was trained with; it is kept so its checkpoints
load unchanged. Signed zeros are made positive first, so a point at the origin (the current position, always)
has θ = 0 whichever sign its zeros carry — the same in torch and in an exported ONNX graph.
"""

from __future__ import annotations

import torch
from torch import nn


class PolarFourierEncoder(nn.Module):
    """(B, N, 2) agent-frame points → (B, N·out_dim) polar Fourier features (see the module docstring)."""

    def __init__(self, num_freqs: int = 6, include_input: bool = True):
        super().__init__()
        if num_freqs < 1:
            raise ValueError(f"num_freqs must be ≥ 1, got {num_freqs}")
        self.num_freqs = num_freqs
        self.include_input = include_input
        # 2^0 .. 2^(F-1); a buffer (not a parameter) so it moves with the module and sits in the state dict
        self.register_buffer("freq_bands", 2.0 ** torch.arange(num_freqs, dtype=torch.float32))

    @property
    def out_dim(self) -> int:
        """Numbers per point: 4·F, plus r and θ when the input is included."""
        return 4 * self.num_freqs + (2 if self.include_input else 0)

    def per_point(self, coords: torch.Tensor) -> torch.Tensor:
        """(B, N, 2) → (B, N, out_dim), one feature vector per point."""
        if coords.ndim != 3 or coords.shape[-1] != 2:
            raise ValueError(f"coords must be (B, N, 2), got {tuple(coords.shape)}")
        x, y = coords[..., 0:1] + 0.0, coords[..., 1:2] + 0.0  # −0 → +0: the origin's angle is 0, not ±π
        r = torch.sqrt(x * x + y * y)
        theta = torch.atan2(y, x)
        f = self.freq_bands.to(coords.dtype)
        parts = [r, theta] if self.include_input else []
        parts += [torch.sin(theta * f), torch.cos(theta * f), torch.sin(r * f), torch.cos(r * f)]
        return torch.cat(parts, dim=-1)

    def forward(self, coords: torch.Tensor) -> torch.Tensor:
        """(B, N, 2) → (B, N·out_dim), the points' vectors concatenated in order."""
        enc = self.per_point(coords)
        return enc.reshape(enc.shape[0], -1)
