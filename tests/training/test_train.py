"""Short CPU runs on the synthetic task: learning, resume equality, fine-tuning, raw frames, configs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import yaml

import citywalker
from citywalker.config import ConfigError
from citywalker.models.checkpoint import CheckpointError
from citywalker.spec import PolicySpec
from citywalker.training import load_train_config, train
from citywalker.training.fit import build_module
from citywalker.training.synthetic import SyntheticDataModule, SyntheticNavigation, constant_velocity

REPO = Path(__file__).resolve().parents[2]


def _val_error(policy, ds):
    d = ds.data
    wp, logits = policy.predict_features(d["obs_features"], d["coords"])
    return (wp - d["waypoints"]).norm(dim=-1).mean().item(), ((logits[:, 0] > 0).float() == d["arrival"]).float()


def test_loss_falls_and_beats_constant_velocity(tiny_cfg):
    cfg = tiny_cfg("learn", "trainer.max_epochs=4", "synthetic.train=512")
    held_out = SyntheticNavigation(256, 32, seed=1234)
    untrained = build_module(cfg, PolicySpec.reference())
    with torch.no_grad():
        from citywalker.training.losses import policy_losses

        before = policy_losses(
            untrained.model.eval()(held_out.data["obs_features"], held_out.data["coords"]), held_out.data, cfg.loss
        )["total"].item()
    result = train(cfg, progress=False)
    policy = citywalker.load_policy(result.last_checkpoint)
    with torch.no_grad():
        after = policy_losses(
            policy.model(held_out.data["obs_features"], held_out.data["coords"]), held_out.data, cfg.loss
        )["total"].item()
    err, hits = _val_error(policy, held_out)
    cv = (constant_velocity(held_out.data["coords"]) - held_out.data["waypoints"]).norm(dim=-1).mean().item()
    assert after < 0.5 * before
    assert err < 0.5 * cv, (err, cv)
    assert hits.mean() > 0.7
    # config next to and inside the checkpoint, readable back with the safe loader
    assert load_train_config(result.output_dir / "config.yaml") == cfg
    assert policy.config.training == yaml.safe_load((result.output_dir / "config.yaml").read_text())
    assert policy.config.source == "train"


def test_resume_equals_uninterrupted_run(tiny_cfg):
    cfg = tiny_cfg("full", "trainer.max_epochs=2")
    full = train(cfg, progress=False)
    resumed_cfg = tiny_cfg("resumed", "trainer.max_epochs=2")
    resumed = train(resumed_cfg, resume=full.output_dir / "epoch=00.ckpt", progress=False)
    a = torch.load(full.last_checkpoint, weights_only=True)["state_dict"]
    b = torch.load(resumed.last_checkpoint, weights_only=True)["state_dict"]
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)
    # training moved the weights after the resumed epoch (the comparison is not of two untouched copies)
    mid = torch.load(full.output_dir / "epoch=00.ckpt", weights_only=True)["state_dict"]
    assert not torch.equal(a["model.wp_predictor.weight"], mid["model.wp_predictor.weight"])


def test_finetune_starts_from_checkpoint(tiny_cfg):
    base = train(tiny_cfg("base", "trainer.max_epochs=1"), progress=False)
    ft_cfg = tiny_cfg("ft", "trainer.max_epochs=1", "optim.lr=5.0e-5")
    module = build_module(ft_cfg, PolicySpec.reference())
    from citywalker.training.fit import load_initial_weights

    load_initial_weights(module, base.last_checkpoint)
    start = torch.load(base.last_checkpoint, weights_only=True)["state_dict"]
    torch.testing.assert_close(module.model.wp_predictor.weight, start["model.wp_predictor.weight"])
    ft = train(ft_cfg, init_from=base.last_checkpoint, progress=False)
    assert citywalker.load_policy(ft.last_checkpoint).config.training["optim"]["lr"] == 5e-5
    with pytest.raises(CheckpointError, match="differs"):
        train(tiny_cfg("bad", "model.width=64"), init_from=base.last_checkpoint, progress=False)


def test_finetuning_may_add_a_stop_head(tiny_cfg, tmp_path):
    """A fine-tuning file may add the stop head (and only that) to a model trained without one: every other tensor
    starts from the checkpoint, the policy then gives stop logits."""
    from citywalker.training.config import finetune_config

    base = train(tiny_cfg("base", "trainer.max_epochs=1"), progress=False)
    ft_file = tmp_path / "ft.yaml"
    ft_file.write_text(
        f"output_dir: {tmp_path / 'ft'}\nmodel: {{stop_head: true}}\nloss: {{stop: 1.0}}\n"
        "synthetic: {train: 64, val: 16, batch_size: 16}\ntrainer: {max_epochs: 1, logger: none}\n"
    )
    cfg = finetune_config(ft_file, base.last_checkpoint)
    assert cfg.model.stop_head and cfg.model.width == 32
    module = build_module(cfg, PolicySpec.reference())
    from citywalker.training.fit import load_initial_weights

    load_initial_weights(module, base.last_checkpoint)
    start = torch.load(base.last_checkpoint, weights_only=True)["state_dict"]
    torch.testing.assert_close(module.model.wp_predictor.weight, start["model.wp_predictor.weight"])
    ft = train(cfg, init_from=base.last_checkpoint, progress=False)
    policy = citywalker.load_policy(ft.last_checkpoint)
    out = policy.outputs(torch.randn(2, 5, 32), torch.randn(2, 6, 2))
    assert policy.config.model.stop_head and out.stop_logits.shape == (2, 1)
    with pytest.raises(ConfigError, match="stop_head"):
        build_module(tiny_cfg("nohead", "loss.stop=1.0"), PolicySpec.reference())
    ft_file.write_text("model: {stop_head: true, width: 64}\nsynthetic: {train: 64, val: 16, batch_size: 16}\n")
    with pytest.raises(ConfigError, match="model.width"):
        finetune_config(ft_file, base.last_checkpoint)


def test_raw_frames_with_encoder_in_the_loop(tiny_cfg):
    """Batches of frames encoded on the fly give the same loss as batches of the same frames' features."""
    cfg = tiny_cfg("frames")
    enc = cfg.encoder.build()
    module = build_module(cfg, PolicySpec.reference(), encoder=enc, with_encoder=True).eval()
    ds = SyntheticNavigation(4, 32, seed=0, frames=32)
    frames = {k: v for k, v in ds.data.items() if not k.endswith("_features")}
    feats = dict(frames)
    feats["obs_features"] = torch.stack([enc(ds.data["frames"][:, i]) for i in range(5)], 1)
    feats["future_features"] = torch.stack([enc(ds.data["future_frames"][:, i]) for i in range(5)], 1)
    module.log = lambda *a, **k: None
    with torch.no_grad():
        a = module._step(frames, "val")["total"]
        b = module._step(feats, "val")["total"]
    torch.testing.assert_close(a, b)
    assert not any(k.startswith("encoder") for k in module.state_dict())


def test_shipped_configs_load_and_refuse_typos(tmp_path):
    for path in sorted((REPO / "configs").glob("*.yaml")):
        load_train_config(path)
    paper = load_train_config(REPO / "configs" / "citywalker_2000h.yaml")
    assert (paper.model.width, paper.model.depth, paper.model.heads, paper.model.ff_dim) == (768, 16, 8, 3072)
    assert (paper.optim.lr, paper.optim.weight_decay, paper.data.batch_size) == (2e-4, 0.01, 32)
    assert (paper.loss.waypoint, paper.loss.orientation, paper.loss.arrival, paper.loss.feature) == (1, 5, 1, 0.1)
    ft = load_train_config(REPO / "configs" / "finetune.yaml")
    assert (ft.optim.lr, ft.data.batch_size) == (5e-5, 16)
    bad = tmp_path / "bad.yaml"
    bad.write_text("optim: {lr: 1.0e-3, wieght_decay: 0.1}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml.*wieght_decay"):
        load_train_config(bad)
    with pytest.raises(ConfigError, match="future_frames"):
        load_train_config(None, ["data.datasets=[x]", "data.inputs=frames"])
    with pytest.raises(ConfigError, match="precision"):
        load_train_config(None, ["trainer.precision=fp8", "data.datasets=[x]"])


def test_synthetic_datamodule_order_is_seeded():
    dm = SyntheticDataModule(64, 8, 32, 16, seed=0)
    dm.setup()
    torch.manual_seed(5)
    a = next(iter(dm.train_dataloader()))["coords"]
    torch.manual_seed(5)
    b = next(iter(dm.train_dataloader()))["coords"]
    torch.testing.assert_close(a, b)


def test_wandb_logger_names_its_extra(tiny_cfg, monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_wandb(name, *args, **kwargs):
        if name == "wandb":
            raise ImportError("No module named 'wandb'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_wandb)
    with pytest.raises(ImportError, match=r"citywalker\[wandb\]"):
        train(tiny_cfg("wb", "trainer.logger=wandb"), progress=False)
