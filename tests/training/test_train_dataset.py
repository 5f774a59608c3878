"""Training on a real (tiny) dataset: a labelled video's poses + its feature cache through the dataset
DataModule — wiring, checkpoint contents, and resume equality with samples drawn anew at every access."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import citywalker
from citywalker.dataset.format import Dataset
from citywalker.features import cache_features
from citywalker.training import load_train_config, train

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(scope="module")
def dataset(walks):
    ds = walks()
    cache_features(ds, "tiny", {"dim": 16}, progress=False)
    return ds


def _cfg(ds, out, *more):
    return load_train_config(
        str(CONFIGS / "cpu_small.yaml"),
        [
            f"output_dir={out}",
            f"data.datasets=[{ds.root}]",
            "data.batch_size=8",
            "data.samples.stride=1",
            "encoder.name=tiny",
            "encoder.options={dim: 16}",
            "model.width=32",
            "model.depth=1",
            "model.heads=2",
            "model.ff_dim=64",
            "trainer.logger=none",
            *more,
        ],
    )


def test_train_on_cached_features_and_resume_exactly(dataset, tmp_path):
    full = train(_cfg(dataset, tmp_path / "full", "trainer.max_epochs=2"), progress=False)
    policy = citywalker.load_policy(full.last_checkpoint)
    assert policy.encoder_key == policy.config.training["data"]["features"]  # the cache it read
    assert policy.model.encoder_dim == 16 and full.steps > 2
    resumed = train(
        _cfg(dataset, tmp_path / "res", "trainer.max_epochs=2"),
        resume=full.output_dir / "epoch=00.ckpt",
        progress=False,
    )
    a = torch.load(full.last_checkpoint, weights_only=True)["state_dict"]
    b = torch.load(resumed.last_checkpoint, weights_only=True)["state_dict"]
    for k in a:  # targets and noise are drawn anew per access, yet the resumed run draws the same ones
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def test_a_model_trained_at_2hz_runs_at_2hz_with_no_flag(dataset, tmp_path):
    """The label rate, context, horizon, target range and step statistics are resolved when training starts and
    stored in the checkpoint; the runtime takes them from there (its only input is the robot's cruise speed)."""
    import shutil

    from citywalker.deploy.controller import Controller
    from citywalker.deploy.fusion import Pose
    from citywalker.deploy.navigator import Navigator
    from citywalker.deploy.robot import RobotConfig

    own = Dataset(shutil.copytree(dataset.root, tmp_path / "ds", ignore=shutil.ignore_patterns("eval")))
    run = train(_cfg(own, tmp_path / "two", "trainer.max_epochs=1", "data.samples.label_rate_hz=2.0"), progress=False)
    spec = citywalker.load_policy(run.last_checkpoint).spec
    assert (spec.label_rate_hz, spec.context, spec.horizon, spec.target_steps) == (2.0, 5, 5, (11, 50))
    # the walk covers 1 m/s (0.2 m per 0.2 s row): 0.5 m per label step at 2 Hz, in metres (sim clips)
    assert spec.step_stats.units == "metres" and spec.step_stats.mean == pytest.approx(
        0.5, abs=0.005
    )  # chords in turns
    assert spec.image["name"] == "tiny"  # the encoder's preprocessing travels with the spec

    nav = Navigator.from_checkpoint(run.last_checkpoint, RobotConfig(cruise_speed_mps=1.0))
    assert nav.rate_hz == 2.0 and nav.step_length == 0.5  # 1 m/s ÷ 2 Hz
    np.testing.assert_allclose(nav.slot_times(10.0), [8.0, 8.5, 9.0, 9.5, 10.0])
    frame = np.zeros((48, 64, 3), np.uint8)
    plan = None
    for k in range(5):
        t = 0.5 * k
        plan = nav.plan(t, frame, Pose(t, 0.0, 0.5 * k, 0.0), np.array([0.0, 200.0]))
    assert plan.dt == 0.5 and plan.waypoints.shape == (5, 2)
    # a target 200 m (400 steps) ahead is pulled in to the farthest the policy was trained with: 50 steps
    assert np.linalg.norm(nav.coords(2.0, Pose(2.0, 0.0, 2.0, 0.0), np.array([0.0, 202.0]))[-1]) == pytest.approx(50)
    # the controller paces the waypoints by the plan's spacing: 0.5 m every 0.5 s is 1 m/s, not 0.5 m/s
    straight = np.stack([np.zeros(5), 0.5 * np.arange(1, 6)], 1)
    assert Controller().track(straight, dt=plan.dt).v == pytest.approx(1.0)
