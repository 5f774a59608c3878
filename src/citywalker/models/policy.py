"""A ready-to-run policy: the encoder and the network together, for users' scripts, evaluation and deployment.

    >>> import citywalker
    >>> policy = citywalker.load_policy("model.ckpt")                         # doctest: +SKIP
    >>> waypoints, arrival_logits = policy.predict(frames, coords)            # doctest: +SKIP

`predict(frames (B, C, 3, H, W) RGB in [0, 1], coords (B, C + 1, 2))` → waypoints (B, H, 2), arrival logits
(B, 1), with C = context and H = horizon of the checkpoint's `spec` (5 and 5). coords: the C past positions
t−C+1 … t (the last is (0, 0)) and the target, agent frame (x right, y forward), step units; waypoints t+1 … t+H
in the same frame and units. `predict_features` takes already-encoded frames (B, C, D) instead — what a runtime
with a rolling cache of encoded frames calls, encoding only the newest frame. `policy.spec` says what the units
mean (label rate, target range, step statistics). `load_policy(FOLDER)` reads an ONNX export
(`citywalker export`) instead and returns an `OnnxPolicy` with the same API (`citywalker.models.onnx_policy`).
"""

from __future__ import annotations

from pathlib import Path

import torch

from citywalker.models.checkpoint import CheckpointError, PolicyConfig, build_model, read_checkpoint, tensor_digest
from citywalker.models.citywalker import CityWalkerModel, ModelOutput
from citywalker.models.encoders.base import FrameEncoder
from citywalker.models.frozen import FrozenPolicy
from citywalker.models.policy_api import Predicts


class Policy(Predicts, FrozenPolicy):
    """Encoder + network, in eval mode, no gradients.

    Attributes:
        model: the `CityWalkerModel`.
        encoder: the frozen `FrameEncoder` whose features the model was trained on.
        encoder_key: that encoder's key (names weights + preprocessing; the feature-cache folder name).
        config: the checkpoint's `PolicyConfig` (model size, encoder, training config, provenance).
    """

    def __init__(self, model: CityWalkerModel, encoder: FrameEncoder, config: PolicyConfig):
        super().__init__(config)
        if encoder.dim != model.encoder_dim:
            raise ValueError(
                f"encoder {encoder.name} gives {encoder.dim}-d features, the model takes {model.encoder_dim}"
            )
        self.model = model.eval()
        self.encoder = encoder.eval()
        self.freeze()

    @property
    def encoder_key(self) -> str:
        return self.config.encoder_key

    @torch.no_grad()
    def outputs(self, obs_features: torch.Tensor, coords: torch.Tensor) -> ModelOutput:
        """(B, 5, D) encoded frames t−4 … t, (B, 6, 2) coords → every output of the network (`ModelOutput`: also
        the stop logits of a model with a stop head)."""
        dev = self.device
        return self.model(obs_features.to(dev, torch.float32), coords.to(dev, torch.float32))

    @torch.no_grad()
    def predict_features(self, obs_features: torch.Tensor, coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 5, D) encoded frames t−4 … t, (B, 6, 2) coords → waypoints (B, 5, 2), arrival logits (B, 1)."""
        out = self.outputs(obs_features, coords)
        return out.waypoints, out.arrival_logits


def _load_goal_image_policy(ckpt, path):
    from citywalker.errors import CitywalkerError
    from citywalker.models.baselines.policy import GoalImagePolicy
    from citywalker.models.families import goal_image_family

    try:
        family = goal_image_family(ckpt.config.family, ckpt.config.network)
    except (CitywalkerError, ValueError, TypeError) as e:
        raise CheckpointError(f"{path}: family {ckpt.config.family!r} with {ckpt.config.network}: {e}") from None
    network = family.build_network()
    try:
        network.load_state_dict(ckpt.model_state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(
            f"{path}: weights do not fit the stored {family.name} config: {str(e).splitlines()[0]}"
        ) from None
    return GoalImagePolicy(network, family, ckpt.config)


def _build_encoder(enc_cfg, state: dict[str, torch.Tensor] | None, path) -> FrameEncoder:
    """Build the encoder; with stored weights, as an architecture on the meta device filled from them (no
    random initialisation, no download)."""
    try:
        if state is None:
            return enc_cfg.build()
        try:
            with torch.device("meta"):
                encoder = enc_cfg.build()
            encoder.load_state_dict(state, strict=True, assign=True)
            if not any(t.is_meta for t in [*encoder.parameters(), *encoder.buffers()]):
                return encoder.eval().requires_grad_(False)
        except (RuntimeError, NotImplementedError, TypeError):
            pass  # an encoder that cannot be built as an empty architecture: build it normally
        encoder = enc_cfg.build()
    except (KeyError, TypeError, ValueError, ImportError, OSError, RuntimeError) as e:
        raise CheckpointError(f"{path}: cannot build encoder {enc_cfg.name!r} with {enc_cfg.options}: {e}") from e
    try:
        encoder.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise CheckpointError(f"{path}: stored encoder weights do not fit {enc_cfg.name!r}: {e}") from None
    return encoder


def load_policy(path: str | Path, device: str | torch.device = "cpu"):
    """Load a policy checkpoint (from `citywalker train`, `save_policy` or `citywalker import-checkpoint`), or an
    ONNX export folder (`citywalker export`; run by ONNX Runtime on the CPU, `device` must be `cpu`).

    CityWalker: a `Policy`; the encoder is rebuilt from the stored name and options (and stored weights, when the
    checkpoint carries them) and must have the key the model was trained with; otherwise a `CheckpointError` says
    what differs. GNM / ViNT / NoMaD (`PolicyConfig.family`): a `GoalImagePolicy` around the reference network.
    """
    if Path(path).is_dir():
        from citywalker.models.onnx_policy import load_onnx_policy

        if torch.device(device).type != "cpu":
            raise CheckpointError(f"{path}: an ONNX export runs on the CPU here, not on {device}")
        return load_onnx_policy(path)
    ckpt = read_checkpoint(path)
    if ckpt.config.family != "citywalker":
        return _load_goal_image_policy(ckpt, path).to(device)
    model = build_model(ckpt, source=str(path))
    enc_cfg = ckpt.config.encoder
    weights = str(enc_cfg.options.get("weights", ""))
    if weights.startswith("checkpoint:"):
        if ckpt.encoder_state is None:
            raise CheckpointError(f"{path}: encoder weights {weights!r} should be stored in the file but are not")
        if tensor_digest(ckpt.encoder_state) != weights[len("checkpoint:") :]:
            raise CheckpointError(f"{path}: the stored encoder weights do not match their digest ({weights}): damaged")
    encoder = _build_encoder(enc_cfg, ckpt.encoder_state, path)
    if ckpt.config.encoder_key and encoder.key != ckpt.config.encoder_key:
        raise CheckpointError(
            f"{path}: the model was trained on features of encoder {ckpt.config.encoder_key}, but "
            f"{enc_cfg.name!r} with options {enc_cfg.options} now builds {encoder.key} (other weights or "
            "preprocessing); its outputs would not be comparable"
        )
    return Policy(model, encoder, ckpt.config).to(device)
