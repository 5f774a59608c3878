"""Export a policy checkpoint as ONNX: the encoder and the network as two graphs, their preprocessing and config
beside them, so that ONNX Runtime runs the policy (`citywalker.models.onnx_policy`) and other runtimes can too.

    citywalker export model.ckpt --format onnx --out model-onnx/ [--quantize int8]

The folder:
```
encoder.onnx           pixels (B, 3, h, w) float32, the network input after preprocessing → features (B, D)
policy.onnx            obs_features (B, C, D), coords (B, C + 1, 2) → waypoints (B, H, 2), arrival_logits (B, 1)
                       and, for a model with a stop head (`ModelConfig.stop_head`), stop_logits (B, 1)
citywalker-onnx.json   format, opset, precision, the checkpoint's PolicyConfig (its spec: label rate, context,
                       horizon, target range, units), the preprocessing (crop, resize, mean, std), the frame size
                       the export was made for and the network input size it gives, the checkpoint's digest
```
The batch is dynamic; the encoder's input size is fixed (DINOv2 resamples its position embeddings for one size):
the frame size (`frame`, default 360×640) and the preprocessing decide it, and a runner refuses frames that give
another. Graphs are traced with torch's TorchScript-based exporter at opset 17. `quantize="int8"` rewrites both
graphs with ONNX Runtime's dynamic quantisation of the MatMul/Gemm weights (int8, per output channel; activations
quantised on the fly), which is what makes a CPU faster; the manifest says which precision the folder holds.
Files are renamed into place and the manifest is written last, so a folder with a manifest is whole.
"""

from __future__ import annotations

import logging
import math
import tempfile
import warnings
from pathlib import Path
from typing import Any, Literal

import torch
from torch import nn

from citywalker.atomic import atomic_path, atomic_write_json
from citywalker.config import to_dict
from citywalker.errors import MissingDependencyError
from citywalker.models.checkpoint import PolicyConfig
from citywalker.models.onnx_format import FILES, FORMAT, MANIFEST, VERSION, ExportError
from citywalker.provenance import code_version, file_digest

OPSET = 17
DEFAULT_FRAME = (360, 640)
PRECISIONS = ("fp32", "int8")


class _Network(nn.Module):
    """The network's run-time outputs: waypoints, arrival logits and, with a stop head, the stop logits (the
    hallucinated future features are a training signal only)."""

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def forward(self, obs_features: torch.Tensor, coords: torch.Tensor) -> tuple[torch.Tensor, ...]:
        out = self.model(obs_features, coords)
        stop = () if out.stop_logits is None else (out.stop_logits,)
        return out.waypoints, out.arrival_logits, *stop


def _atan2(g, y, x):
    """ONNX for torch.atan2 that agrees at the origin (0, not NaN) and on the negative x axis (+π for y = +0):
    torch's own export divides 0 by 0 and puts y = 0 in the lower half-plane."""
    zero, one, pi = (g.op("Constant", value_t=torch.tensor(v, dtype=torch.float32)) for v in (0.0, 1.0, math.pi))
    origin = g.op("And", g.op("Equal", x, zero), g.op("Equal", y, zero))
    x = g.op("Where", origin, one, x)
    atan = g.op("Atan", g.op("Div", y, x))
    upper = g.op("Where", g.op("GreaterOrEqual", y, zero), g.op("Add", atan, pi), g.op("Sub", atan, pi))
    return g.op("Where", g.op("Less", x, zero), upper, atan)


def _trace(module: nn.Module, args: tuple, path: Path, inputs: list[str], outputs: list[str]) -> None:
    batch = {name: {0: "batch"} for name in inputs + outputs}
    torch.onnx.register_custom_op_symbolic("aten::atan2", _atan2, OPSET)
    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)  # the fused transformer-layer kernel has no ONNX form
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # tracer warnings about shape checks that are constant at a fixed size
            torch.onnx.export(
                module.eval(),
                args,
                str(path),
                input_names=inputs,
                output_names=outputs,
                dynamic_axes=batch,
                opset_version=OPSET,
                dynamo=False,
            )
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)


def quantize_int8(src: Path, dst: Path) -> None:
    """ONNX Runtime's dynamic int8 quantisation of `src`'s MatMul / Gemm weights (per channel) into `dst`."""
    try:
        from onnxruntime.quantization import QuantType, quantize_dynamic
    except ModuleNotFoundError:
        raise MissingDependencyError("int8 quantisation needs onnxruntime (pip install 'citywalker[robot]')") from None
    root = logging.getLogger()
    level = root.level
    root.setLevel(logging.ERROR)  # it logs advice to pre-process the graph as a warning on every call
    try:
        quantize_dynamic(
            str(src),
            str(dst),
            weight_type=QuantType.QInt8,
            per_channel=True,
            # 7-bit weights: without VNNI, x86's u8·s8 multiply-add saturates its 16-bit sums, which cost a
            # trained policy 16° of MAOE with 8-bit weights (bench/policy_latency.py --maoe-checkpoint)
            reduce_range=True,
            op_types_to_quantize=["MatMul", "Gemm"],
            extra_options={"DefaultTensorType": 1},  # float, for nodes shape inference leaves untyped
        )
    finally:
        root.setLevel(level)


def _check_out(out: Path) -> None:
    """`out` must be new, or hold nothing but an earlier (perhaps interrupted) export, which is replaced."""
    ours = {MANIFEST, *FILES.values()}
    if out.exists() and (
        not out.is_dir() or any(p.name not in ours and not p.name.startswith(".") for p in out.iterdir())
    ):
        raise ExportError(f"{out}: holds other files than an ONNX export; choose another --out")


def export_onnx(
    checkpoint: str | Path,
    out: str | Path,
    frame: tuple[int, int] = DEFAULT_FRAME,
    quantize: Literal["fp32", "int8"] = "fp32",
) -> dict[str, Any]:
    """Write `checkpoint`'s policy as ONNX into the folder `out` (see the module docstring); returns the manifest.

    `frame` is the (height, width) of the camera frames the policy will see; with the encoder's crop and resize it
    fixes the encoder graph's input size."""
    from citywalker.models.policy import load_policy

    if quantize not in PRECISIONS:
        raise ExportError(f"quantize must be one of {PRECISIONS}, got {quantize!r}")
    try:
        import onnx  # noqa: F401  (the exporter writes through it)
    except ModuleNotFoundError:
        raise MissingDependencyError(
            "ONNX export needs onnx and onnxruntime (pip install 'citywalker[robot]')"
        ) from None
    out = Path(out)
    _check_out(out)
    policy = load_policy(checkpoint)
    cfg: PolicyConfig = policy.config
    if cfg.family != "citywalker":
        raise ExportError(f"{checkpoint}: ONNX export covers CityWalker policies, not {cfg.family!r}")
    try:
        prep = policy.encoder.preprocessing()
    except NotImplementedError as e:
        raise ExportError(f"{checkpoint}: encoder {cfg.encoder.name!r} cannot be exported ({e})") from None
    size = prep.input_size((int(frame[0]), int(frame[1])))
    spec = cfg.spec
    pixels = torch.rand(1, 3, *size)
    obs = torch.randn(1, spec.context, cfg.encoder_dim)
    coords = torch.randn(1, spec.context + 1, 2)
    out.mkdir(parents=True, exist_ok=True)
    (out / MANIFEST).unlink(missing_ok=True)  # the folder is incomplete until the new manifest is written
    with tempfile.TemporaryDirectory(dir=out, prefix=".export-") as tmp:
        work = Path(tmp)
        graphs = {
            "encoder": (policy.encoder.export_module(size), (pixels,), ["pixels"], ["features"]),
            "policy": (
                _Network(policy.model),
                (obs, coords),
                ["obs_features", "coords"],
                ["waypoints", "arrival_logits", *(["stop_logits"] if cfg.model.stop_head else [])],
            ),
        }
        for part, (module, args, inputs, outputs) in graphs.items():
            fp32 = work / FILES[part]
            _trace(module, args, fp32, inputs, outputs)
            with atomic_path(out / FILES[part]) as dst:
                if quantize == "int8":
                    quantize_int8(fp32, dst)
                else:
                    fp32.replace(dst)
    manifest = {
        "format": FORMAT,
        "version": VERSION,
        "opset": OPSET,
        "precision": quantize,
        "files": dict(FILES),
        "frame": [int(frame[0]), int(frame[1])],
        "input_size": list(size),
        "preprocessing": to_dict(prep),
        "policy": to_dict(cfg),
        "checkpoint": {"name": Path(checkpoint).name, "digest": file_digest(checkpoint)},
        "exported_by": code_version(),
        "torch": torch.__version__,
    }
    atomic_write_json(out / MANIFEST, manifest)
    return manifest


__all__ = ["DEFAULT_FRAME", "OPSET", "PRECISIONS", "export_onnx", "quantize_int8"]
