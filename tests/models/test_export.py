"""ONNX export: ONNX Runtime against torch on the same inputs (waypoints and arrival logits ≤ 1e-4) for the tiny
encoder (also with a stop head: its logits), EfficientNet-Lite0 and the paper's DINOv2-B + 16 × 768 network
(random weights from its config); the manifest, the CLI, int8 quantisation and the errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import citywalker
from citywalker.cli import main
from citywalker.deploy.fusion import Pose
from citywalker.deploy.navigator import Navigator
from citywalker.models import CityWalkerModel, EncoderConfig, ModelConfig, save_policy
from citywalker.models.export import OPSET, export_onnx
from citywalker.models.onnx_format import MANIFEST, ExportError
from citywalker.spec import PolicySpec

TINY = ModelConfig(width=32, depth=1, heads=2, ff_dim=64)
CPU_SMALL = ModelConfig(width=256, depth=4, heads=4, ff_dim=1024)
PAPER_DINO = EncoderConfig("dinov2-base", {"weights": "random", "crop": [350, 630], "pos_embed": "hub"})


@pytest.fixture(autouse=True)
def onnx_stack(require):
    require.module("onnx")
    require.module("onnxruntime")


def _checkpoint(path, enc: EncoderConfig, model_cfg: ModelConfig, dim: int):
    torch.manual_seed(0)
    save_policy(path, CityWalkerModel(model_cfg, encoder_dim=dim), enc, spec=PolicySpec.reference())
    return path


def _parity(ckpt, out, frame_hw, batch=2, **kw) -> tuple[float, float]:
    """Max |torch − ONNX Runtime| of waypoints and arrival logits on random frames and coordinates."""
    export_onnx(ckpt, out, frame=frame_hw, **kw)
    ref, onnx = citywalker.load_policy(str(ckpt)), citywalker.load_policy(str(out))
    g = torch.Generator().manual_seed(1)
    frames = torch.rand(batch, 5, 3, *frame_hw, generator=g)
    coords = torch.randn(batch, 6, 2, generator=g) * 5
    (w0, a0), (w1, a1) = ref.predict(frames, coords), onnx.predict(frames, coords)
    assert w1.shape == w0.shape and a1.shape == a0.shape
    return float((w0 - w1).abs().max()), float((a0 - a1).abs().max())


def test_tiny_export_matches_torch_and_records_the_spec(tmp_path):
    ckpt = _checkpoint(tmp_path / "tiny.ckpt", EncoderConfig("tiny", {"dim": 32}), TINY, 32)
    out = tmp_path / "tiny-onnx"
    dw, da = _parity(ckpt, out, (72, 96), batch=3)
    assert dw <= 1e-4 and da <= 1e-4
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["opset"] == OPSET and manifest["precision"] == "fp32" and manifest["input_size"] == [64, 64]
    assert manifest["preprocessing"] == {
        "crop": None,
        "resize": [64, 64],
        "antialias": False,
        "mean": [0.5] * 3,
        "std": [1.0] * 3,
    }
    policy = citywalker.load_policy(str(out))
    assert policy.spec == citywalker.load_policy(str(ckpt)).spec
    # the runtime's navigator takes the exported policy as it takes the torch one
    nav = Navigator(policy, step_length=1.0)
    plan = nav.plan(0.0, np.zeros((72, 96, 3), np.uint8), Pose(0.0, 0.0, 0.0, 0.0), np.array([0.0, 20.0]))
    assert plan.waypoints.shape == (5, 2) and 0.0 <= plan.arrival_prob <= 1.0


def test_stop_head_is_exported_and_stops_the_navigator(tmp_path):
    model_cfg = ModelConfig(width=32, depth=1, heads=2, ff_dim=64, stop_head=True)
    ckpt = _checkpoint(tmp_path / "stop.ckpt", EncoderConfig("tiny", {"dim": 32}), model_cfg, 32)
    export_onnx(ckpt, tmp_path / "stop-onnx", frame=(72, 96))
    ref, onnx = citywalker.load_policy(str(ckpt)), citywalker.load_policy(str(tmp_path / "stop-onnx"))
    obs, coords = torch.randn(3, 5, 32, generator=torch.Generator().manual_seed(2)), torch.randn(3, 6, 2)
    a, b = ref.outputs(obs, coords), onnx.outputs(obs, coords)
    assert b.stop_logits is not None and b.stop_logits.shape == (3, 1)
    assert float((a.stop_logits - b.stop_logits).abs().max()) <= 1e-4
    assert float((a.waypoints - b.waypoints).abs().max()) <= 1e-4
    # a threshold below the stop probability: the exported policy's plan stands like the torch one's
    frame, pose, goal = np.zeros((72, 96, 3), np.uint8), Pose(0.0, 0.0, 0.0, 0.0), np.array([0.0, 20.0])
    plans = [Navigator(p, step_length=1.0, stop_threshold=0.0).plan(0.0, frame, pose, goal) for p in (ref, onnx)]
    assert all(np.allclose(p.waypoints, 0.0) and p.stop_prob is not None for p in plans)
    assert abs(plans[0].stop_prob - plans[1].stop_prob) <= 1e-4


@pytest.mark.parametrize(
    "encoder, dim",
    [("efficientnet-lite0", 1280), ("efficientnet-lite0-mid", 2016), ("efficientnet-lite0-mid-colours", 2208)],
)
def test_efficientnet_lite0_export_matches_torch(tmp_path, encoder, dim):
    """The plain head, the demo's grid-pooled block 10 (`mid`: its cells exported as fixed slices) and the same
    with the signal colours of the input."""
    ckpt = _checkpoint(tmp_path / "lite.ckpt", EncoderConfig(encoder), CPU_SMALL, dim)
    dw, da = _parity(ckpt, tmp_path / "lite-onnx", (240, 320))
    assert dw <= 1e-4 and da <= 1e-4


@pytest.mark.slow
def test_paper_configuration_dinov2_base_export_matches_torch(tmp_path):
    ckpt = _checkpoint(tmp_path / "paper.ckpt", PAPER_DINO, ModelConfig(), 768)
    dw, da = _parity(ckpt, tmp_path / "paper-onnx", (360, 640), batch=1)
    assert dw <= 1e-4 and da <= 1e-4


def test_int8_export_runs_and_keeps_its_features_apart(tmp_path):
    ckpt = _checkpoint(tmp_path / "tiny.ckpt", EncoderConfig("tiny", {"dim": 32}), TINY, 32)
    out = tmp_path / "tiny-int8"
    assert (
        main(["export", str(ckpt), "--format", "onnx", "--out", str(out), "--quantize", "int8", "--frame", "64", "64"])
        == 0
    )
    policy = citywalker.load_policy(str(out))
    assert policy.precision == "int8" and policy.encoder_key.endswith("-int8")
    import onnx

    ops = {n.op_type for n in onnx.load(str(out / "policy.onnx")).graph.node}
    assert {"DynamicQuantizeLinear", "MatMulInteger"} <= ops or "DynamicQuantizeMatMul" in ops
    ref = citywalker.load_policy(str(ckpt))
    frames, coords = torch.rand(2, 5, 3, 64, 64), torch.randn(2, 6, 2)
    (w0, _), (w1, _) = ref.predict(frames, coords), policy.predict(frames, coords)
    # random weights say nothing about accuracy (bench/policy_latency.py measures the MAOE of a trained model);
    # the quantised graph must still compute the same function, roughly
    assert torch.isfinite(w1).all() and np.corrcoef(w0.reshape(-1), w1.reshape(-1))[0, 1] > 0.95


def test_export_errors_name_the_folder(tmp_path, capsys):
    ckpt = _checkpoint(tmp_path / "tiny.ckpt", EncoderConfig("tiny", {"dim": 32}), TINY, 32)
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    assert main(["export", str(ckpt), "--out", str(busy)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("citywalker export:") and str(busy) in err and len(err.splitlines()) == 1
    assert (busy / "notes.txt").read_text() == "mine"
    with pytest.raises(ExportError, match="not an ONNX export"):
        citywalker.load_policy(str(busy))
    # an export is made for one network input size: frames that give another are refused, not resampled
    out = tmp_path / "lite"
    export_onnx(
        _checkpoint(tmp_path / "lite.ckpt", EncoderConfig("efficientnet-lite0", {"resize": None}), TINY, 1280), out
    )
    with pytest.raises(ExportError, match="re-export with --frame"):
        citywalker.load_policy(str(out)).predict(torch.rand(1, 5, 3, 100, 120), torch.zeros(1, 6, 2))


def test_export_refuses_a_goal_image_family(tmp_path, capsys):
    from citywalker.config import to_dict
    from citywalker.models.baselines.families import GNMFamily
    from citywalker.models.baselines.gnm import GNMConfig
    from citywalker.models.checkpoint import save_family_policy

    fam = GNMFamily(GNMConfig())
    ckpt = tmp_path / "gnm.ckpt"
    save_family_policy(ckpt, "gnm", fam.build_network(), to_dict(fam.cfg), spec=fam.spec())
    assert main(["export", str(ckpt), "--out", str(tmp_path / "gnm")]) == 2
    err = capsys.readouterr().err.strip()
    assert str(ckpt) in err and "'gnm'" in err and len(err.splitlines()) == 1
