"""Policy checkpoints: save → load round trip, raw frames vs encoded frames, and clear errors for bad files."""

from __future__ import annotations

import pickle

import pytest
import torch

import citywalker
from citywalker.models import CheckpointError, CityWalkerModel, EncoderConfig, ModelConfig, save_policy
from citywalker.models.checkpoint import VERSION
from citywalker.models.encoders import build_encoder
from citywalker.spec import PolicySpec

TINY = ModelConfig(width=32, depth=1, heads=2, ff_dim=64)
ENC = EncoderConfig(name="tiny", options={"dim": 32})


@pytest.fixture()
def tiny_ckpt(tmp_path):
    torch.manual_seed(0)
    model = CityWalkerModel(TINY, encoder_dim=32)
    path = tmp_path / "tiny.ckpt"
    save_policy(path, model, ENC, spec=PolicySpec.reference())
    return path, model.eval()


def test_round_trip_and_predict(tiny_ckpt):
    path, model = tiny_ckpt
    policy = citywalker.load_policy(str(path))
    assert policy.encoder_key == build_encoder("tiny", dim=32).key
    assert policy.config.model == TINY and policy.config.encoder == ENC
    frames, coords = torch.rand(2, 5, 3, 48, 80), torch.randn(2, 6, 2)
    wp, logits = policy.predict(frames, coords)
    assert wp.shape == (2, 5, 2) and logits.shape == (2, 1)
    # the same as encoding each frame separately and running the saved network on the features
    enc = build_encoder("tiny", dim=32)
    feats = torch.stack([enc(frames[:, i]) for i in range(5)], 1)
    out = model(feats, coords)
    torch.testing.assert_close(wp, out.waypoints)
    torch.testing.assert_close(logits, out.arrival_logits)
    torch.testing.assert_close(policy.predict_features(feats, coords)[0], wp)
    policy.train()
    assert not policy.model.training  # a policy never runs dropout


def test_embedded_encoder_weights_are_restored(tmp_path):
    enc = build_encoder("tiny", dim=32)
    with torch.no_grad():
        enc.conv1.weight.mul_(2.0)  # weights that a rebuild by name would not reproduce
    model = CityWalkerModel(TINY, encoder_dim=32)
    save_policy(
        tmp_path / "e.ckpt", model, ENC, spec=PolicySpec.reference(), encoder_module=enc, embed_encoder_weights=True
    )
    policy = citywalker.load_policy(tmp_path / "e.ckpt")
    torch.testing.assert_close(policy.encoder.conv1.weight, enc.conv1.weight)


def test_encoder_key_mismatch_is_refused(tiny_ckpt, tmp_path):
    path, _ = tiny_ckpt
    raw = torch.load(path, weights_only=True)
    raw["citywalker"]["policy"]["encoder"]["options"]["seed"] = 7  # same name, other weights
    torch.save(raw, tmp_path / "other.ckpt")
    with pytest.raises(CheckpointError, match="trained on features of encoder"):
        citywalker.load_policy(tmp_path / "other.ckpt")


class _Evil:
    def __reduce__(self):
        import os

        return (os.system, ("touch /tmp/citywalker_pwned",))


def test_bad_files_give_clear_errors(tmp_path, tiny_ckpt):
    with pytest.raises(CheckpointError, match="no such file"):
        citywalker.load_policy(tmp_path / "missing.ckpt")
    (tmp_path / "text.ckpt").write_text("hello")
    with pytest.raises(CheckpointError, match="not a citywalker policy checkpoint"):
        citywalker.load_policy(tmp_path / "text.ckpt")
    evil = tmp_path / "evil.ckpt"
    with open(evil, "wb") as f:
        pickle.dump({"state_dict": _Evil()}, f)
    with pytest.raises(CheckpointError):
        citywalker.load_policy(evil)
    torch.save({"state_dict": {"model.obs_encoder.cls_token": torch.zeros(1)}}, tmp_path / "official.ckpt")
    with pytest.raises(CheckpointError, match="import-checkpoint"):
        citywalker.load_policy(tmp_path / "official.ckpt")
    torch.save({"state_dict": {"net.w": torch.zeros(1)}}, tmp_path / "other_model.ckpt")
    with pytest.raises(CheckpointError, match="no 'citywalker' entry"):
        citywalker.load_policy(tmp_path / "other_model.ckpt")
    path, _ = tiny_ckpt
    raw = torch.load(path, weights_only=True)
    raw["citywalker"]["version"] = 99
    torch.save(raw, tmp_path / "future.ckpt")
    with pytest.raises(CheckpointError, match="version 99"):
        citywalker.load_policy(tmp_path / "future.ckpt")
    raw["citywalker"]["version"] = VERSION
    raw["state_dict"]["model.wp_predictor.weight"] = torch.zeros(3, 3)
    torch.save(raw, tmp_path / "shape.ckpt")
    with pytest.raises(CheckpointError, match="do not fit"):
        citywalker.load_policy(tmp_path / "shape.ckpt")


def test_a_spec_field_missing_is_named_and_version_1_migrates(tiny_ckpt, tmp_path):
    import copy

    path, _ = tiny_ckpt
    raw = torch.load(path, weights_only=True)
    gone = copy.deepcopy(raw)
    del gone["citywalker"]["policy"]["spec"]["label_rate_hz"]
    torch.save(gone, tmp_path / "gone.ckpt")
    with pytest.raises(CheckpointError, match=r"missing key\(s\) \['label_rate_hz'\] for PolicySpec"):
        citywalker.load_policy(tmp_path / "gone.ckpt")
    old = copy.deepcopy(raw)  # a checkpoint as version 1 wrote it: no spec
    old["citywalker"]["version"] = 1
    del old["citywalker"]["policy"]["spec"]
    torch.save(old, tmp_path / "v1.ckpt")
    with pytest.raises(CheckpointError, match="migrate-checkpoint"):
        citywalker.load_policy(tmp_path / "v1.ckpt")
    from citywalker.cli import main

    assert main(["migrate-checkpoint", str(tmp_path / "v1.ckpt"), "--out", str(tmp_path / "v2.ckpt")]) == 2  # rate?
    assert (
        main(["migrate-checkpoint", str(tmp_path / "v1.ckpt"), "--out", str(tmp_path / "v2.ckpt"), "--label-rate", "2"])
        == 0
    )
    migrated = citywalker.load_policy(tmp_path / "v2.ckpt")
    assert migrated.spec.label_rate_hz == 2.0 and migrated.spec.context == 5 and migrated.spec.step_stats is None
    for k, v in citywalker.load_policy(path).model.state_dict().items():
        torch.testing.assert_close(migrated.model.state_dict()[k], v)
