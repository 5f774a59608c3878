"""The feature cache: rows per pose row, resume, a new key for a new crop, and the commands."""

from __future__ import annotations

import json

import numpy as np
import pytest

from citywalker.cli import main
from citywalker.dataset.format import Dataset
from citywalker.features import cache_features
from citywalker.models.encoders import build_encoder
from citywalker.trajectory import Trajectory


@pytest.fixture
def clips_dataset(make_dataset, paths, tmp_path):
    frames = paths.write_video(tmp_path / "v.mp4", n_frames=400)
    t, xz, h = paths.l_path(total_s=12)
    poses = paths.upright_poses(xz, h)
    clips = {f"v_{i:03d}": Trajectory(t + 13.0 * i, poses) for i in range(3)}
    return Dataset(make_dataset(clips, source=str(tmp_path / "v.mp4"))), frames


def test_cache_rows_resume_and_encoder_json(clips_dataset, pyav_frames):
    ds, frames = clips_dataset
    s1 = cache_features(ds, "tiny", {"dim": 6}, batch_size=5, progress=False)
    assert s1.encoded == ["v_000", "v_001", "v_002"] and s1.skipped == [] and s1.frames == 3 * 61
    enc = build_encoder("tiny", dim=6)
    info = json.loads((ds.root / "features" / enc.key / "encoder.json").read_text())
    assert info["key"] == enc.key and info["dim"] == 6 and info["describe"] == enc.describe()
    # row k of clip i is the frame shown at 13 i + 0.2 k s = video frame 130 i + 2 k
    feats = ds.features(enc.key, "v_001")
    assert feats.dtype == np.float16 and feats.shape == (61, 6)
    import torch

    decoded = np.stack(list(pyav_frames(ds.root.parent / "v.mp4", [13.0, 13.2, 25.0])))
    assert np.abs(decoded.astype(int) - frames[[130, 132, 250]]).max() < 8  # the video's own frames
    want = enc(torch.from_numpy(decoded).permute(0, 3, 1, 2).float() / 255.0).numpy()
    np.testing.assert_allclose(feats[[0, 1, 60]].astype(np.float32), want, rtol=2e-3, atol=2e-3)
    other = enc(
        torch.from_numpy(np.stack(list(pyav_frames(ds.root.parent / "v.mp4", [13.4])))).permute(0, 3, 1, 2).float()
        / 255.0
    ).numpy()
    assert np.abs(feats[1].astype(np.float32) - other[0]).max() > 1e-2  # neighbouring frames are told apart
    # resume: done clips are skipped; a missing or short file is redone
    (ds.root / "features" / enc.key / "v_002.npy").unlink()
    np.save(ds.root / "features" / enc.key / "v_000.npy", np.zeros((3, 6), np.float16))
    s2 = cache_features(ds, "tiny", {"dim": 6}, progress=False)
    assert s2.encoded == ["v_000", "v_002"] and s2.skipped == ["v_001"]
    assert ds.features(enc.key, "v_000").shape == (61, 6)
    assert cache_features(ds, "tiny", {"dim": 6}, progress=False).encoded == []


def test_changed_crop_is_a_new_cache(clips_dataset, pyav_frames):
    ds, _ = clips_dataset
    a = cache_features(ds, "efficientnet-lite0", {"resize": (32, 32)}, clips=["v_000"], progress=False)
    b = cache_features(
        ds, "efficientnet-lite0", {"resize": (32, 32), "crop": (40, 40)}, clips=["v_000"], progress=False
    )
    assert a.key != b.key and b.encoded == ["v_000"]  # nothing reused from the uncropped cache
    fa, fb = ds.features(a.key, "v_000"), ds.features(b.key, "v_000")
    assert fa.shape == fb.shape == (61, 1280) and not np.array_equal(fa, fb)


def test_failed_clip_is_reported_and_others_finish(clips_dataset, pyav_frames, monkeypatch):
    ds, _ = clips_dataset
    import citywalker.features.job as features

    real = features.read_frames

    def flaky(source, times, size=None):
        if times[0] > 17:
            raise ValueError("truncated file")
        return real(source, times, size)

    monkeypatch.setattr(features, "read_frames", flaky)
    s = cache_features(ds, "tiny", progress=False)
    assert s.encoded == ["v_000", "v_001"] and list(s.failed) == ["v_002"] and "truncated" in s.failed["v_002"]


def test_commands(clips_dataset, pyav_frames, capsys):
    ds, _ = clips_dataset
    assert main(["features", str(ds.root), "--encoder", "tiny", "--batch-size", "8"]) == 0
    out = capsys.readouterr().out.strip().splitlines()[-1]
    assert out.startswith("features: 3 clips encoded, 0 already done, 0 failed; 183 frames")
    assert main(["features", str(ds.root), "--encoder", "tiny", "--crop", "10", "10"]) == 2
    assert "tiny: unknown key(s) ['crop']" in capsys.readouterr().err
    assert main(["features", str(ds.root), "--encoder", "nope"]) == 2
    assert main(["features", str(ds.root), "--encoder", "tiny", "--engine", "ray"]) in (0, 2)
    # eval sets: only splits with clips; drawn once, kept on a second run, refused with another seed
    draw = ["eval-sets", str(ds.root), "--splits", "train"]
    draw += ["--set", "stride=1", "--set", "arrived_steps=[1,2]", "--set", "target_steps=[3,4]"]
    for says in ("train: ", "(kept)"):  # the first run draws the set, the second finds it stored
        assert main(draw) == 0
        assert says in capsys.readouterr().out
    assert main(["eval-sets", str(ds.root), "--splits", "train", "--seed", "3"]) == 2
    assert "seed" in capsys.readouterr().err
    assert main(["eval-sets", str(ds.root), "--splits", "val"]) == 1


def test_ray_engine_driver_with_a_stand_in_ray(clips_dataset, pyav_frames, monkeypatch):
    """The Ray path's driver logic (tasks per clip, results, failures) against a synchronous stand-in for Ray."""
    import sys
    import types

    calls = {"init": 0}

    class Ref:
        def __init__(self, value):
            self.value = value

    def remote(fn):
        return types.SimpleNamespace(remote=lambda *a: Ref(fn(*a)))

    fake = types.SimpleNamespace(
        remote=remote,
        is_initialized=lambda: calls["init"] > 0,
        init=lambda **kw: calls.__setitem__("init", calls["init"] + 1),
        wait=lambda refs, num_returns=1: (refs[:num_returns], refs[num_returns:]),
        get=lambda ref: ref.value,
    )
    monkeypatch.setitem(sys.modules, "ray", fake)
    ds, _ = clips_dataset
    s = cache_features(ds, "tiny", engine="ray", progress=False)
    assert calls["init"] == 1 and sorted(s.encoded) == ["v_000", "v_001", "v_002"] and s.frames == 183
    local = cache_features(ds, "tiny", clips=["v_001"], progress=False)
    assert local.skipped == ["v_001"]  # the Ray run's files are whole
