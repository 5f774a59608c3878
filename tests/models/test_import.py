"""Importing reference CityWalker checkpoints: outputs equal an independent reference forward, strict key
accounting, the full-size layout, and refusal of files that are not such checkpoints (without running them)."""

from __future__ import annotations

import contextlib
import io
import pickle
import sys
from pathlib import Path

import pytest
import torch

import citywalker
from citywalker.cli import main
from citywalker.models.checkpoint import CheckpointError
from citywalker.models.citywalker import ModelConfig
from citywalker.models.import_official import OfficialCheckpointError, convert, read_official, to_transformers_names

sys.path.insert(0, str(Path(__file__).parent))
import reference_official as ref  # noqa: E402

OFFICIAL_NAMES = Path(__file__).resolve().parents[3] / "shared" / "reference" / "official_citywalker_state_dict.txt"


@pytest.fixture(scope="module")
def official(tmp_path_factory):
    """A random checkpoint in the reference layout: DINOv2 ViT-S/14 encoder, a 2-layer 384-wide, 4-head network."""
    g = torch.Generator().manual_seed(0)
    state = ref.official_state(g, dino_dim=384, dino_depth=12, depth=2, ff=256)
    path = tmp_path_factory.mktemp("official") / "citywalker_official.ckpt"
    ref.save_lightning(path, state, ref.hyper_parameters(heads=4, crop=(70, 126), resize=(70, 126)))
    return path, state


@pytest.fixture(scope="module")
def imported(official, tmp_path_factory):
    """The checkpoint converted once with `citywalker import-checkpoint`; (our file, what the command printed)."""
    path, _ = official
    out = tmp_path_factory.mktemp("ours") / "ours.ckpt"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["import-checkpoint", str(path), "--out", str(out)]) == 0
    return out, buf.getvalue()


def test_report_names_every_explained_tensor(official):
    path, state = official
    _, _, _, _, report = convert(*read_official(path), path)
    assert report.model == ModelConfig(width=384, depth=2, heads=4, ff_dim=256)
    assert report.encoder.name == "dinov2-small" and report.encoder.options["crop"] == [70, 126]
    assert set(report.explained) == {"mean", "std", "obs_encoder.*", "obs_encoder.mask_token", "predictor.sa_layer.*"}
    # every tensor accounted for: network + encoder (each fused qkv weight/bias became 3) + mean/std + stray layer
    stray = sum(k.startswith("predictor.sa_layer.") for k in state)
    assert stray == 12
    assert report.model_tensors + (report.encoder_tensors - 12 * 2 * 2) + 2 + stray == len(state)


def test_imported_policy_matches_the_reference_forward(official, imported):
    _, state = official
    out, printed = imported
    assert "predictor.sa_layer.*" in printed and str(out) in printed
    policy = citywalker.load_policy(out)
    g = torch.Generator().manual_seed(1)
    frames = torch.rand(2, 5, 3, 80, 140, generator=g)  # crop 70×126 out of 80×140 → 5×9 patches (non-square)
    coords = torch.randn(2, 6, 2, generator=g) * 3
    coords[:, 4] = 0.0
    wp, logits = policy.predict(frames, coords)
    with torch.no_grad():
        wp_ref, logits_ref = ref.reference_forward(state, frames, coords, (70, 126), dino_heads=6, heads=4)
    assert wp.abs().max() > 0.1  # not a degenerate comparison
    torch.testing.assert_close(wp, wp_ref, atol=1e-4, rtol=0)
    torch.testing.assert_close(logits, logits_ref, atol=1e-4, rtol=0)
    # the encoder features alone equal the reference ViT's class tokens
    x = (frames[:, 0] - ref.MEAN) / ref.STD
    cls = ref.dinov2_cls(state, x[..., 5:75, 7:133], heads=6)
    torch.testing.assert_close(policy.encoder(frames[:, 0]), cls, atol=1e-4, rtol=0)
    assert policy.config.source == "import:citywalker_official.ckpt"
    assert policy.config.training["model"]["decoder"]["num_heads"] == 4
    assert policy.encoder_key.startswith("dinov2-small-")


def test_damaged_encoder_weights_are_detected(imported, tmp_path):
    out, _ = imported
    raw = torch.load(out, weights_only=True)
    raw["state_dict"]["encoder.model.layernorm.bias"] += 1.0
    torch.save(raw, tmp_path / "damaged.ckpt")
    with pytest.raises(CheckpointError, match="do not match their digest"):
        citywalker.load_policy(tmp_path / "damaged.ckpt")


def test_full_size_layout_maps_exactly(require):
    """The official names and shapes (ViT-B/14 + 16 × 768) map onto our model and transformers' Dinov2Model."""
    require.path(OFFICIAL_NAMES)
    from transformers import Dinov2Config, Dinov2Model

    from citywalker.models.citywalker import CityWalkerModel
    from citywalker.models.encoders.dinov2 import ARCHITECTURES

    state = {}
    for line in OFFICIAL_NAMES.read_text().splitlines():
        if line and not line.startswith("#"):
            name, shape = line.split()
            state[name] = torch.empty(*[int(s) for s in shape.split("x")], device="meta")
    model_cfg, enc_cfg, head, dino, report = convert(state, None, Path("official.ckpt"))  # paper defaults
    assert model_cfg == ModelConfig()  # the paper's 16 × 768 × 8, ff 3072
    assert enc_cfg.name == "dinov2-base" and enc_cfg.options["crop"] == [350, 630] and enc_cfg.options["resize"] is None
    with torch.device("meta"):
        ours = CityWalkerModel(model_cfg, 768).state_dict()
        dinov2 = Dinov2Model(Dinov2Config(image_size=518, patch_size=14, **ARCHITECTURES["base"])).state_dict()
    assert {k: tuple(v.shape) for k, v in head.items()} == {k: tuple(v.shape) for k, v in ours.items()}
    mapped = to_transformers_names(dino, set(dinov2))
    assert {k: tuple(v.shape) for k, v in mapped.items()} == {k: tuple(v.shape) for k, v in dinov2.items()}
    stray = [k for k in state if k.startswith("predictor.sa_layer.")]
    n_used = len(head) + len([k for k in state if k.startswith("obs_encoder.")]) + len(stray) + 2
    assert n_used == len(state)  # every tensor used or explained
    assert report.model_tensors == len(head)


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/citywalker_import_pwned",))


def test_refuses_bad_files_without_running_them(official, tmp_path):
    path, state = official
    marker = Path("/tmp/citywalker_import_pwned")
    marker.unlink(missing_ok=True)
    evil = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {"model.predictor.x": torch.zeros(1)}, "hyper_parameters": _Evil()}, evil)
    with pytest.raises(OfficialCheckpointError, match=r"global .*system"):
        read_official(evil)
    other_class = type("Payload", (), {})
    other_class.__module__ = "__main__"
    sys.modules["__main__"].Payload = other_class
    try:
        torch.save({"state_dict": {"model.predictor.x": torch.zeros(1)}, "hyper_parameters": other_class()}, evil)
    finally:
        delattr(sys.modules["__main__"], "Payload")
    with pytest.raises(OfficialCheckpointError, match=r"global __main__\.Payload"):
        read_official(evil)
    raw_evil = tmp_path / "raw.ckpt"
    with open(raw_evil, "wb") as f:
        pickle.dump({"state_dict": _Evil()}, f)
    with pytest.raises(OfficialCheckpointError):
        read_official(raw_evil)
    assert not marker.exists()
    (tmp_path / "notes.txt").write_text("not a checkpoint")
    with pytest.raises(OfficialCheckpointError, match="not a PyTorch checkpoint"):
        read_official(tmp_path / "notes.txt")
    torch.save({"state_dict": {"model.backbone.w": torch.zeros(2)}}, tmp_path / "other.ckpt")
    with pytest.raises(OfficialCheckpointError, match="not a CityWalker checkpoint"):
        read_official(tmp_path / "other.ckpt")
    with pytest.raises(OfficialCheckpointError, match="no such file"):
        read_official(tmp_path / "missing.ckpt")


def test_strict_accounting_and_other_reference_models(official, tmp_path):
    _, state = official
    hp = ref.hyper_parameters(heads=4)
    plain = {k: vars(v) for k, v in hp.items()}
    extra = dict(state, **{"predictor.extra_head.weight": torch.zeros(3)})
    with pytest.raises(OfficialCheckpointError, match="unexpected.*extra_head"):
        convert(extra, None, Path("x.ckpt"))
    missing = {k: v for k, v in state.items() if k != "wp_predictor.bias"}
    with pytest.raises(OfficialCheckpointError, match="missing.*wp_predictor.bias"):
        convert(missing, None, Path("x.ckpt"))
    unknown_enc = dict(state, **{"obs_encoder.blocks.0.attn.rope": torch.zeros(2)})
    with pytest.raises(OfficialCheckpointError, match="unexplained encoder tensors"):
        convert(unknown_enc, None, Path("x.ckpt"))
    bad_norm = dict(state, mean=torch.zeros(1, 3, 1, 1))
    with pytest.raises(OfficialCheckpointError, match="not ImageNet"):
        convert(bad_norm, None, Path("x.ckpt"))
    plain["model"] = dict(vars(hp["model"]), type="urban_nav")
    with pytest.raises(OfficialCheckpointError, match="only the CityWalker model"):
        convert(state, {k: (v if isinstance(v, dict) else vars(v)) for k, v in plain.items()}, Path("x.ckpt"))


def test_finetune_an_imported_policy(imported, tmp_path):
    """Fine-tuning keeps the imported encoder (its weights travel in every checkpoint) and its key."""
    from citywalker.models.encoders import build_encoder
    from citywalker.training import train
    from citywalker.training.config import finetune_config

    out, _ = imported
    start = citywalker.load_policy(out)
    with pytest.raises(RuntimeError, match="live in a policy checkpoint"):  # by name: no weights, no features
        build_encoder("dinov2-small", **start.config.encoder.options)(torch.rand(1, 3, 70, 126))
    ft_yaml = tmp_path / "ft.yaml"
    ft_yaml.write_text(
        f"output_dir: {tmp_path / 'ft'}\nsynthetic: {{train: 32, val: 8, batch_size: 16}}\n"
        "optim: {lr: 5.0e-5}\ntrainer: {max_epochs: 1, logger: none}\n"
    )
    result = train(finetune_config(ft_yaml, out), init_from=out, progress=False)
    tuned = citywalker.load_policy(result.last_checkpoint)
    assert tuned.encoder_key == start.encoder_key and tuned.config.source == "train"
    frames = torch.rand(1, 3, 80, 140)
    torch.testing.assert_close(tuned.encoder(frames), start.encoder(frames))
    assert not torch.equal(tuned.model.wp_predictor.weight, start.model.wp_predictor.weight)
