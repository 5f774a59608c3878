"""Where training samples come from: datasets with a feature cache (`citywalker.dataset`), or the synthetic task.

`TrainConfig.data` is the dataset DataModule's own `DataConfig`; its `features` entry is set from the run's
encoder (its cache key), so a run always reads the features of the encoder recorded in its checkpoints.
`TrainConfig.synthetic` replaces the datasets with `citywalker.training.synthetic` (smoke tests, quick demos).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import lightning as L

from citywalker.config import ConfigError
from citywalker.dataset.datamodule import CityWalkDataModule, DataConfig


@dataclass
class SyntheticConfig:
    """The synthetic task instead of datasets (see `citywalker.training.synthetic`).

    Attributes:
        train: number of training samples.
        val: number of validation samples.
        batch_size: samples per optimiser step and process.
    """

    train: int = 512
    val: int = 128
    batch_size: int = 32

    def validate(self) -> None:
        if self.batch_size < 1 or self.train < self.batch_size or self.val < 1:
            raise ValueError(f"need batch_size ≥ 1, train ≥ batch_size, val ≥ 1; got {self}")


def data_for_encoder(data: DataConfig, encoder_name: str, encoder_key: str) -> DataConfig:
    """`data` reading the cache of this encoder; `data.features` may name the encoder, its key, or be left at
    the default — any other value is a contradiction and refused."""
    default = DataConfig().features
    if data.features not in (encoder_name, encoder_key, default):
        raise ConfigError(
            f"data.features is {data.features!r} but the run's encoder is {encoder_name!r} ({encoder_key}); "
            "set the encoder section instead (data.features follows it)"
        )
    return dataclasses.replace(data, features=encoder_key)


def build_datamodule(
    data: DataConfig,
    synthetic: SyntheticConfig | None,
    encoder_name: str,
    encoder_key: str,
    encoder_dim: int,
    seed: int,
) -> L.LightningDataModule:
    """The LightningDataModule yielding sample dicts (docs/architecture.md)."""
    if synthetic is not None:
        from citywalker.training.synthetic import SyntheticDataModule

        return SyntheticDataModule(synthetic.train, synthetic.val, encoder_dim, synthetic.batch_size, seed)
    return CityWalkDataModule(data_for_encoder(data, encoder_name, encoder_key))


__all__ = ["DataConfig", "SyntheticConfig", "build_datamodule", "data_for_encoder"]
