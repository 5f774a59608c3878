"""A synthetic navigation task with a learnable rule, for smoke tests and benchmarks (no dataset needed).

Each sample is a walker moving at speed v (step units per step) that will turn at rate ω (rad per step) over the
next 5 steps. Its past 5 positions are a straight line (so the history alone cannot tell the turn); the
observation features are a fixed random projection of (ω, v) plus noise — as if the images showed the road
bending — and the future features the same projection of the state one step later. The target is drawn 5–50
steps ahead along the path; arrival = target within `arrived_steps` (10) steps. A constant-velocity baseline
(repeat the last step) is right only when ω ≈ 0, so a model that beats it has learned to read the features.
Layout and units are those of the training samples (docs/architecture.md).
"""

from __future__ import annotations

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from citywalker.spec import PolicySpec


def _arc(v: np.ndarray, omega: np.ndarray, steps: int) -> np.ndarray:
    """Positions after 1..steps steps of an arc starting at the origin heading +y; (N, steps, 2)."""
    heading = omega[:, None] * np.arange(1, steps + 1)[None]  # turn applied before each step
    dx = v[:, None] * np.sin(-heading)  # turning left (ω > 0) moves towards −x
    dy = v[:, None] * np.cos(heading)
    return np.stack([np.cumsum(dx, 1), np.cumsum(dy, 1)], -1)


class SyntheticNavigation(Dataset):
    """`n` fixed samples (drawn once from `seed`) as dicts of tensors in the training-sample layout."""

    def __init__(self, n: int, dim: int = 32, seed: int = 0, arrived_steps: int = 10, frames: int | None = None):
        rng = np.random.default_rng(seed)
        proj = np.random.default_rng(12345).normal(size=(3, dim)) / np.sqrt(3)  # the same "encoder" for all sets
        v = rng.uniform(0.7, 1.3, n)
        omega = rng.uniform(-0.35, 0.35, n)
        past = -v[:, None, None] * np.arange(4, -1, -1)[None, :, None] * np.array([0.0, 1.0])  # t−4 … t on −y
        past = past + rng.normal(0, 0.05, past.shape) * (np.arange(5) < 4)[None, :, None]
        path = _arc(v, omega, 50)
        k = rng.integers(5, 51, n)
        target = path[np.arange(n), k - 1]
        state = np.stack([omega * 4, v - 1, np.ones(n)], 1)
        obs = (state @ proj)[:, None, :] + rng.normal(0, 0.1, (n, 5, dim))
        fut_state = state + np.array([0.0, 0.0, 0.5])
        fut = (fut_state @ proj)[:, None, :] + 0.1 * np.arange(1, 6)[None, :, None] + rng.normal(0, 0.1, (n, 5, dim))
        self.data = {
            "obs_features": torch.tensor(obs, dtype=torch.float32),
            "future_features": torch.tensor(fut, dtype=torch.float32),
            "coords": torch.tensor(np.concatenate([past, target[:, None]], 1), dtype=torch.float32),
            "waypoints": torch.tensor(path[:, :5], dtype=torch.float32),
            "arrival": torch.tensor((k <= arrived_steps).astype(np.float32)),
        }
        if frames is not None:  # raw frames (for the encoder-in-the-loop benchmark): noise images
            g = torch.Generator().manual_seed(seed)
            self.data["frames"] = torch.rand(n, 5, 3, frames, frames, generator=g)
            self.data["future_frames"] = torch.rand(n, 5, 3, frames, frames, generator=g)
        self.n = n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        return {k: v[i] for k, v in self.data.items()}


def constant_velocity(coords: torch.Tensor, horizon: int = 5) -> torch.Tensor:
    """Baseline: repeat the last observed step (coords (B, 6, 2), current position at index 4) → (B, 5, 2)."""
    step = coords[:, 4] - coords[:, 3]
    return step[:, None] * torch.arange(1, horizon + 1, dtype=coords.dtype)[None, :, None]


class SyntheticDataModule(L.LightningDataModule):
    """Train / validation loaders over `SyntheticNavigation` (validation drawn from another seed)."""

    def __init__(self, n_train: int = 512, n_val: int = 128, dim: int = 32, batch_size: int = 32, seed: int = 0):
        super().__init__()
        self.n_train, self.n_val, self.dim, self.batch_size, self.seed = n_train, n_val, dim, batch_size, seed

    def policy_spec(self) -> PolicySpec:
        """The synthetic task's spec: the paper's settings, in step units with no metric step length behind them."""
        return PolicySpec.reference()

    def setup(self, stage: str | None = None) -> None:
        self.train_set = SyntheticNavigation(self.n_train, self.dim, seed=self.seed)
        self.val_set = SyntheticNavigation(self.n_val, self.dim, seed=self.seed + 1)

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.train_set, batch_size=self.batch_size, shuffle=True, drop_last=True)

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, batch_size=self.batch_size)
