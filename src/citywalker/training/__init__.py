"""Training and fine-tuning of the CityWalker policy with Lightning (losses, optimiser, schedule, runs).

`train(load_train_config("configs/tiny.yaml"))` runs a job; `CityWalkerLightning` is the LightningModule.
"""

from citywalker.training.config import TrainConfig, TrainerConfig, load_train_config
from citywalker.training.data import DataConfig, SyntheticConfig
from citywalker.training.fit import TrainResult, train
from citywalker.training.losses import LossConfig, policy_losses
from citywalker.training.module import CityWalkerLightning, OptimConfig

__all__ = [
    "CityWalkerLightning",
    "DataConfig",
    "LossConfig",
    "OptimConfig",
    "SyntheticConfig",
    "TrainConfig",
    "TrainResult",
    "TrainerConfig",
    "load_train_config",
    "policy_losses",
    "train",
]
