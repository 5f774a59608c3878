from __future__ import annotations

from pathlib import Path

import pytest

from citywalker.training import load_train_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture()
def tiny_cfg(tmp_path):
    """The shipped tiny config, shrunk further so a run takes a few seconds on one CPU."""

    def make(name: str = "run", *more: str):
        return load_train_config(
            str(CONFIGS / "tiny.yaml"),
            [
                f"output_dir={tmp_path / name}",
                "model.width=32",
                "model.depth=1",
                "model.ff_dim=64",
                "synthetic.train=256",
                "synthetic.val=64",
                "trainer.logger=none",
                *more,
            ],
        )

    return make


@pytest.fixture(autouse=True)
def one_torch_thread(one_torch_thread):
    """Every test here runs torch on one thread (the fixture of tests/conftest.py)."""
