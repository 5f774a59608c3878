"""Image encoders, the CityWalker policy network, policy checkpoints and checkpoint import.

- `CityWalkerModel(ModelConfig, encoder_dim)`: the network on encoded frames (`citywalker.models.citywalker`).
- `Policy` / `load_policy(path)`: encoder + network for raw frames (`citywalker.models.policy`).
- `save_policy(path, model, EncoderConfig)`: write a checkpoint (`citywalker.models.checkpoint`).
- `import_official(path, out)`: convert a reference CityWalker checkpoint (`citywalker.models.import_official`).
"""

from citywalker.models.checkpoint import CheckpointError, EncoderConfig, PolicyConfig, read_checkpoint, save_policy
from citywalker.models.citywalker import CityWalkerModel, ModelConfig, ModelOutput
from citywalker.models.encoders import build_encoder
from citywalker.models.policy import Policy, load_policy

__all__ = [
    "CheckpointError",
    "CityWalkerModel",
    "EncoderConfig",
    "ModelConfig",
    "ModelOutput",
    "Policy",
    "PolicyConfig",
    "build_encoder",
    "load_policy",
    "read_checkpoint",
    "save_policy",
]
