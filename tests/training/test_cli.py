"""`citywalker train` / `citywalker finetune` end to end on the synthetic task (tiny sizes, one CPU)."""

from __future__ import annotations

from pathlib import Path

import citywalker
from citywalker.cli import main

CONFIGS = Path(__file__).resolve().parents[2] / "configs"

SMALL = [
    "model.width=32",
    "model.depth=1",
    "model.ff_dim=64",
    "synthetic.train=128",
    "synthetic.val=32",
    "trainer.max_epochs=1",
    "trainer.logger=none",
]


def test_train_then_finetune(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", str(CONFIGS / "tiny.yaml"), *SMALL, "--output-dir", str(out), "--no-progress"]) == 0
    assert f"→ {out / 'last.ckpt'}" in capsys.readouterr().out
    ft_yaml = tmp_path / "ft.yaml"
    ft_yaml.write_text(
        "synthetic: {train: 64, val: 16, batch_size: 16}\n"
        "optim: {lr: 5.0e-5}\ntrainer: {max_epochs: 1, logger: none, precision: bf16-mixed}\n"
    )
    ft = tmp_path / "ft"
    assert main(["finetune", str(ft_yaml), f"output_dir={ft}", "--from", str(out / "last.ckpt"), "--no-progress"]) == 0
    policy = citywalker.load_policy(ft / "last.ckpt")
    assert policy.config.model.width == 32 and policy.config.training["optim"]["lr"] == 5e-5
    assert policy.config.training["trainer"]["precision"] == "bf16-mixed"  # bf16 autocast works on CPU
    capsys.readouterr()
    assert main(["finetune", str(ft_yaml), "model.width=64", "--from", str(out / "last.ckpt")]) == 2
    assert "citywalker finetune: " in capsys.readouterr().err  # one line: "… fine-tuning takes model and encoder …"
