"""GNM, ViNT and NoMaD trained with our Lightning trainer on goal-image samples of a real (tiny) dataset: the
shipped configs, the pixels cache vs live frames, the checkpoint `load_policy` reads, the goal labels by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

import citywalker
from citywalker.dataset.goal_samples import GoalSampleConfig, draw_goal_sample
from citywalker.dataset.samples import Track
from citywalker.features import cache_features
from citywalker.training import load_train_config, train

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def test_goal_sample_labels_by_hand():
    # a straight walk north 2 m a step, then a 90° right turn at step 6 (heading +π/2 from +y towards +x)
    n = 12
    xy = np.array([[0.0, 2.0 * i] for i in range(7)] + [[2.0 * i, 12.0] for i in range(1, n - 6)])
    heading = np.array([0.0] * 7 + [np.pi / 2] * (n - 7))
    tr = Track("c", 0, np.arange(n) * 3, np.arange(n, dtype=float), xy, heading, xy, heading, 2.0)
    cfg = GoalSampleConfig(distance_steps=(4, 4), action_steps=(0, 3))
    s = draw_goal_sample(tr, 5, np.random.default_rng(0), cfg, context=3, horizon=3)
    assert s.distance == 4 and s.action_mask == 0.0  # goal 4 steps ahead, beyond the action range
    assert list(s.rows) == [9, 12, 15, 27]  # context rows of steps 3..5, then the goal row (step 9)
    # robot frame at step 5 (0, 10) m (x forward = north, y left = west), step units (÷ 2 m): steps 6..8 are at
    # (0, 12), (2, 12), (4, 12) m: 1 ahead; 1 ahead and 1 right; 1 ahead and 2 right
    assert np.allclose(s.actions[:, :2], [[1, 0], [1, -1], [1, -2]])
    # heading relative to step 5: straight, then turned right (yaw −π/2: cos 0, sin −1)
    assert np.allclose(s.actions[:, 2:], [[1, 0], [0, -1], [0, -1]], atol=1e-6)


@pytest.mark.parametrize("family", ["gnm", "vint", "nomad"])
def test_train_each_family_from_its_config(walks, tmp_path, family):
    ds = walks()
    net = {"gnm": "{image_size: [32, 32]}", "vint": "{mha_num_attention_layers: 1, image_size: [32, 32]}",
           "nomad": "{mha_num_attention_layers: 1, down_dims: [16, 32, 64], image_size: [32, 32]}"}[family]  # fmt: skip
    cache_features(ds, "pixels", {"width": 32, "height": 32}, progress=False)
    cfg = load_train_config(
        str(CONFIGS / f"{family}.yaml"),
        [f"output_dir={tmp_path / 'run'}", f"data.datasets=[{ds.root}]", "data.batch_size=8", "data.samples.stride=10",
         f"network={net}", "trainer.max_epochs=1", "trainer.logger=none", "optim.warmup_steps=0"],
    )  # fmt: skip
    run = train(cfg, progress=False)
    policy = citywalker.load_policy(run.last_checkpoint)
    assert policy.family.name == family and policy.spec.goal == "image"
    assert policy.spec.context == policy.family.cfg.context_size + 1 and policy.spec.label_rate_hz == 1.0
    frames = torch.rand(2, policy.spec.context, 3, 48, 64)
    wp, dist = policy.predict(frames, torch.rand(2, 3, 48, 64), generator=torch.Generator().manual_seed(0))
    assert wp.shape == (2, policy.spec.horizon, 2) and dist.shape == (2,) and torch.isfinite(wp).all()
    before = torch.load(run.last_checkpoint, weights_only=True)["state_dict"]
    if family == "vint":  # fine-tuning starts from those weights, on live frames instead of the cache
        ft = train(load_train_config(None, [f"output_dir={tmp_path / 'ft'}", f"family={family}", f"network={net}",
                   f"data.datasets=[{ds.root}]", "data.inputs=frames", "data.batch_size=8", "data.samples.stride=10",
                   "trainer.max_epochs=1", "trainer.logger=none", "trainer.accelerator=cpu"]),
                   init_from=run.last_checkpoint, progress=False)  # fmt: skip
        after = torch.load(ft.last_checkpoint, weights_only=True)["state_dict"]
        assert set(after) == set(before) and any(not torch.equal(before[k], after[k]) for k in before)
        from citywalker.config import ConfigError
        from citywalker.training.config import finetune_config

        ft_file = tmp_path / "ft.yaml"
        ft_file.write_text(f"data: {{datasets: [{ds.root}]}}\n")
        ft_cfg = finetune_config(ft_file, run.last_checkpoint)  # family and network come from the checkpoint
        assert ft_cfg.family == family and ft_cfg.network == policy.config.network
        ft_file.write_text(f"model: {{stop_head: true}}\ndata: {{datasets: [{ds.root}]}}\n")
        with pytest.raises(ConfigError, match="stop head is a CityWalker option"):
            finetune_config(ft_file, run.last_checkpoint)
