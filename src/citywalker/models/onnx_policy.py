"""An exported policy (`citywalker export`, `citywalker.models.export`) run by ONNX Runtime, behind the same API
as `citywalker.models.policy.Policy`: `encoder(frames)`, `encode`, `predict_features`, `predict`, `spec`,
`config`. `citywalker.load_policy(FOLDER)` returns one, so the runtime, evaluation and benchmarks take either.

Inputs and outputs are torch tensors as for `Policy`; the preprocessing is the stored `Preprocessing`, carried out
by the same code the torch encoders use. ONNX Runtime runs with all graph optimisations on and
`threads` intra-op threads (default: torch's thread count, so `--threads` applies to both).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from citywalker.config import from_dict
from citywalker.errors import MissingDependencyError
from citywalker.models.checkpoint import PolicyConfig
from citywalker.models.citywalker import ModelOutput
from citywalker.models.encoders import preprocess as pp
from citywalker.models.onnx_format import ExportError, read_manifest
from citywalker.models.policy_api import Predicts


def _session(path: Path, threads: int):
    try:
        import onnxruntime as ort
    except ModuleNotFoundError:
        raise MissingDependencyError(
            "running an ONNX export needs onnxruntime (pip install 'citywalker[robot]')"
        ) from None
    if not path.is_file():
        raise ExportError(f"{path}: missing from the export folder")
    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


class OnnxEncoder:
    """The exported encoder: (B, 3, H, W) RGB in [0, 1] → (B, D) float32 features, like a `FrameEncoder`."""

    def __init__(self, folder: Path, manifest: dict, config: PolicyConfig, threads: int):
        self.folder = folder
        self.name, self.dim, self.key = config.encoder.name, config.encoder_dim, config.encoder_key
        self.prep = from_dict(pp.Preprocessing, manifest["preprocessing"], source=str(folder))
        self.input_size = tuple(manifest["input_size"])
        self.session = _session(folder / manifest["files"]["encoder"], threads)

    def preprocessing(self) -> pp.Preprocessing:
        return self.prep

    def __call__(self, frames: torch.Tensor) -> torch.Tensor:
        if frames.ndim != 4 or frames.shape[1] != 3:
            raise ValueError(f"{self.name}: expected frames (B, 3, H, W), got {tuple(frames.shape)}")
        x = pp.apply(frames.float().cpu(), self.prep)
        if tuple(x.shape[-2:]) != self.input_size:
            raise ExportError(
                f"{self.folder}: exported for a network input of {self.input_size[0]}×{self.input_size[1]}; frames "
                f"of {frames.shape[-2]}×{frames.shape[-1]} give {x.shape[-2]}×{x.shape[-1]} (re-export with --frame)"
            )
        (features,) = self.session.run(None, {"pixels": x.contiguous().numpy()})
        return torch.from_numpy(features)

    def eval(self) -> OnnxEncoder:
        return self


class OnnxPolicy(Predicts):
    """An export folder as a policy (see the module docstring).

    Attributes:
        config: the checkpoint's `PolicyConfig` (model size, encoder, spec) as exported.
        precision: `fp32` or `int8`.
        encoder: the `OnnxEncoder`.
    """

    device = torch.device("cpu")

    def __init__(self, folder: str | Path, threads: int | None = None):
        self.folder = Path(folder)
        manifest = read_manifest(self.folder)
        self.manifest = manifest
        self.config: PolicyConfig = from_dict(PolicyConfig, manifest["policy"], source=str(self.folder / "policy"))
        self.precision = manifest["precision"]
        threads = threads or torch.get_num_threads()
        self.encoder = OnnxEncoder(self.folder, manifest, self.config, threads)
        self.network = _session(self.folder / manifest["files"]["policy"], threads)

    @property
    def spec(self):
        return self.config.spec

    @property
    def encoder_key(self) -> str:
        """The trained encoder's key, with `-int8` for a quantised encoder: its features are not those of the
        cache, so evaluation encodes the frames with it."""
        key = self.config.encoder_key
        return key if self.precision == "fp32" else f"{key}-{self.precision}"

    def outputs(self, obs_features: torch.Tensor, coords: torch.Tensor) -> ModelOutput:
        """(B, C, D) encoded frames, (B, C + 1, 2) coords → the exported outputs as a `ModelOutput`, like
        `Policy.outputs`: the stop logits with a stop head; `future_features` is empty (B, 0, D), the export
        leaves that training signal out."""
        feeds = {
            "obs_features": np.ascontiguousarray(obs_features.detach().cpu().float().numpy()),
            "coords": np.ascontiguousarray(coords.detach().cpu().float().numpy()),
        }
        waypoints, logits, *stop = (torch.from_numpy(a) for a in self.network.run(None, feeds))
        none = obs_features.new_zeros(obs_features.shape[0], 0, obs_features.shape[-1])
        return ModelOutput(waypoints, logits, none, stop[0] if stop else None)

    def predict_features(self, obs_features: torch.Tensor, coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, C, D) encoded frames t−C+1 … t, (B, C + 1, 2) coords → waypoints (B, H, 2), arrival logits (B, 1)."""
        out = self.outputs(obs_features, coords)
        return out.waypoints, out.arrival_logits


def load_onnx_policy(folder: str | Path, threads: int | None = None) -> OnnxPolicy:
    """An export folder (`citywalker export`) as a policy run by ONNX Runtime."""
    return OnnxPolicy(folder, threads)


__all__ = ["OnnxEncoder", "OnnxPolicy", "load_onnx_policy"]
