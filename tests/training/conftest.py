from __future__ import annotations

import pytest

from citywalker.training import load_train_config


@pytest.fixture()
def tiny_cfg(tmp_path):
    """The shipped tiny config, shrunk further so a run takes a few seconds on one CPU."""

    def make(name: str = "run", *more: str):
        return load_train_config(
            "configs/tiny.yaml",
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
