"""Where training samples come from: the dataset's feature cache, or the synthetic task (smoke tests, demos)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import lightning as L


@dataclass
class DataConfig:
    """Training data.

    Attributes:
        source: `features` reads samples + cached encoder features of a dataset; `synthetic` generates the
            task of `citywalker.training.synthetic` (no dataset; for smoke tests and quick demos).
        root: the dataset folder (source `features`).
        batch_size: samples per optimiser step and process (paper: 32; fine-tuning 16).
        num_workers: data-loading worker processes.
        synthetic_train: number of training samples (source `synthetic`).
        synthetic_val: number of validation samples (source `synthetic`).
    """

    source: Literal["features", "synthetic"] = "features"
    root: str = ""
    batch_size: int = 32
    num_workers: int = 0
    synthetic_train: int = 512
    synthetic_val: int = 128

    def validate(self) -> None:
        if self.batch_size < 1 or self.num_workers < 0:
            raise ValueError(f"batch_size must be ≥ 1 and num_workers ≥ 0, got {self.batch_size}, {self.num_workers}")
        if self.source == "features" and not self.root:
            raise ValueError("data.root: the dataset folder is required when data.source is 'features'")
        if self.source == "synthetic" and (self.synthetic_train < self.batch_size or self.synthetic_val < 1):
            raise ValueError("synthetic_train must be ≥ batch_size and synthetic_val ≥ 1")


def build_datamodule(data: DataConfig, encoder_key: str, encoder_dim: int, seed: int) -> L.LightningDataModule:
    """The LightningDataModule yielding sample dicts (docs/architecture.md) for `data`."""
    if data.source == "synthetic":
        from citywalker.training.synthetic import SyntheticDataModule

        return SyntheticDataModule(data.synthetic_train, data.synthetic_val, encoder_dim, data.batch_size, seed)
    raise NotImplementedError("data.source 'features' needs citywalker.dataset's feature DataModule")
