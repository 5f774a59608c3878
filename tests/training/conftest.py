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
def one_torch_thread():
    """Tiny models run fastest on one thread, and much faster than on two when other jobs share the cores."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
