"""What every policy offers on top of its encoder and `predict_features`: the torch `Policy` and the ONNX Runtime
`OnnxPolicy` share it, so both take raw frames the same way."""

from __future__ import annotations

import torch


class Predicts:
    """`encode` and `predict` from a policy's `encoder`, `device`, `config.spec` and `predict_features`: shared by
    the torch `Policy` and the ONNX Runtime `OnnxPolicy`."""

    @torch.no_grad()
    def encode(self, frames: torch.Tensor) -> torch.Tensor:
        """(B, T, 3, H, W) RGB in [0, 1] → (B, T, D) features, one encoder pass over all B·T frames."""
        if frames.ndim != 5 or frames.shape[2] != 3:
            raise ValueError(f"frames must be (B, T, 3, H, W), got {tuple(frames.shape)}")
        b, t = frames.shape[:2]
        feats = self.encoder(frames.reshape(b * t, *frames.shape[2:]).to(self.device))
        return feats.reshape(b, t, -1)

    @torch.no_grad()
    def predict(self, frames: torch.Tensor, coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 5, 3, H, W) RGB in [0, 1], (B, 6, 2) coords → waypoints (B, 5, 2), arrival logits (B, 1)."""
        c = self.config.spec.context
        if frames.ndim != 5 or frames.shape[1] != c:
            raise ValueError(f"frames must be (B, {c}, 3, H, W), got {tuple(frames.shape)}")
        return self.predict_features(self.encode(frames), coords)
