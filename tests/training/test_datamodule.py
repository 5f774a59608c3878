"""Torch datasets and the DataModule over cached features and over decoded frames."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from citywalker.dataset.evalset import EvalSet, eval_set_path
from citywalker.dataset.feature_cache import resolve_feature_key
from citywalker.dataset.format import Dataset, DatasetError
from citywalker.dataset.samples import SampleConfig, SampleIndex, build_eval_set
from citywalker.features import cache_features
from citywalker.models.encoders import build_encoder
from citywalker.training.data import CityWalkDataModule, DataConfig, SampleDataset
from citywalker.trajectory import Trajectory


@pytest.fixture
def video_dataset(make_dataset, paths, tmp_path):
    """Two 30 s clips of one 10 fps video (train, val), poses at 5 Hz: pose row k shows video frame 2k + offset."""
    frames = paths.write_video(tmp_path / "walk.mp4", n_frames=700)
    t, xz, h = paths.l_path(total_s=30)
    poses = paths.upright_poses(xz, h)
    clips = {"a_000": Trajectory(t, poses), "a_001": Trajectory(t + 35.0, poses)}
    root = make_dataset(clips, splits={"a_000": "train", "a_001": "val"}, source=str(tmp_path / "walk.mp4"))
    return Dataset(root), frames


def test_feature_items_and_datamodule(video_dataset, pyav_frames):
    ds, _ = video_dataset
    summary = cache_features(ds, "tiny", {"dim": 8}, batch_size=7, progress=False)
    assert summary.encoded == ["a_000", "a_001"] and summary.frames == 2 * 151
    key = resolve_feature_key(ds, "tiny")
    assert key == summary.key
    config = DataConfig(datasets=[str(ds.root), str(ds.root)], features="tiny", batch_size=4)
    dm = CityWalkDataModule(config)
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["obs_features"].shape == (4, 5, 8) and batch["obs_features"].dtype == torch.float32
    assert batch["future_features"].shape == (4, 5, 8)
    assert batch["coords"].shape == (4, 6, 2) and batch["waypoints"].shape == (4, 5, 2)
    assert batch["arrival"].shape == (4,) and set(batch["arrival"].tolist()) <= {0.0, 1.0}
    assert torch.all(batch["coords"][:, 4] == 0)
    # two datasets mixed: twice the windows
    assert len(dm.train_dataloader().dataset) == 2 * len(SampleIndex.build(ds, "train", SampleConfig()))
    # the val set was drawn once and stored; loading it again gives the same items
    assert eval_set_path(ds.root, "val").exists()
    val = next(iter(dm.val_dataloader()))
    es = EvalSet.load(eval_set_path(ds.root, "val"))
    np.testing.assert_array_equal(val["coords"].numpy(), es.coords[:4])
    # features of an item are the cached rows of its frames
    feats = ds.features(key, "a_001")
    np.testing.assert_array_equal(val["obs_features"][0].numpy(), feats[es.obs_rows[0]].astype(np.float32))
    # training draws targets anew at every access
    item = dm.train_dataloader().dataset
    torch.manual_seed(0)
    draws = [item[0]["coords"] for _ in range(20)]
    assert len({tuple(d[5].tolist()) for d in draws}) > 5  # targets
    assert len({tuple(d[0].tolist()) for d in draws}) == 20  # input noise


def test_frame_items_decode_the_frames_at_the_pose_times(video_dataset, pyav_frames):
    ds, frames = video_dataset
    es = build_eval_set(ds, "val", seed=0, config=SampleConfig())
    data = SampleDataset(ds, es, inputs="frames", future_frames=True)
    item = data[2]
    assert item["frames"].shape == (5, 3, 48, 64) and item["future_frames"].shape == (5, 3, 48, 64)
    assert item["frames"].min() >= 0.0 and item["frames"].max() <= 1.0
    # pose row k of clip a_001 is at 35 + 0.2 k s = video frame 350 + 2 k (lossless-ish: within a few levels)
    want = frames[350 + 2 * es.obs_rows[2]].transpose(0, 3, 1, 2) / 255.0
    assert np.abs(item["frames"].numpy() - want).max() < 0.05


def test_frames_through_citywalker_video(video_dataset):
    ds, frames = video_dataset
    es = build_eval_set(ds, "val", seed=0, config=SampleConfig())
    item = SampleDataset(ds, es, inputs="frames")[0]
    want = frames[350 + 2 * es.obs_rows[0]].transpose(0, 3, 1, 2) / 255.0
    assert np.abs(item["frames"].numpy() - want).max() < 0.05


def test_feature_key_errors(video_dataset):
    ds, _ = video_dataset
    with pytest.raises(DatasetError, match="citywalker features"):
        resolve_feature_key(ds, "tiny")
    enc = build_encoder("tiny")
    assert enc.key.startswith("tiny-")
